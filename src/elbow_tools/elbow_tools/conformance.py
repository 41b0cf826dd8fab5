"""Conformance suite for a hardware driver (docs/hardware_driver.md, checked).

    elbow conformance [options] -- <driver command ...>
    python -m elbow_tools.conformance [options] -- <driver command ...>

Starts the driver command as a subprocess (its own process group), plays the
controller's role over DDS from its own rclpy node (publishes ``duty_cycles``,
subscribes ``piston_lengths`` and ``/diagnostics``, calls the driver's
``~/emergency_stop`` and ``~/reset``) and checks every clause of the contract a test
can check. One ``PASS``/``FAIL`` line per clause with the measured figure; exit
status 0 only if every clause checked passed (1 otherwise, 2 on a usage error).
``--json PATH`` writes every figure.

The arm starts at its rest pose (forearm extended, at the flexion hinge stop): the
suite moves the pistons in short steps of about 3-6 mm (duty ``--duty``, default
0.3), flexing the arm by about 25 mm of piston travel in all, so nothing it does can
drive a rod into a stroke end. Motion is judged on the sensor readings: "no motion"
means no 10-sample average strays more than ``--still-tol-m`` (0.1 mm) from where it
started; a rod has "stopped" once every later sample stays within ``--stop-tol-m``
(0.03 mm) of where it came to rest.

The declared ``sensor_rate_hz`` and ``command_timeout_s`` (and the stamp limits) are
read from the driver's parameter services when it has them, else the contract's
defaults (1000 Hz, 0.05 s) apply; ``--rate-hz``/``--command-timeout-s`` override.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

EXIT_PASS, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
LENGTH_RANGE_M = (-0.02, 0.1)  # plausible piston elongations: metres, not millimetres
REQUIRED_KEYS = ('valves', 'rejected_total', 'latency_median_ms', 'latency_p99_ms', 'latency_max_ms',
                 'latency_samples', 'cycles', 'late_cycles', 'command_sources', 'at_end_stop')

#: (clause id, what the contract requires), in the order they are checked
CLAUSES = (
    ('discovery', 'publishes piston_lengths, subscribes duty_cycles, offers ~/emergency_stop and ~/reset'),
    ('rate', 'piston_lengths at the declared sensor_rate_hz (+-5 %, over 2 s)'),
    ('startup_hold', 'valves closed at start-up: lengths constant before any command'),
    ('startup_diagnostics', 'level WARN while waiting for the first command, valves closed'),
    ('direction', 'a valid command moves the pistons in its direction (f > 0 lengthens)'),
    ('command_timeout', 'no valid command for command_timeout_s: pistons stop within it (+ margin)'),
    ('timeout_diagnostics', "timeout reported: level ERROR, message 'valves closed: ...'"),
    ('bad_nan', 'NaN duty not applied, counted as rejected_<reason>'),
    ('bad_inf', 'Inf duty not applied, counted'),
    ('bad_out_of_range', 'duty outside [-1, 1] (1.5) not applied, counted'),
    ('bad_future_stamp', 'command stamped in the future not applied, counted'),
    ('bad_old_stamp', 'command older than max_stamp_age_s not applied, counted'),
    ('bad_out_of_order', 'command not newer than the last one not applied, counted'),
    ('bad_zero_stamp', 'unstamped command (stamp 0) not applied, counted'),
    ('bad_closes_valves', 'an invalid command closes the valves at once (not only at the timeout)'),
    ('two_commanders', 'two duty_cycles publishers: no motion, command_sources reported; '
                       'one again: its next command moves'),
    ('emergency_stop', '~/emergency_stop closes the valves at once and latches (valid commands ignored)'),
    ('reset', '~/reset releases the latch; valves closed until the next valid command'),
    ('stamps', 'piston_lengths stamps strictly increasing and close to now'),
    ('frame_id', "piston_lengths header.frame_id is 'elbow_base'"),
    ('values', f'lengths finite and in the plausible range {list(LENGTH_RANGE_M)} m'),
    ('diagnostics', 'one status named after the node, hardware_id elbow, >= 2 Hz, the required keys'),
    ('shutdown', 'SIGINT: exits with status 0 within 5 s'),
)
CLAUSE_IDS = tuple(c for c, _ in CLAUSES)
BAD_CLASSES = ('nan', 'inf', 'out_of_range', 'future_stamp', 'old_stamp', 'out_of_order', 'zero_stamp')


@dataclass
class Result:
    clause: str
    passed: bool
    figure: str
    figures: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------
# the driver process
# ------------------------------------------------------------------------------------

class Driver:
    """The driver under test: a child in its own process group, output kept."""

    def __init__(self, argv: list[str], echo: bool):
        self.argv = argv
        self.lines: deque[str] = deque(maxlen=400)
        self._echo = echo
        env = dict(os.environ, PYTHONUNBUFFERED='1')
        self.popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, env=env, process_group=0,
                                      text=True, errors='replace', bufsize=1)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.popen.stdout:
            line = line.rstrip('\n')
            self.lines.append(line)
            if self._echo:
                print(f'[driver] {line}', file=sys.stderr, flush=True)

    def running(self) -> bool:
        return self.popen.poll() is None

    def signal_group(self, sig: int):
        """Signal the driver's own process group (only processes we started)."""
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self):
        """Make sure nothing of the driver is left: SIGINT, SIGTERM, SIGKILL to its group."""
        for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if not self.running():
                break
            self.signal_group(sig)
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                pass
        if self.popen.poll() is not None:
            self.signal_group(signal.SIGKILL)  # stragglers of a wrapper that exited first

    def tail(self, n: int = 8) -> str:
        return '\n'.join(list(self.lines)[-n:])


# ------------------------------------------------------------------------------------
# the controller's side over DDS
# ------------------------------------------------------------------------------------

class Harness:
    """An rclpy node in the controller's role, spun on a background thread."""

    def __init__(self, node_name: str, reliability: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from elbow_msgs.msg import DutyCycles, PistonLengths, Topics
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.DutyCycles = DutyCycles
        self.topics = Topics
        self.driver_name = node_name
        from elbow_common.dds import use_dds_profile
        self.context = rclpy.Context()
        use_dds_profile()
        rclpy.init(args=['elbow_conformance'], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'elbow_conformance_{os.getpid()}', context=self.context,
                                      enable_rosout=False)
        policy = (ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                  else ReliabilityPolicy.BEST_EFFORT)
        self.command_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=policy)
        sensor_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.BEST_EFFORT)  # matches both
        # samples: stamp [s], arrival [s] (both on the ROS clock = system time), l1, l2
        self.stamps: list[float] = []
        self.arrivals: list[float] = []
        self.l1: list[float] = []
        self.l2: list[float] = []
        self.frame_ids: set[str] = set()
        self.diagnostics: list[tuple[float, object]] = []  # (arrival, DiagnosticStatus)
        self.pub = self.node.create_publisher(DutyCycles, Topics.DUTY_CYCLES, self.command_qos)
        self.node.create_subscription(PistonLengths, Topics.PISTON_LENGTHS, self._on_lengths,
                                      sensor_qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        self._extra_nodes = []
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # context shut down under us at exit
            pass

    def _on_lengths(self, msg):
        self.arrivals.append(time.time())
        self.stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        self.l1.append(msg.l1)
        self.l2.append(msg.l2)
        if msg.header.frame_id not in self.frame_ids:
            self.frame_ids.add(msg.header.frame_id)

    def _on_diagnostics(self, msg):
        now = time.time()
        for status in msg.status:
            if status.name == self.driver_name:
                self.diagnostics.append((now, status))

    def close(self):
        for node in self._extra_nodes:
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)

    # ---- commands ----------------------------------------------------------------
    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def command(self, f1: float, f2: float, stamp: float | None = None, publishers=None):
        msg = self.DutyCycles(f1=float(f1), f2=float(f2))
        stamp = self.now() if stamp is None else stamp
        stamp = max(stamp, 0.0)
        msg.header.stamp.sec = int(stamp)
        msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9)) % 1_000_000_000
        sent = time.time()  # before publishing: on this host delivery can beat publish()'s return
        for i, pub in enumerate(publishers or (self.pub,)):
            if i:  # each commander stamps its own message
                msg = self.DutyCycles(f1=float(f1), f2=float(f2))
                msg.header.stamp = self.node.get_clock().now().to_msg()
            pub.publish(msg)
        return sent

    def stream(self, f1: float, f2: float, duration: float, rate_hz: float = 250.0,
               publishers=None, every=None) -> float:
        """Valid commands (stamped now) at ``rate_hz`` for ``duration`` s; ``every(t)`` is
        called after each (t = seconds since the start). Returns when the last one was sent."""
        start = time.time()
        last = start
        k = 0
        while True:
            t = time.time()
            if t - start >= duration:
                return last
            last = self.command(f1, f2, publishers=publishers)
            if every is not None:
                every(t - start)
            k += 1
            pause = start + k / rate_hz - time.time()
            if pause > 0:
                time.sleep(pause)

    def hold(self, duration: float = 0.04):
        """Valid zero commands (valves closed by command), then silence."""
        return self.stream(0.0, 0.0, duration)

    def second_commander(self):
        node = self.rclpy.create_node(f'elbow_conformance_commander2_{os.getpid()}',
                                      context=self.context, enable_rosout=False,
                                      start_parameter_services=False)
        self._extra_nodes.append(node)
        return node, node.create_publisher(self.DutyCycles, self.topics.DUTY_CYCLES, self.command_qos)

    def drop_node(self, node):
        self._extra_nodes.remove(node)
        node.destroy_node()

    # ---- services ------------------------------------------------------------------
    def _wait_future(self, future, timeout: float):
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.002)
        return future.result()

    def trigger_client(self, service: str):
        from std_srvs.srv import Trigger
        return self.node.create_client(Trigger, service)

    def call_trigger(self, client, timeout: float = 5.0):
        from std_srvs.srv import Trigger
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        return self._wait_future(client.call_async(Trigger.Request()), timeout)

    def get_parameters(self, names: list[str], timeout: float = 5.0) -> dict:
        from rcl_interfaces.msg import ParameterType
        from rcl_interfaces.srv import GetParameters
        client = self.node.create_client(GetParameters, f'/{self.driver_name}/get_parameters')
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return {}
            result = self._wait_future(client.call_async(GetParameters.Request(names=names)), timeout)
            if result is None:
                return {}
            out = {}
            for name, value in zip(names, result.values):
                if value.type == ParameterType.PARAMETER_DOUBLE:
                    out[name] = value.double_value
                elif value.type == ParameterType.PARAMETER_INTEGER:
                    out[name] = float(value.integer_value)
            return out
        finally:
            self.node.destroy_client(client)

    # ---- reading what came back ---------------------------------------------------
    def window(self, t0: float, t1: float):
        """Samples with stamps in [t0, t1]: (stamps, l1, l2) arrays."""
        n = len(self.stamps)
        stamps = np.asarray(self.stamps[:n])
        keep = (stamps >= t0) & (stamps <= t1)
        return stamps[keep], np.asarray(self.l1[:n])[keep], np.asarray(self.l2[:n])[keep]

    def wait_samples_until(self, t: float, timeout: float = 2.0) -> bool:
        """Wait until a sample stamped after ``t`` has arrived."""
        deadline = time.monotonic() + timeout
        while not (self.stamps and self.stamps[-1] >= t):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def statuses(self, t0: float = -math.inf, t1: float = math.inf):
        return [(t, s) for t, s in list(self.diagnostics) if t0 <= t <= t1]

    def wait_status(self, after: float, predicate=lambda s: True, timeout: float = 2.0):
        """The first status arriving after ``after`` that satisfies ``predicate``: (t, status)."""
        deadline = time.monotonic() + timeout
        seen = 0
        while True:
            items = list(self.diagnostics)
            for t, s in items[seen:]:
                if t >= after and predicate(s):
                    return t, s
            seen = len(items)
            if time.monotonic() > deadline:
                return None
            time.sleep(0.01)

    def latest_status(self, before: float = math.inf):
        items = [(t, s) for t, s in list(self.diagnostics) if t <= before]
        return items[-1] if items else None


def status_values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def counter(status, key: str) -> int:
    try:
        return int(float(status_values(status).get(key, 0)))
    except ValueError:
        return 0


def rejected_counts(status) -> dict[str, int]:
    return {k: counter(status, k) for k in status_values(status) if k.startswith('rejected_')}


# ------------------------------------------------------------------------------------
# motion figures
# ------------------------------------------------------------------------------------

def moving_average(x: np.ndarray, n: int = 10) -> np.ndarray:
    if len(x) < n:
        return np.array([x.mean()]) if len(x) else x
    return np.convolve(x, np.ones(n) / n, mode='valid')


def excursion(x: np.ndarray) -> float:
    """Largest distance of a 10-sample average from the first 10-sample average [m]."""
    if len(x) < 2:
        return math.nan
    avg = moving_average(x)
    return float(np.max(np.abs(avg - avg[0])))


def displacement(x: np.ndarray, edge: int = 20) -> float:
    """Mean of the last ``edge`` samples minus mean of the first ``edge`` [m] (fewer
    when fewer samples came: a starved driver still gets judged)."""
    edge = min(edge, len(x) // 4)
    if edge < 1:
        return math.nan
    return float(x[-edge:].mean() - x[:edge].mean())


def stop_delay(stamps: np.ndarray, x: np.ndarray, t_event: float, tol: float,
               rest_window: float = 0.1) -> float:
    """Seconds from ``t_event`` until the rod came to rest for good: the first sample
    after which every sample stays within ``tol`` of the rest value (the median of the
    last ``rest_window`` s). inf if it was still moving at the end."""
    if len(stamps) < 10:
        return math.inf
    rest = np.median(x[stamps >= stamps[-1] - rest_window])
    off = np.abs(x - rest) > tol
    if off[-1] or np.ptp(x[stamps >= stamps[-1] - rest_window]) > 2 * tol:
        return math.inf
    if not off.any():
        return max(0.0, float(stamps[0] - t_event))
    last_off = int(np.nonzero(off)[0][-1])
    # It stopped between the last sample outside the band and the next one; inside that
    # interval, where the straight line of its motion before the event meets the rest
    # value (exact for a rod that runs at constant speed until the valves shut).
    lo, hi = float(stamps[last_off]), float(stamps[last_off + 1])
    before = (stamps < t_event) & (stamps >= t_event - 0.03)
    t_stop = hi
    if before.sum() >= 10:
        slope, offset = np.polyfit(stamps[before] - t_event, x[before], 1)
        if abs(slope) > 0:
            t_stop = min(hi, max(lo, t_event + (rest - offset) / slope))
    return t_stop - t_event


def mm(x: float) -> str:
    return f'{x * 1e3:+.3f} mm' if math.isfinite(x) else 'n/a'


def ms(x: float) -> str:
    return f'{x * 1e3:.1f} ms' if math.isfinite(x) else 'never (still moving)'


# ------------------------------------------------------------------------------------
# the suite
# ------------------------------------------------------------------------------------

class Suite:
    def __init__(self, args, driver: Driver, harness: Harness):
        self.a = args
        self.driver = driver
        self.h = harness
        self.results: dict[str, Result] = {}
        self.declared: dict[str, float] = {}
        self.selected = set(args.only) if args.only else set(CLAUSE_IDS)

    # ---- bookkeeping -----------------------------------------------------------------
    def wanted(self, *clauses: str) -> bool:
        return any(c in self.selected for c in clauses)

    def record(self, clause: str, passed: bool, figure: str, **figures):
        if clause not in self.selected or clause in self.results:
            return
        if not passed and not self.driver.running():
            figure += f' (driver exited: {self.driver.popen.returncode})'
        result = Result(clause, bool(passed), figure, figures)
        self.results[clause] = result
        print(f'{"PASS" if passed else "FAIL"}  {clause:<20} {figure}', flush=True)

    def alive_or_fail(self, *clauses: str) -> bool:
        if self.driver.running():
            return True
        for c in clauses:
            self.record(c, False, f'driver not running (exit status {self.driver.popen.returncode})')
        return False

    def still(self, t0: float, t1: float) -> tuple[bool, float, int]:
        """(no motion in [t0, t1], largest excursion [m], samples)."""
        self.h.wait_samples_until(t1, 1.0)
        stamps, l1, l2 = self.h.window(t0, t1)
        if len(stamps) < 10:
            return False, math.nan, len(stamps)
        worst = max(excursion(l1), excursion(l2))
        return worst < self.a.still_tol_m, worst, len(stamps)

    # ---- phases ----------------------------------------------------------------------
    def run(self):
        try:
            if not self.discovery():
                for c in CLAUSE_IDS:
                    self.record(c, False, 'not checked: the driver did not come up')
                return
            self.passive()
            if self.wanted('direction'):
                self.direction()
            if self.wanted('command_timeout', 'timeout_diagnostics'):
                self.command_timeout()
            for kind in BAD_CLASSES:
                if self.wanted(f'bad_{kind}'):
                    self.bad_command(kind)
            if self.wanted('bad_closes_valves'):
                self.bad_closes_valves()
            if self.wanted('two_commanders'):
                self.two_commanders()
            if self.wanted('emergency_stop', 'reset'):
                self.emergency_stop()
            self.stream_clauses()
            self.diagnostics_clause()
        finally:
            if self.wanted('shutdown'):
                self.shutdown()

    def discovery(self) -> bool:
        start = time.time()
        deadline = time.monotonic() + self.a.startup_timeout
        topic_ok = False
        while time.monotonic() < deadline and self.driver.running():
            if self.h.stamps and self.h.pub.get_subscription_count() >= 1:
                topic_ok = True
                break
            time.sleep(0.02)
        first = (self.h.arrivals[0] - start) if self.h.arrivals else math.inf
        if not topic_ok:
            why = ('the driver exited' if not self.driver.running() else
                   f'no piston_lengths within {self.a.startup_timeout:g} s' if not self.h.stamps else
                   'no duty_cycles subscriber matched')
            self.record('discovery', False, why)
            if self.driver.lines:
                print(self.driver.tail(), file=sys.stderr)
            return False
        self.estop_client = self.h.trigger_client(f'/{self.a.node_name}/emergency_stop')
        self.reset_client = self.h.trigger_client(f'/{self.a.node_name}/reset')
        services = {name: client.wait_for_service(timeout_sec=5.0)
                    for name, client in (('emergency_stop', self.estop_client),
                                         ('reset', self.reset_client))}
        params = self.h.get_parameters(['sensor_rate_hz', 'command_timeout_s', 'max_stamp_age_s',
                                        'max_stamp_lead_s'], timeout=3.0)
        self.declared = {'sensor_rate_hz': 1000.0, 'command_timeout_s': 0.05,
                         'max_stamp_age_s': 0.2, 'max_stamp_lead_s': 0.01, **params}
        if self.a.rate_hz:
            self.declared['sensor_rate_hz'] = self.a.rate_hz
        if self.a.command_timeout_s:
            self.declared['command_timeout_s'] = self.a.command_timeout_s
        source = 'from its parameters' if params else 'contract defaults'
        missing = [k for k, ok in services.items() if not ok]
        self.record('discovery', not missing,
                    f'first sample after {ms(first)}; services: '
                    + (f'missing ~/{", ~/".join(missing)}' if missing else 'emergency_stop, reset')
                    + f'; declared rate {self.declared["sensor_rate_hz"]:g} Hz, timeout '
                      f'{self.declared["command_timeout_s"] * 1e3:g} ms ({source})',
                    first_sample_s=first, services=services, declared=dict(self.declared),
                    declared_from_parameters=bool(params))
        return True

    def passive(self):
        """No command yet: 2 s of samples and diagnostics."""
        t0 = time.time()
        time.sleep(self.a.rate_window_s)
        t1 = time.time()
        self.h.wait_samples_until(t1, 1.0)
        self.passive_window = (t0, t1)
        stamps, l1, l2 = self.h.window(t0 - 10.0, t1)  # everything since the start
        drift = max(excursion(l1), excursion(l2)) if len(stamps) > 10 else math.nan
        span = float(stamps[-1] - stamps[0]) if len(stamps) > 1 else 0.0
        self.record('startup_hold', span >= 0.9 and drift < self.a.drift_tol_m,
                    f'largest drift {drift * 1e3:.4f} mm over {span:.1f} s before any command '
                    f'(limit {self.a.drift_tol_m * 1e3:g} mm)', drift_m=drift, span_s=span)
        statuses = self.h.statuses(t1 - 10.0, t1)
        if statuses:
            _, s = statuses[-1]
            valves = status_values(s).get('valves', '')
            ok = level_of(s) == 1 and valves.startswith('closed')
            self.record('startup_diagnostics', ok,
                        f'level {level_name(level_of(s))}, valves {valves!r}, message {s.message!r}',
                        level=level_of(s),
                        message=s.message, valves=valves)
        else:
            self.record('startup_diagnostics', False, 'no /diagnostics status named '
                        f'{self.a.node_name!r} within {t1 - t0:.1f} s')
        times = [t for t, _ in self.h.statuses(t0, t1)]
        self.diag_rate = ((len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0,
                          max(np.diff(times)) if len(times) > 1 else math.inf)

    def direction(self):
        if not self.alive_or_fail('direction'):
            return
        d = self.a.duty
        out = {}
        for sign, duration in ((-1, 0.25), (+1, 0.15)):
            t0 = time.time()
            t1 = self.h.stream(sign * d, sign * d, duration)
            self.h.hold()
            self.h.wait_samples_until(t1 + 0.02)
            stamps, l1, l2 = self.h.window(t0, t1 + 0.02)
            out[sign] = (displacement(l1), displacement(l2), len(stamps))
            time.sleep(0.1)
        need = self.a.move_min_m
        ok = (all(out[-1][i] < -need for i in (0, 1)) and all(out[+1][i] > need for i in (0, 1)))
        following = self.h.statuses(time.time() - 1.0)
        saw_ok = any(level_of(s) == 0 for _, s in following)
        self.record('direction', ok and saw_ok,
                    f'f=-{d:g}: dl1 {mm(out[-1][0])}, dl2 {mm(out[-1][1])} in 0.25 s; '
                    f'f=+{d:g}: dl1 {mm(out[1][0])}, dl2 {mm(out[1][1])} in 0.15 s'
                    + ('' if saw_ok else '; no level OK on /diagnostics while following'),
                    negative_m=out[-1][:2], positive_m=out[1][:2], level_ok_seen=saw_ok)

    def command_timeout(self):
        if not self.alive_or_fail('command_timeout', 'timeout_diagnostics'):
            return
        timeout = self.declared['command_timeout_s']
        margin = self.a.timeout_margin_s
        d = self.a.duty
        t_last = self.h.stream(-d, -d, 0.2)
        observe = max(0.5, timeout + margin + 0.3)
        time.sleep(observe)
        self.h.wait_samples_until(t_last + observe)
        stamps, l1, l2 = self.h.window(t_last - 0.02, t_last + observe)
        delays = [stop_delay(stamps, x, t_last, self.a.stop_tol_m) for x in (l1, l2)]
        moving_before = max(abs(displacement(l1[:40], 10)), abs(displacement(l2[:40], 10))) \
            if len(stamps) > 40 else 0.0
        detection = max(delays)
        when = (f'stopped {ms(detection)} after the last command' if math.isfinite(detection)
                else f'still moving {observe:g} s after the last command')
        self.record('command_timeout', detection <= timeout + margin,
                    f'pistons {when} (timeout {timeout * 1e3:g} ms + margin {margin * 1e3:g} ms)',
                    detection_s=detection, per_rod_s=delays, timeout_s=timeout, margin_s=margin,
                    moving_at_last_command_m=moving_before)
        found = self.h.wait_status(
            t_last, lambda s: level_of(s) == 2 and s.message.startswith('valves closed'),
            timeout=timeout + 1.0)
        limit = timeout + margin + 0.1
        if found:
            t, s = found
            self.record('timeout_diagnostics', t - t_last <= limit,
                        f'{s.message!r} (ERROR) {ms(t - t_last)} after the last command '
                        f'(limit {limit * 1e3:g} ms)', delay_s=t - t_last, message=s.message)
        else:
            self.record('timeout_diagnostics', False,
                        "no ERROR status 'valves closed: ...' within "
                        f'{(timeout + 1.0) * 1e3:g} ms of the last command')
        self.h.hold()
        time.sleep(max(0.1, timeout * 2))

    def bad_command(self, kind: str):
        """Invalid commands of one class at 100 Hz (their valid part would flex the arm if
        applied): nothing may move, the driver keeps publishing, /diagnostics counts them."""
        clause = f'bad_{kind}'
        if not self.alive_or_fail(clause):
            return
        d = -self.a.duty
        age = self.declared['max_stamp_age_s']
        lead = self.declared['max_stamp_lead_s']
        baseline = self.h.latest_status()
        before = rejected_counts(baseline[1]) if baseline else {}
        if kind == 'out_of_order':
            # Valid zero commands (stamped now) with the bad ones between them, all the
            # bad ones stamped just before the first valid one: older than anything the
            # driver accepted even if it lost some of the valid ones (depth 1), and
            # still younger than max_stamp_age_s, so only their order is wrong.
            t_ref = self.h.now()
            self.h.stream(0.0, 0.0, 0.04)
            duration = max(0.05, min(0.3, age - 0.08))
        else:
            duration = self.a.bad_count / 100.0
        n, k = 0, 0
        t0 = time.time()
        while time.time() - t0 < duration:
            now = self.h.now()
            if kind == 'nan':
                self.h.command(math.nan, d) if k % 2 else self.h.command(d, math.nan)
            elif kind == 'inf':
                self.h.command(math.inf, d) if k % 2 else self.h.command(d, -math.inf)
            elif kind == 'out_of_range':
                self.h.command(-1.5, -1.5) if k % 2 else self.h.command(d, -1.5)
            elif kind == 'future_stamp':
                self.h.command(d, d, stamp=now + max(0.5, 2 * lead + 0.1))
            elif kind == 'old_stamp':
                self.h.command(d, d, stamp=now - max(1.0, 2 * age))
            elif kind == 'zero_stamp':
                self.h.command(d, d, stamp=0.0)
            elif kind == 'out_of_order':
                self.h.command(0.0, 0.0, stamp=now)
                time.sleep(0.002)
                self.h.command(d, d, stamp=t_ref - 0.001)
            n += 1
            k += 1
            period = 0.004 if kind == 'out_of_order' else 0.01
            time.sleep(max(0.0, t0 + k * period - time.time()))
        t1 = time.time()
        observe_end = t1 + 0.1
        time.sleep(0.1)
        still, worst, samples = self.still(t0, observe_end)
        alive = self.driver.running() and self.h.wait_samples_until(observe_end, 1.0)
        after = self.h.wait_status(observe_end + 0.02, timeout=2.0)
        counts = rejected_counts(after[1]) if after else {}
        delta = {k: v - before.get(k, 0) for k, v in counts.items() if v != before.get(k, 0)}
        total = delta.pop('rejected_total', 0)
        counted = total >= math.ceil(0.5 * n) and bool(delta)
        reasons = ', '.join(f'{k} +{v}' for k, v in sorted(delta.items())) or 'no rejected_<reason> key'
        self.record(clause, still and alive and counted,
                    f'{n} sent: largest excursion {worst * 1e3:.4f} mm (limit '
                    f'{self.a.still_tol_m * 1e3:g} mm); rejected_total +{total} ({reasons})'
                    + ('' if alive else '; the driver stopped publishing'),
                    sent=n, excursion_m=worst, rejected_total_delta=total, rejected_delta=delta,
                    samples=samples, alive=alive)
        self.h.hold()
        time.sleep(max(0.1, 2 * self.declared['command_timeout_s']))

    def bad_closes_valves(self):
        clause = 'bad_closes_valves'
        if not self.alive_or_fail(clause):
            return
        d = self.a.duty
        timeout = self.declared['command_timeout_s']
        self.h.stream(-d, -d, 0.15)
        t_bad = self.h.command(math.nan, math.nan)
        time.sleep(0.4)
        self.h.wait_samples_until(t_bad + 0.4)
        stamps, l1, l2 = self.h.window(t_bad - 0.02, t_bad + 0.4)
        delay = max(stop_delay(stamps, x, t_bad, self.a.stop_tol_m) for x in (l1, l2))
        limit = 0.5 * timeout
        self.record(clause, delay <= limit,
                    f'pistons stopped {ms(delay)} after a NaN command (limit {limit * 1e3:g} ms = '
                    f'half the timeout)', delay_s=delay, limit_s=limit)
        self.h.hold()
        time.sleep(max(0.1, 2 * timeout))

    def two_commanders(self):
        clause = 'two_commanders'
        if not self.alive_or_fail(clause):
            return
        d = self.a.duty
        node, pub2 = self.h.second_commander()
        t_add = time.time()
        try:
            reported = self.h.wait_status(t_add, lambda s: counter(s, 'command_sources') >= 2,
                                          timeout=self.a.discovery_timeout)
            detect = reported[0] - t_add if reported else math.inf
            t0 = time.time()
            self.h.stream(-d, -d, 0.4, publishers=(self.h.pub, pub2))
            t1 = time.time()
            still, worst, _ = self.still(t0, t1 + 0.05)
            in_effect = self.h.latest_status(before=t0)  # the report that started it
            during = ([in_effect] if in_effect else []) + self.h.statuses(t0, t1)
            valves_seen = sorted({status_values(s).get('valves', '') for _, s in during})
            closed = bool(during) and all(v.startswith('closed') for v in valves_seen)
        finally:
            self.h.drop_node(node)
        t_drop = time.time()
        single = self.h.wait_status(t_drop, lambda s: counter(s, 'command_sources') <= 1,
                                    timeout=self.a.discovery_timeout)
        moved = (math.nan, math.nan)
        if single:
            time.sleep(0.05)
            t2 = time.time()
            t3 = self.h.stream(-d, -d, 0.15)
            self.h.hold()
            self.h.wait_samples_until(t3 + 0.02)
            _, l1, l2 = self.h.window(t2, t3 + 0.02)
            moved = (displacement(l1), displacement(l2))
        resumed = all(m < -self.a.move_min_m for m in moved)
        ok = bool(reported) and still and closed and bool(single) and resumed
        self.record(clause, ok,
                    f'command_sources=2 reported after {ms(detect)}; largest excursion with two '
                    f'commanders {worst * 1e3:.4f} mm; valves '
                    f'{"closed" if closed else "NOT closed"} meanwhile; one again: next command '
                    f'moved dl1 {mm(moved[0])}, dl2 {mm(moved[1])}',
                    detection_s=detect, excursion_m=worst, valves_closed=closed,
                    single_again=bool(single), resumed_m=moved, valves_seen=valves_seen)
        time.sleep(max(0.1, 2 * self.declared['command_timeout_s']))

    def emergency_stop(self):
        if not self.alive_or_fail('emergency_stop', 'reset'):
            return
        d = self.a.duty
        timeout = self.declared['command_timeout_s']
        call = {}

        def fire(t):
            if t >= 0.1 and 'future' not in call:
                from std_srvs.srv import Trigger
                call['t'] = time.time()
                call['future'] = self.estop_client.call_async(Trigger.Request())
        t_end = self.h.stream(-d, -d, 0.5, every=fire)  # valid commands keep coming
        response = self.h._wait_future(call['future'], 5.0) if 'future' in call else None
        t_call = call.get('t', math.inf)
        self.h.wait_samples_until(t_end + 0.05)
        stamps, l1, l2 = self.h.window(t_call - 0.02, t_end + 0.05)
        delay = max(stop_delay(stamps, x, t_call, self.a.stop_tol_m) for x in (l1, l2))
        # latched: a further stream of valid commands moves nothing
        t0 = time.time()
        self.h.stream(-d, -d, 0.3)
        still, worst, _ = self.still(t0, time.time() + 0.05)
        err = self.h.wait_status(t_call, lambda s: level_of(s) == 2, timeout=1.0)
        limit = timeout
        ok = bool(response and response.success) and delay <= limit and still and bool(err)
        self.record('emergency_stop', ok,
                    f'pistons stopped {ms(delay)} after the call (limit {limit * 1e3:g} ms) while valid '
                    f'commands kept coming; then {worst * 1e3:.4f} mm excursion under 0.3 s of valid '
                    f'commands; diagnostics '
                    + (f'ERROR {err[1].message!r}' if err else 'no ERROR status'),
                    stop_delay_s=delay, latched_excursion_m=worst,
                    success=bool(response and response.success), diagnostics_error=bool(err))
        if not self.wanted('reset'):
            return
        response = self.h.call_trigger(self.reset_client)
        t0 = time.time()
        time.sleep(0.25)  # no command yet: must not resume the old one
        idle_still, idle_worst, _ = self.still(t0, time.time())
        t1 = time.time()
        t2 = self.h.stream(-d, -d, 0.15)
        self.h.hold()
        self.h.wait_samples_until(t2 + 0.02)
        _, l1, l2 = self.h.window(t1, t2 + 0.02)
        moved = (displacement(l1), displacement(l2))
        resumed = all(m < -self.a.move_min_m for m in moved)
        ok = bool(response and response.success) and idle_still and resumed
        self.record('reset', ok,
                    f'reset {"accepted" if response and response.success else "REFUSED"}; '
                    f'{idle_worst * 1e3:.4f} mm excursion before the next command; next command '
                    f'moved dl1 {mm(moved[0])}, dl2 {mm(moved[1])}',
                    idle_excursion_m=idle_worst, resumed_m=moved)
        time.sleep(max(0.1, 2 * timeout))

    def rate_clause(self):
        """Samples received per 2 s window, over the whole run: the median window must be
        within 5 % of the declared rate (one window stalled by a loaded machine does not
        decide it; the slowest window is reported)."""
        t0, t1 = self.passive_window
        width = self.a.rate_window_s
        wait_until = t0 + 3 * width + 0.05  # at least 3 windows (a short --only run)
        while time.time() < wait_until and self.driver.running():
            time.sleep(0.05)
        n = len(self.h.arrivals)
        arrivals = np.asarray(self.h.arrivals[:n])
        edges = np.arange(t0, arrivals[-1] - width + 1e-9, width) if n else np.array([])
        rates = [int(np.sum((arrivals >= e) & (arrivals < e + width))) / width for e in edges]
        if not rates:
            self.record('rate', False, 'no complete window of samples')
            return
        declared = self.declared['sensor_rate_hz']
        rate = float(np.median(rates))
        error = rate / declared - 1.0
        self.record('rate', abs(error) <= 0.05,
                    f'{rate:.1f} Hz received (median of {len(rates)} windows of {width:g} s; '
                    f'slowest {min(rates):.1f}, first {rates[0]:.1f}) declared {declared:g} Hz, '
                    f'{error * 100:+.1f} %', rate_hz=rate, declared_hz=declared,
                    relative_error=error, window_rates_hz=rates, window_s=width)

    def stream_clauses(self):
        """Over every sample of the run: rate, stamps, frame_id, values."""
        if self.wanted('rate'):
            self.rate_clause()
        n = len(self.h.stamps)
        stamps = np.asarray(self.h.stamps[:n])
        arrivals = np.asarray(self.h.arrivals[:n])
        values = np.stack([np.asarray(self.h.l1[:n]), np.asarray(self.h.l2[:n])])
        if n < 2:
            for c in ('stamps', 'frame_id', 'values'):
                self.record(c, False, f'only {n} samples')
            return
        not_increasing = int(np.sum(np.diff(stamps) <= 0))
        age = arrivals - stamps
        lead, max_age = 0.01, 0.2  # what the graph's consumer (fk_node) accepts by default
        bad_age = int(np.sum((age < -lead) | (age > max_age)))
        # every stamp newer than the one before; 99 % of them inside fk_node's window (a
        # few late arrivals are the host's scheduling, a wrong clock puts all outside)
        self.record('stamps', not_increasing == 0 and bad_age <= 0.01 * n,
                    f'{n} samples: {not_increasing} not newer than the previous; arrival - stamp '
                    f'median {np.median(age) * 1e3:.2f} ms, max {age.max() * 1e3:.2f} ms, min '
                    f'{age.min() * 1e3:.2f} ms; {bad_age} outside [-{lead * 1e3:g}, {max_age * 1e3:g}] ms',
                    samples=n, not_increasing=not_increasing, age_median_s=float(np.median(age)),
                    age_max_s=float(age.max()), age_min_s=float(age.min()), bad_age=bad_age)
        frames = sorted(self.h.frame_ids)
        self.record('frame_id', frames == ['elbow_base'], f'frame_id {", ".join(map(repr, frames))}',
                    frame_ids=frames)
        finite = np.isfinite(values)
        lo, hi = LENGTH_RANGE_M
        inside = finite & (values >= lo) & (values <= hi)
        shown = values[finite]
        self.record('values', bool(inside.all()),
                    f'{int((~finite).sum())} non-finite, {int((finite & ~inside).sum())} outside range; '
                    f'seen [{shown.min() * 1e3:.3f}, {shown.max() * 1e3:.3f}] mm' if shown.size else
                    'no finite value', non_finite=int((~finite).sum()),
                    out_of_range=int((finite & ~inside).sum()),
                    min_m=float(shown.min()) if shown.size else None,
                    max_m=float(shown.max()) if shown.size else None)

    def diagnostics_clause(self):
        rate, gap = getattr(self, 'diag_rate', (0.0, math.inf))
        latest = self.h.wait_status(time.time(), timeout=2.0) or self.h.latest_status()
        if not latest:
            self.record('diagnostics', False, f'no status named {self.a.node_name!r}')
            return
        s = latest[1]
        values = status_values(s)
        missing = [k for k in REQUIRED_KEYS if k not in values]
        hardware_ok = s.hardware_id == 'elbow'
        try:
            latency_samples = int(float(values.get('latency_samples', 0)))
        except ValueError:
            latency_samples = 0
        commanded = self.wanted('direction', 'command_timeout', 'two_commanders', 'emergency_stop')
        if not commanded:  # latency is only reported once commands arrived
            missing = [k for k in missing if not k.startswith('latency_')]
        ok = (rate >= 1.9 and gap <= 0.6 and hardware_ok and not missing
              and (latency_samples > 0 or not commanded))
        self.record('diagnostics', ok,
                    f'{rate:.2f} Hz (largest gap {gap:.2f} s), hardware_id {s.hardware_id!r}, '
                    + (f'missing keys {", ".join(missing)}' if missing else
                       f'every required key; latency median {values.get("latency_median_ms")} ms, '
                       f'p99 {values.get("latency_p99_ms")} ms over {latency_samples} commands'),
                    rate_hz=rate, largest_gap_s=gap, hardware_id=s.hardware_id, missing=missing,
                    values=values)

    def shutdown(self):
        if not self.driver.running():
            self.record('shutdown', False, f'already exited (status {self.driver.popen.returncode})')
            return
        t0 = time.monotonic()
        self.driver.signal_group(signal.SIGINT)
        try:
            code = self.driver.popen.wait(5.0)
        except subprocess.TimeoutExpired:
            code = None
        took = time.monotonic() - t0
        self.record('shutdown', code == 0,
                    f'exit status {code} {took:.2f} s after SIGINT' if code is not None
                    else 'still running 5 s after SIGINT', exit_status=code, seconds=took)


def host_load(suite: Suite) -> str | None:
    """A warning when the host, not the driver, may have decided the timing clauses: the
    driver's own late_cycles share (from /diagnostics) or the load average per core."""
    notes = []
    latest = suite.h.latest_status()
    if latest:
        values = status_values(latest[1])
        try:
            cycles, late = int(values['cycles']), int(values['late_cycles'])
            if cycles and late / cycles > 0.05:
                notes.append(f'the driver started {late / cycles:.0%} of its {cycles} cycles late')
        except (KeyError, ValueError):
            pass
    try:
        per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
        if per_core > 1.0:
            notes.append(f'load average {per_core:.1f} per core')
    except OSError:
        pass
    if not notes:
        return None
    return ('host overloaded (' + '; '.join(notes) + '): the rate, timing and count figures '
            'measure the host as much as the driver')


def level_of(status) -> int:
    """DiagnosticStatus.level as an int (rclpy gives a byte field as bytes)."""
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def level_name(level: int) -> str:
    return {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}.get(level, str(level))


# ------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------

def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='elbow conformance', usage='elbow conformance [options] -- <driver command ...>',
        description='Check a hardware driver against docs/hardware_driver.md over DDS.')
    p.add_argument('--node-name', default='plant_sim_node',
                   help="the driver's node name: its services and /diagnostics status (default "
                        'plant_sim_node)')
    p.add_argument('--json', metavar='PATH', help='write every figure to PATH as JSON')
    p.add_argument('--only', type=lambda s: [c.strip() for c in s.split(',') if c.strip()],
                   default=None, metavar='CLAUSE,...', help='check only these clauses: '
                   + ', '.join(CLAUSE_IDS))
    p.add_argument('--rate-hz', type=float, default=0.0, help='declared sensor rate (default: '
                   "the driver's sensor_rate_hz parameter, else 1000)")
    p.add_argument('--command-timeout-s', type=float, default=0.0, help='declared command timeout '
                   "(default: the driver's command_timeout_s parameter, else 0.05)")
    p.add_argument('--qos-reliability', choices=('best_effort', 'reliable'), default='best_effort',
                   help='reliability of the duty_cycles publisher (default best_effort)')
    p.add_argument('--duty', type=float, default=0.3, help='duty of the test moves (default 0.3)')
    p.add_argument('--timeout-margin-s', type=float, default=0.05,
                   help='allowed on top of the command timeout for the host: a cycle of a '
                        'Python driver on a loaded 2-core machine starts up to ~15 ms late '
                        '(default 0.05)')
    p.add_argument('--still-tol-m', type=float, default=1e-4,
                   help='"no motion": 10-sample averages within this of the start (default 1e-4)')
    p.add_argument('--stop-tol-m', type=float, default=3e-5,
                   help='"stopped": every later sample within this of the rest value (default 3e-5)')
    p.add_argument('--drift-tol-m', type=float, default=2e-4,
                   help='start-up drift allowed before any command (default 2e-4)')
    p.add_argument('--move-min-m', type=float, default=5e-4,
                   help='a move counts when a rod travels at least this far (default 5e-4)')
    p.add_argument('--bad-count', type=int, default=30, help='invalid commands sent per class')
    p.add_argument('--rate-window-s', type=float, default=2.0, help='rate measurement window')
    p.add_argument('--startup-timeout', type=float, default=20.0,
                   help='seconds to wait for the first sample (default 20)')
    p.add_argument('--discovery-timeout', type=float, default=5.0,
                   help='seconds to wait for a graph change to be reported (default 5)')
    p.add_argument('--verbose', action='store_true', help="echo the driver's output to stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if '--' in argv:
        i = argv.index('--')
        options, command = argv[:i], argv[i + 1:]
    else:
        options, command = argv, []
    p = parser()
    if any(o in ('-h', '--help') for o in options):
        p.print_help()
        return EXIT_PASS
    try:
        args = p.parse_args(options)
    except SystemExit as exc:
        return EXIT_USAGE if exc.code else EXIT_PASS
    if not command:
        print('elbow conformance: error: no driver command (usage: elbow conformance [options] '
              '-- <driver command ...>)', file=sys.stderr)
        return EXIT_USAGE
    unknown = sorted(set(args.only or ()) - set(CLAUSE_IDS))
    if unknown:
        print(f'elbow conformance: error: unknown clause(s) {", ".join(unknown)} '
              f'(clauses: {", ".join(CLAUSE_IDS)})', file=sys.stderr)
        return EXIT_USAGE
    harness = Harness(args.node_name, args.qos_reliability)
    try:
        driver = Driver(command, echo=args.verbose)
    except OSError as exc:
        harness.close()
        print(f'elbow conformance: error: cannot start {command[0]!r}: {exc.strerror}', file=sys.stderr)
        return EXIT_USAGE
    print(f'conformance of {" ".join(command)} (node {args.node_name}) against '
          f'docs/hardware_driver.md', flush=True)
    suite = Suite(args, driver, harness)
    started = time.monotonic()
    try:
        suite.run()
    finally:
        driver.stop()
        harness.close()
    results = [suite.results[c] for c in CLAUSE_IDS if c in suite.results]
    failed = [r.clause for r in results if not r.passed]
    took = time.monotonic() - started
    print(f'conformance: {len(results) - len(failed)} PASS, {len(failed)} FAIL'
          + (f' ({", ".join(failed)})' if failed else '') + f' in {took:.1f} s', flush=True)
    load = host_load(suite)
    if load:
        print(f'note: {load}', flush=True)
    if failed and driver.lines:
        print('last driver output:\n' + driver.tail(), file=sys.stderr)
    if args.json:
        report = {'driver': command, 'node_name': args.node_name, 'declared': suite.declared,
                  'passed': not failed, 'seconds': took, 'host_note': load,
                  'clauses': {r.clause: {'passed': r.passed, 'figure': r.figure, **r.figures}
                              for r in results}}
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(_jsonable(report), f, indent=2)
            f.write('\n')
    return EXIT_FAIL if failed else EXIT_PASS


def _jsonable(value):
    """Plain JSON: numpy scalars/arrays as numbers/lists, inf/NaN as null."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


if __name__ == '__main__':
    sys.exit(main())
