"""Bad input on every subscriber, against the real node processes.

Each test starts the one node under test (``launched.start([spec])`` from the graph's
specs) and plays the rest of the graph from the test's node: valid traffic to show
the pipe works, then crafted messages of one bad class at a time -- NaN, Inf, values
out of range, stamps from the future, too old, out of order, unstamped. For each
class it asserts:

* rejected and counted: the node's /diagnostics ``rejected_<reason>`` key grew by at
  least N = 10 and never by more than was sent (the topics are keep-last-1: a loaded
  host drops samples before the node reads them, so bursts go on until N are counted),
  and no other key grew (but ``rejected_stamp_too_old``, for a sample delivered late);
* never propagated: every message on the node's outputs is finite and in range, and
  none carries the stamp of a rejected input (the nodes pass the input stamp on);
* valves closed where applicable: the controller commands duty 0 once only bad
  measurements (or references) arrive; the plant's valves stay closed and the rods
  do not move.

The counts are printed (``-s``) and recorded in docs/safety.md.
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from elbow_msgs.msg import ControllerState, DutyCycles, ElbowAngles, PistonLengths, Topics
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from elbow_control.graph import elbow_graph
from elbow_control.graph_probe import wait_for_topics
from elbow_fk import kinematics

GEOM = kinematics.Geometry.from_yaml()
DEG = math.pi / 180.0
BE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
REL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
SPACING_S = 0.01  # between crafted messages
N = 10           # crafted messages per class
REFERENCE_TIMEOUT_S = 0.25  # controller's (default 0.5): shorter reference phases


def spec(name: str, **overrides):
    """The graph's spec of ``name``, /diagnostics at 10 Hz so fresh counts come quickly."""
    base = next(s for s in elbow_graph() if s.name == name)
    return base.with_parameters({'diagnostics_period_s': 0.1, **overrides})


def set_stamp(header, t: float):
    t = max(t, 0.0)
    header.stamp.sec = int(t)
    header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


def stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class Probe:
    """The test's side of one node: its /diagnostics status, publishers and recorded
    outputs; ``close()`` destroys everything it created on the shared node."""

    def __init__(self, ros_node, node_name: str):
        self.node = ros_node
        self.name = node_name
        self.statuses: list[tuple[float, object]] = []
        self.outputs: dict[str, list] = {}
        self._made = []
        self._lock = threading.Lock()
        self._made.append(ros_node.create_subscription(DiagnosticArray, '/diagnostics',
                                                       self._on_diag, 100))

    def _on_diag(self, msg):
        published = stamp_s(msg.header)  # the node's clock when it published (not our callback's)
        for s in msg.status:
            if s.name == self.name:
                with self._lock:
                    self.statuses.append((published, s))

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publisher(self, cls, topic, qos=REL):
        pub = self.node.create_publisher(cls, topic, qos)
        self._made.append(pub)
        return pub

    def record(self, cls, topic, qos=BE):
        out = self.outputs.setdefault(topic, [])
        self._made.append(self.node.create_subscription(cls, topic, out.append, qos))
        return out

    def timer(self, period, callback):
        t = self.node.create_timer(period, callback)
        self._made.append(t)
        return t

    def close(self):
        for item in self._made:
            for destroy in (self.node.destroy_subscription, self.node.destroy_publisher,
                            self.node.destroy_timer):
                try:
                    if destroy(item):
                        break
                except Exception:
                    continue

    def counts(self, after: float | None = None, timeout: float = 3.0) -> dict[str, int]:
        """rejected_* of the first status published after ``after`` (ROS time; default now)."""
        after = self.now() if after is None else after
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                fresh = [s for t, s in self.statuses if t > after]
            if fresh:
                return {kv.key: int(kv.value) for kv in fresh[0].values if kv.key.startswith('rejected_')}
            time.sleep(0.02)
        raise TimeoutError(f'no /diagnostics status from {self.name} within {timeout} s')

    def status_after(self, after: float):
        with self._lock:
            return [s for t, s in self.statuses if t > after]


def wait_until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.02)


def until_counted(probe: Probe, burst, reason: str, need: int = N, max_bursts: int = 8):
    """Bursts of bad messages (``burst()`` sends some, returns how many) until the node has
    counted ``need`` of them under ``reason``: a loaded host drops samples on these
    keep-last-1 topics before the node reads them. Returns (before, after, sent)."""
    key = f'rejected_{reason}'
    before = probe.counts()
    sent = 0
    for _ in range(max_bursts):
        sent += burst()
        after = probe.counts()
        if after.get(key, 0) - before.get(key, 0) >= need:
            break
    return before, after, sent


def check_counted(table: list, node: str, topic: str, kind: str, before: dict, after: dict,
                  reason: str, sent: int, need: int = N):
    delta = {k: after.get(k, 0) - before.get(k, 0) for k in after if after.get(k, 0) != before.get(k, 0)}
    got = delta.pop(f'rejected_{reason}', 0)
    total = delta.pop('rejected_total', 0)
    table.append((node, topic, kind, sent, f'rejected_{reason}', got))
    assert need <= got <= sent, (kind, got, total, delta)  # each counted once, at most
    # only other key allowed: a sample (of this class, or a valid one just before it) the
    # loaded host delivered > max_stamp_age_s late is (rightly) refused as too old
    assert set(delta) <= {'rejected_stamp_too_old'}, (kind, delta)
    assert total == got + sum(delta.values()), (kind, got, total, delta)


@pytest.fixture(scope='module')
def table():
    rows = []
    yield rows
    print('\n| node | topic | class | sent | key | counted |\n|---|---|---|---|---|---|')
    for row in rows:
        print('| ' + ' | '.join(str(x) for x in row) + ' |')


# ------------------------------------------------------------------------------------
# fk_node: piston_lengths
# ------------------------------------------------------------------------------------

def test_fk_node_rejects_bad_piston_lengths(launched, ros_node, table):
    probe = Probe(ros_node, 'fk_node')
    try:
        outputs = probe.record(ElbowAngles, Topics.MEASURED_ANGLES)
        pub = probe.publisher(PistonLengths, Topics.PISTON_LENGTHS)
        launched.start([spec('fk_node')])
        wait_for_topics(ros_node, {Topics.PISTON_LENGTHS: (1, 1), Topics.MEASURED_ANGLES: (1, 1)})
        l_ok = kinematics.inverse_kinematics(GEOM, 10 * DEG, 40 * DEG)
        bad_stamps = set()

        def send(l1, l2, t=None, bad=True):
            msg = PistonLengths(l1=float(l1), l2=float(l2))
            msg.header.frame_id = 'elbow_base'
            set_stamp(msg.header, probe.now() if t is None else t)
            if bad:
                bad_stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
            pub.publish(msg)
            time.sleep(SPACING_S)
            return stamp_s(msg.header)

        # the pipe works: valid lengths come out as angles (first ones may go before matching)
        wait_until(lambda: (send(*l_ok, bad=False), len(outputs) >= 3)[1], 10.0, 'no fk output')
        classes = [  # (class, reason, message maker)
            ('NaN l1', 'non_finite', lambda: send(math.nan, l_ok[1])),
            ('+Inf l2', 'non_finite', lambda: send(l_ok[0], math.inf)),
            ('-Inf l1', 'non_finite', lambda: send(-math.inf, l_ok[1])),
            ('mm, not m (63.6)', 'outside_workspace', lambda: send(63.6, 63.6)),
            ('-5 cm', 'outside_workspace', lambda: send(-0.05, l_ok[1])),
            ('stamp +1 s', 'stamp_from_future', lambda: send(*l_ok, t=probe.now() + 1.0)),
            ('stamp -1 s', 'stamp_too_old', lambda: send(*l_ok, t=probe.now() - 1.0)),
            ('stamp 0', 'unstamped', lambda: send(*l_ok, t=0.0)),
            ('out of order', 'out_of_order', None),
        ]
        def out_of_order():
            # older than the last accepted sample, younger than max age: older than *every*
            # one of 5 valid samples, so than whichever of them the node kept
            t_ref = min(send(*l_ok, bad=False) for _ in range(5)) - 0.001
            for _ in range(N):
                send(*l_ok, t=t_ref)

        for kind, reason, make in classes:
            def burst(make=make):
                for _ in range(N):
                    make()
                return N
            before, after, sent = until_counted(probe, burst if make else
                                                (lambda: out_of_order() or N), reason)
            check_counted(table, 'fk_node', 'piston_lengths', kind, before, after, reason, sent)
        # still working after all of it
        n_before = len(outputs)
        wait_until(lambda: (send(*l_ok, bad=False), len(outputs) > n_before)[1], 5.0,
                   'fk_node stopped answering valid lengths')
        # never propagated: every output finite, reachable, and none from a rejected input
        assert outputs
        for out in outputs:
            assert math.isfinite(out.theta) and math.isfinite(out.phi)
            assert GEOM.in_workspace(out.theta, out.phi, 0.0087)
            assert (out.header.stamp.sec, out.header.stamp.nanosec) not in bad_stamps
        errors = [s for s in probe.status_after(0) if s.message.startswith('dropping piston lengths')]
        assert errors, 'no diagnostic message about the dropped lengths'
    finally:
        probe.close()


# ------------------------------------------------------------------------------------
# controller_node: elbow_angles (measured) and reference_angles
# ------------------------------------------------------------------------------------

def test_controller_node_rejects_bad_measurements_and_references(launched, ros_node, table):
    probe = Probe(ros_node, 'controller_node')
    try:
        duties = probe.record(DutyCycles, Topics.DUTY_CYCLES)
        states = probe.record(ControllerState, Topics.CONTROLLER_STATE, QoSProfile(depth=1000))
        meas_pub = probe.publisher(ElbowAngles, Topics.MEASURED_ANGLES)
        ref_pub = probe.publisher(ElbowAngles, Topics.REFERENCE_ANGLES)
        launched.start([spec('controller_node', reference_timeout_s=REFERENCE_TIMEOUT_S)])
        wait_for_topics(ros_node, {Topics.MEASURED_ANGLES: (1, 1), Topics.REFERENCE_ANGLES: (1, 1),
                                   Topics.DUTY_CYCLES: (1, 1), Topics.CONTROLLER_STATE: (1, 1)})
        feed = {'meas': True, 'ref': True, 'k': 0, 'meas_stamps': [], 'ref_stamps': []}
        bad_stamps = set()

        def angles(theta, phi, t):
            msg = ElbowAngles(theta=float(theta), phi=float(phi))
            set_stamp(msg.header, t)
            return msg

        def feeder():  # the valid half of the graph: measurements 200 Hz, references 100 Hz
            now = probe.now()
            feed['k'] += 1
            if feed['meas']:
                meas_pub.publish(angles(0.0, 40 * DEG, now))
                feed['meas_stamps'].append(now)
            if feed['ref'] and feed['k'] % 2 == 0:
                ref_pub.publish(angles(0.0, 45 * DEG, now))
                feed['ref_stamps'].append(now)

        probe.timer(0.005, feeder)

        def running():
            return bool(states) and states[-1].mode == ControllerState.MODE_RUNNING
        wait_until(running, 10.0, 'controller never RUNNING on valid input')

        def older_than_recent(which: str) -> float:
            """An out-of-order stamp: older than every valid one of the last 0.1 s (so than
            whichever of them the keep-last-1 subscription kept), younger than the limit."""
            stamps = feed[f'{which}_stamps'][-40:]
            recent = [t for t in stamps if t >= probe.now() - 0.1]
            return min(recent or stamps[-1:]) - 0.001

        def phase(pub, which: str, kind: str, reason: str, make, closes_after: float | None):
            """Only bad messages on one input for a while (for out-of-order ones, between
            the valid ones): counted, never in an output, duty 0 once the controller's own
            timeout (``closes_after``) has passed."""
            window = {}

            def send_bad(count: int) -> int:
                for _ in range(count):
                    msg = make(probe.now(), older_than_recent(which))
                    bad_stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
                    pub.publish(msg)
                    time.sleep(SPACING_S)
                return count

            def burst() -> int:
                if window:  # later bursts: just more of them
                    return send_bad(N)
                window['start'] = probe.now()
                n = 0
                while n < N or (closes_after is not None
                                and probe.now() - window['start'] < closes_after + 0.25):
                    n += send_bad(1)
                window['end'] = probe.now()
                return n

            feed[which] = reason == 'out_of_order'  # valid ones go on between out-of-order ones
            try:
                before, after, sent = until_counted(probe, burst, reason)
            finally:
                feed[which] = True
            check_counted(table, 'controller_node', pub.topic_name.lstrip('/'), kind, before,
                          after, reason, sent)
            start, end = window['start'], window['end']
            if closes_after is not None:  # valves closed: after the timeout every duty is 0
                late = [d for d in list(duties)
                        if start + closes_after + 0.05 <= stamp_s(d.header) <= end]
                assert late and all(d.f1 == 0.0 and d.f2 == 0.0 for d in late), (kind, late[-3:])
            wait_until(running, 5.0, f'controller did not resume after {kind}')

        meas_classes = [
            ('NaN theta', 'non_finite_measurement', lambda now, r: angles(math.nan, 40 * DEG, now)),
            ('Inf phi', 'non_finite_measurement', lambda now, r: angles(0.0, math.inf, now)),
            ('phi 120 deg', 'measurement_out_of_range', lambda now, r: angles(0.0, 120 * DEG, now)),
            ('theta -100 deg', 'measurement_out_of_range', lambda now, r: angles(-100 * DEG, 0.5, now)),
            ('stamp +1 s', 'stamp_from_future', lambda now, r: angles(0.0, 40 * DEG, now + 1.0)),
            ('stamp -1 s', 'stamp_too_old', lambda now, r: angles(0.0, 40 * DEG, now - 1.0)),
            ('stamp 0', 'unstamped', lambda now, r: angles(0.0, 40 * DEG, 0.0)),
            ('out of order', 'out_of_order', lambda now, r: angles(0.0, 40 * DEG, r)),
        ]
        for kind, reason, make in meas_classes:  # measurement_timeout_s = 0.05
            # out of order: only N (0.1 s), before the stamps age past max_stamp_age_s
            phase(meas_pub, 'meas', kind, reason, make, None if reason == 'out_of_order' else 0.05)
        ref_classes = [  # a stale-but-valid reference is kept until reference_timeout_s
            ('NaN phi', 'non_finite_reference', lambda now, r: angles(0.0, math.nan, now)),
            ('-Inf theta', 'non_finite_reference', lambda now, r: angles(-math.inf, 0.5, now)),
            ('phi 100 deg', 'reference_out_of_range', lambda now, r: angles(0.0, 100 * DEG, now)),
            ('theta 80 deg', 'reference_out_of_range', lambda now, r: angles(80 * DEG, 0.5, now)),
            ('stamp +1 s', 'stamp_from_future', lambda now, r: angles(0.0, 0.5, now + 1.0)),
            ('stamp -2 s', 'stamp_too_old', lambda now, r: angles(0.0, 0.5, now - 2.0)),
            ('stamp 0', 'unstamped', lambda now, r: angles(0.0, 0.5, 0.0)),
            ('out of order', 'out_of_order', lambda now, r: angles(0.0, 0.5, r)),
        ]
        for kind, reason, make in ref_classes:
            # out of order: only N (0.1 s), before the stamps age past reference_timeout_s
            # (meanwhile the last valid reference, not yet too old, is rightly still tracked)
            phase(ref_pub, 'ref', kind, reason, make,
                  None if reason == 'out_of_order' else REFERENCE_TIMEOUT_S)
        # never propagated: outputs finite, duty in [-1, 1], no output carries a bad stamp,
        # the state's reference is always a valid one (the last accepted)
        assert duties and states
        for d in list(duties):
            assert math.isfinite(d.f1) and math.isfinite(d.f2) and abs(d.f1) <= 1 and abs(d.f2) <= 1
            assert (d.header.stamp.sec, d.header.stamp.nanosec) not in bad_stamps
        for s in list(states):
            values = [s.reference_theta, s.reference_phi, s.measured_theta, s.measured_phi,
                      *s.duty, *s.p_term, *s.i_term, *s.d_term, *s.error]
            assert all(math.isfinite(v) for v in values), s
            assert (s.header.stamp.sec, s.header.stamp.nanosec) not in bad_stamps
            if s.mode == ControllerState.MODE_RUNNING:
                assert (s.reference_theta, s.reference_phi) == (0.0, pytest.approx(45 * DEG))
                assert GEOM.in_workspace(s.measured_theta, s.measured_phi)
    finally:
        probe.close()


# ------------------------------------------------------------------------------------
# plant_sim_node: duty_cycles
# ------------------------------------------------------------------------------------

def test_plant_sim_node_rejects_bad_duty_cycles(launched, ros_node, table):
    probe = Probe(ros_node, 'plant_sim_node')
    try:
        lengths = probe.record(PistonLengths, Topics.PISTON_LENGTHS)
        pub = probe.publisher(DutyCycles, Topics.DUTY_CYCLES)
        launched.start([spec('plant_sim_node')])
        wait_for_topics(ros_node, {Topics.PISTON_LENGTHS: (1, 1), Topics.DUTY_CYCLES: (1, 1)})
        wait_until(lambda: len(lengths) > 100, 10.0, 'no piston lengths')

        def duty(f1, f2, t):
            msg = DutyCycles(f1=float(f1), f2=float(f2))
            set_stamp(msg.header, t)
            pub.publish(msg)
            time.sleep(SPACING_S)
            return stamp_s(msg.header)

        f = -0.5  # would flex the arm (several mm in 0.1 s) if it were applied
        classes = [
            ('NaN f1', 'non_finite_duty', lambda: duty(math.nan, f, probe.now())),
            ('Inf f2', 'non_finite_duty', lambda: duty(f, math.inf, probe.now())),
            ('1.5', 'duty_out_of_range', lambda: duty(-1.5, -1.5, probe.now())),
            ('-1.0001', 'duty_out_of_range', lambda: duty(f, -1.0001, probe.now())),
            ('stamp +1 s', 'stamp_from_future', lambda: duty(f, f, probe.now() + 1.0)),
            ('stamp -1 s', 'stamp_too_old', lambda: duty(f, f, probe.now() - 1.0)),
            ('stamp 0', 'unstamped', lambda: duty(f, f, 0.0)),
            ('out of order', 'out_of_order', None),
        ]
        def out_of_order():
            # valid holds, then older ones (older than every hold the plant may have kept)
            t_ref = min(duty(0.0, 0.0, probe.now()) for _ in range(5)) - 0.001
            for _ in range(N):
                duty(f, f, t_ref)

        start = len(lengths)
        for kind, reason, make in classes:
            def burst(make=make):
                for _ in range(N):
                    make()
                return N
            before, after, sent = until_counted(probe, burst if make else
                                                (lambda: out_of_order() or N), reason)
            check_counted(table, 'plant_sim_node', 'duty_cycles', kind, before, after, reason, sent)
            valves = dict((kv.key, kv.value) for kv in probe.status_after(0)[-1].values)['valves']
            assert valves.startswith('closed'), (kind, valves)
        seen = list(lengths)[start:]
        l1 = [m.l1 for m in seen]
        l2 = [m.l2 for m in seen]
        assert all(math.isfinite(v) and -0.02 <= v <= 0.1 for v in l1 + l2)
        # no motion: the rods held within sensor noise (5 um rms) through all of it
        assert max(l1) - min(l1) < 1e-4 and max(l2) - min(l2) < 1e-4, (max(l1) - min(l1), max(l2) - min(l2))
    finally:
        probe.close()


def test_plant_keeps_its_standing_reason_when_a_bad_command_arrives(ros_node):
    """A latched emergency stop or a second commander closes the plant's valves for as
    long as it lasts; a rejected command meanwhile is counted, but the status keeps
    naming the standing reason (a rogue commander's out-of-order commands once replaced
    '2 nodes publish duty cycles' with 'rejected command (out of order)')."""
    from std_srvs.srv import Trigger

    from elbow_plant_sim.plant_sim_node import PlantSimNode

    plant = PlantSimNode()  # not spun: only the calls below run
    try:
        def command(f, stamp_offset_s=0.0):
            msg = DutyCycles(f1=f, f2=f)
            set_stamp(msg.header, plant.get_clock().now().nanoseconds * 1e-9 + stamp_offset_s)
            plant._on_command(msg)

        command(0.3)
        assert plant.command == (0.3, 0.3) and plant.diagnostics.message == 'following valid commands'
        plant._on_estop(Trigger.Request(), Trigger.Response())
        latched = plant.diagnostics.message
        assert latched.startswith('valves closed: emergency stop latched')
        for bad in (math.nan, 1.5):
            command(bad)
        command(0.3, stamp_offset_s=-1.0)
        assert plant.diagnostics.message == latched and plant.command == (0.0, 0.0)
        assert plant.diagnostics.rejected['non_finite_duty'] == 1
        assert plant.diagnostics.rejected['duty_out_of_range'] == 1
        assert plant.diagnostics.rejected['stamp_too_old'] == 1
        # without a standing reason, a rejected command is the reason
        plant._on_reset(Trigger.Request(), Trigger.Response())
        command(0.3)
        command(math.nan)
        assert plant.diagnostics.message == 'valves closed: rejected command (non finite duty)'
        assert plant.command == (0.0, 0.0)
    finally:
        plant.destroy_node()
