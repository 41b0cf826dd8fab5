"""Conformance suite for a hardware driver (docs/hardware_driver.md, checked).

    elbow conformance [options] -- <driver command ...>
    python -m elbow_tools.conformance [options] -- <driver command ...>

Starts the driver command through the process manager (``elbow_tools.launcher``, its whole
process group: a wrapper script's children stop with it), plays the controller's role over
DDS from an ``Observer`` (publishes ``duty_cycles``, a second commander when it needs one,
subscribes ``piston_lengths`` and ``/diagnostics``, calls ``~/emergency_stop`` and
``~/reset``) and checks every clause of the contract a test can check.

The clauses are of two kinds:

* behavioural: what the driver does (the valves close, nothing moves on a bad command, the
  latch holds until ~/reset, the stamps increase...). They judge outcomes, never a
  deadline: every wait is a generous bound that only turns a hang into a failure, so a
  correct driver passes them on a loaded machine. ``PASS``/``FAIL``.
* timing: how fast (the sensor rate, the samples' latency, how fast the valves close after
  the timeout, an invalid command or ~/emergency_stop, the diagnostics rate, the shutdown
  time). They measure the host as much as the driver: reported (``TIME``) with their
  figures, judged (``PASS``/``FAIL``) only with ``--timing``.

One line per clause with the measured figure; exit status 0 only if every judged clause
passed (1 otherwise, 2 on a usage error). ``--json PATH`` writes every figure.

The arm starts at its rest pose (forearm extended, at the flexion hinge stop). The suite
moves the rods in short steps (duty ``--duty``, default 0.3) that end as soon as the rods
have travelled far enough to tell (2 mm), and caps every motion it provokes or waits out
(``--travel-cap-m``, 10 mm), so nothing it does, to a correct or a broken driver, can drive
a rod into a stroke end. "No motion" means no 10-sample average strays more than
``--still-tol-m`` (0.1 mm) from where it started; a rod has "stopped" once every later
sample stays within ``--stop-tol-m`` (0.03 mm) of where it came to rest.

The declared ``sensor_rate_hz`` and ``command_timeout_s`` (and the stamp limits) are read
from the driver's parameter services when it has them, else the contract's defaults (1000
Hz, 0.05 s) apply; ``--rate-hz``/``--command-timeout-s`` override.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from elbow_common.status import ERROR, LEVEL_NAMES, OK, WARN, level_of

EXIT_PASS, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
LENGTH_RANGE_M = (-0.02, 0.1)  # plausible piston elongations: metres, not millimetres
REQUIRED_KEYS = ('valves', 'rejected_total', 'latency_median_ms', 'latency_p99_ms', 'latency_max_ms',
                 'latency_samples', 'cycles', 'late_cycles', 'command_sources', 'at_end_stop')
BEHAVIOUR, TIMING = 'behaviour', 'timing'
DRIVER = 'driver'  # the driver's name in the process manager
COMMAND_RATE_HZ = 250.0  # of the suite's valid command streams
TINY_DUTY = 1e-6  # a valid command that opens the valves without moving anything


@dataclass(frozen=True)
class Clause:
    id: str
    kind: str  # BEHAVIOUR or TIMING
    requirement: str


#: every clause, in the order they are reported
CLAUSES = (
    Clause('discovery', BEHAVIOUR, 'publishes piston_lengths, subscribes duty_cycles, offers '
           '~/emergency_stop and ~/reset'),
    Clause('startup_hold', BEHAVIOUR, 'valves closed at start-up: lengths constant before any command'),
    Clause('startup_diagnostics', BEHAVIOUR, 'level WARN while waiting for the first command, '
           'valves closed'),
    Clause('direction', BEHAVIOUR, 'a valid command moves the pistons in its direction (f > 0 lengthens)'),
    Clause('command_timeout', BEHAVIOUR, 'commands stop: the valves close (the rods come to rest '
           'and stay there)'),
    Clause('timeout_diagnostics', BEHAVIOUR, "the timeout reported: level ERROR, message "
           "'valves closed: ...'"),
    Clause('bad_nan', BEHAVIOUR, 'NaN duty not applied, counted as rejected_<reason>'),
    Clause('bad_inf', BEHAVIOUR, 'Inf duty not applied, counted'),
    Clause('bad_out_of_range', BEHAVIOUR, 'duty outside [-1, 1] (1.5) not applied, counted'),
    Clause('bad_future_stamp', BEHAVIOUR, 'command stamped in the future not applied, counted'),
    Clause('bad_old_stamp', BEHAVIOUR, 'command older than max_stamp_age_s not applied, counted'),
    Clause('bad_out_of_order', BEHAVIOUR, 'command older than an applied one not applied, counted'),
    Clause('bad_zero_stamp', BEHAVIOUR, 'unstamped command (stamp 0) not applied, counted'),
    Clause('bad_nanosec', BEHAVIOUR, 'stamp with nanosec >= 1e9 (malformed) not applied, counted'),
    Clause('bad_closes_valves', BEHAVIOUR, 'an invalid command while the rods move: the valves '
           'close (the rods come to rest), the rejection counted'),
    Clause('two_commanders', BEHAVIOUR, 'a second duty_cycles publisher: every command refused, '
           'valves closed, command_sources reported; latched until ~/reset, which is refused '
           'while both publish; after it, the next command moves'),
    Clause('emergency_stop', BEHAVIOUR, '~/emergency_stop closes the valves and latches '
           '(valid commands keep coming: no motion), level ERROR'),
    Clause('reset', BEHAVIOUR, '~/reset releases the latch; valves closed until the next valid command'),
    Clause('stamps', BEHAVIOUR, 'piston_lengths stamps strictly increasing, on the system clock'),
    Clause('frame_id', BEHAVIOUR, "piston_lengths header.frame_id is 'elbow_base'"),
    Clause('values', BEHAVIOUR, f'lengths finite and in the plausible range {list(LENGTH_RANGE_M)} m'),
    Clause('diagnostics', BEHAVIOUR, 'one status named after the node, hardware_id elbow, '
           'the required keys, latency reported once commanded'),
    Clause('shutdown', BEHAVIOUR, 'SIGINT: exits with status 0'),
    Clause('rate', TIMING, "the declared sensor_rate_hz (+-5 %), from the driver's own cycle "
           'counter over its report stamps'),
    Clause('sample_latency', TIMING, "99 % of piston_lengths arrive inside fk_node's stamp window "
           '(-max_stamp_lead_s, max_stamp_age_s)'),
    Clause('timeout_delay', TIMING, 'the rods stop within command_timeout_s (+ margin) of the last '
           'command, the ERROR status 0.1 s after that'),
    Clause('bad_close_delay', TIMING, 'the rods stop within half the command timeout of an invalid '
           'command'),
    Clause('estop_delay', TIMING, 'the rods stop within the command timeout of ~/emergency_stop'),
    Clause('diagnostics_rate', TIMING, '/diagnostics at >= 2 Hz (no gap over 0.6 s)'),
    Clause('shutdown_time', TIMING, 'SIGINT: exits within 5 s'),
)
CLAUSE_IDS = tuple(c.id for c in CLAUSES)
KIND = {c.id: c.kind for c in CLAUSES}
BEHAVIOURAL_IDS = tuple(c.id for c in CLAUSES if c.kind == BEHAVIOUR)
TIMING_IDS = tuple(c.id for c in CLAUSES if c.kind == TIMING)
BAD_CLASSES = ('nan', 'inf', 'out_of_range', 'future_stamp', 'old_stamp', 'out_of_order',
               'zero_stamp', 'nanosec')


@dataclass
class Result:
    clause: str
    kind: str
    within: bool  # the figures meet the requirement
    judged: bool  # behavioural, or timing with --timing
    figure: str
    figures: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool | None:
        return self.within if self.judged else None


# ------------------------------------------------------------------------------------
# the controller's side over DDS
# ------------------------------------------------------------------------------------

class Harness:
    """The controller's role, on an ``Observer``: a duty_cycles publisher, the samples of
    piston_lengths (stamp, arrival, l1, l2 and frame ids), the driver's services and its
    /diagnostics statuses (``obs.diagnostics``)."""

    def __init__(self, driver_name: str, reliability: str):
        from elbow_msgs.msg import DutyCycles, PistonLengths, Topics
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger

        from elbow_common.names import BASE_FRAME
        from elbow_common.wire import Encoder
        from elbow_tools.observer import Observer
        self.obs = Observer('elbow_conformance', rosout=False)
        self.node = self.obs.node
        self.driver_name = driver_name
        self._DutyCycles, self._topic, self._Trigger = DutyCycles, Topics.DUTY_CYCLES, Trigger
        policy = ReliabilityPolicy.RELIABLE if reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT
        self.command_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=policy)
        sensor_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                reliability=ReliabilityPolicy.BEST_EFFORT)  # matches both
        self._encoder = Encoder(BASE_FRAME)
        # samples: stamp [s], arrival [s] (both on system time), l1, l2
        self.stamps: list[float] = []
        self.arrivals: list[float] = []
        self.l1: list[float] = []
        self.l2: list[float] = []
        self.frame_ids: set[str] = set()
        self.malformed = 0
        self.pub = self.node.create_publisher(DutyCycles, Topics.DUTY_CYCLES, self.command_qos)
        self.node.create_subscription(PistonLengths, Topics.PISTON_LENGTHS, self._on_lengths,
                                      sensor_qos, raw=True)
        self.estop_client = self.node.create_client(Trigger, f'/{driver_name}/emergency_stop')
        self.reset_client = self.node.create_client(Trigger, f'/{driver_name}/reset')

    def _on_lengths(self, data: bytes):
        from elbow_common.wire import MalformedMessage, decode
        arrival = time.time()
        try:
            sample = decode(data)
        except MalformedMessage:
            self.malformed += 1
            return
        self.frame_ids.add(sample.frame_id)
        self.stamps.append(sample.sec + sample.nanosec * 1e-9)
        self.l1.append(sample.first)
        self.l2.append(sample.second)
        self.arrivals.append(arrival)  # last: a reader takes len(arrivals) complete samples

    def close(self):
        self.obs.close()

    # ---- commands ----------------------------------------------------------------
    def now(self) -> float:
        return self.obs.now()

    def send(self, f1: float, f2: float, stamp: float | None = None, *, sec: int | None = None,
             nanosec: int | None = None, publishers=None) -> float:
        """One command (stamped now unless ``stamp`` or a raw ``sec``/``nanosec`` is given)
        from each of ``publishers`` (default ours; each stamps its own). Returns the time
        just before publishing (delivery on this host can beat publish()'s return)."""
        sent = time.time()
        for pub in publishers or (self.pub,):
            if sec is None:
                t = self.now() if stamp is None else max(stamp, 0.0)
                s, ns = int(t), int(round((t - int(t)) * 1e9))
                s, ns = (s + 1, 0) if ns >= 1_000_000_000 else (s, ns)
            else:
                s, ns = sec, nanosec
            pub.publish(self._encoder.encode(s, ns, float(f1), float(f2)))
        return sent

    def stream(self, f1: float, f2: float, *, until=lambda: False, limit_s: float,
               publishers=None) -> tuple[float, bool]:
        """Valid commands (stamped now) at COMMAND_RATE_HZ until ``until()`` or ``limit_s``.
        Returns (when the last one was sent, whether ``until()`` ended it)."""
        start = last = time.time()
        k = 0
        while True:
            if until():
                return last, True
            if time.time() - start >= limit_s:
                return last, False
            last = self.send(f1, f2, publishers=publishers)
            k += 1
            pause = start + k / COMMAND_RATE_HZ - time.time()
            if pause > 0:
                time.sleep(pause)

    def hold(self, duration: float = 0.04) -> float:
        """Valid zero commands (valves closed by command), then silence."""
        return self.stream(0.0, 0.0, limit_s=duration)[0]

    def second_commander(self):
        """(node, publisher) of a second controller on the graph (its own DDS publisher)."""
        node = self.obs.extra_node('elbow_conformance_commander2')
        return node, node.create_publisher(self._DutyCycles, self._topic, self.command_qos)

    # ---- services ----------------------------------------------------------------
    def call_async(self, client):
        return client.call_async(self._Trigger.Request())

    def trigger(self, client, timeout: float):
        """Call a Trigger client; its response, or None if it did not answer in time."""
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        return wait_future(self.call_async(client), timeout)

    # ---- what came back ----------------------------------------------------------
    def count(self) -> int:
        return len(self.arrivals)

    def _arrays(self, first: int, n: int):
        return (np.asarray(self.stamps[first:n]), np.asarray(self.l1[first:n]),
                np.asarray(self.l2[first:n]))

    def window(self, t0: float, t1: float):
        """Samples stamped in [t0, t1]: (stamps, l1, l2) arrays. Only samples that arrived
        after t0 - 1 s are looked at (a sample cannot arrive before it was taken, and a
        driver's clock more than 1 s off fails the stamps clause anyway)."""
        n = self.count()
        first = bisect.bisect_left(self.arrivals, t0 - 1.0, 0, n) if math.isfinite(t0) else 0
        stamps, l1, l2 = self._arrays(first, n)
        keep = (stamps >= t0) & (stamps <= t1)
        return stamps[keep], l1[keep], l2[keep]

    def position(self, t0: float = -math.inf, t1: float = math.inf, n: int = 10):
        """Mean (l1, l2) of the last ``n`` samples stamped in [t0, t1] (None if fewer). Only
        samples that arrived within 1 s of the interval are looked at (as ``window``); with
        no t0, the 2000 that arrived last before t1 + 1 s."""
        count = self.count()
        end = bisect.bisect_right(self.arrivals, t1 + 1.0, 0, count) if math.isfinite(t1) else count
        first = (bisect.bisect_left(self.arrivals, t0 - 1.0, 0, end) if math.isfinite(t0)
                 else max(0, end - 2000))
        stamps, l1, l2 = self._arrays(first, end)
        keep = np.nonzero((stamps >= t0) & (stamps <= t1))[0][-n:]
        if len(keep) < n:
            return None
        return np.array([l1[keep].mean(), l2[keep].mean()])

    def wait_samples_until(self, t: float, timeout: float = 5.0) -> bool:
        """Until a sample stamped after ``t`` has arrived."""
        deadline = time.monotonic() + timeout
        while not (self.stamps and self.stamps[self.count() - 1] >= t):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def statuses(self, t0: float = -math.inf, t1: float = math.inf):
        return self.obs.diagnostics.of(self.driver_name, t0, t1)

    def wait_status(self, after: float, predicate=lambda s: True, timeout: float = 5.0):
        return self.obs.diagnostics.wait(self.driver_name, predicate, after, timeout)

    def latest_status(self, before: float = math.inf):
        return self.obs.diagnostics.latest(self.driver_name, before)

    def seen_status(self, after: float, predicate) -> bool:
        return any(predicate(s) for _, s in self.statuses(after))


def wait_future(future, timeout: float):
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > deadline:
            return None
        time.sleep(0.002)
    return future.result()


def status_values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def counter(status, key: str) -> int:
    try:
        return int(float(status_values(status).get(key, 0)))
    except ValueError:
        return 0


def rejected_counts(status) -> dict[str, int]:
    return {k: counter(status, k) for k in status_values(status) if k.startswith('rejected_')}


def valves_closed(status) -> bool:
    return status_values(status).get('valves', '').startswith('closed')


# ------------------------------------------------------------------------------------
# figures (pure functions of the samples and reports)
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


def stop_delay(stamps: np.ndarray, x: np.ndarray, t_event: float, tol: float,
               rest_window: float = 0.1) -> float:
    """Seconds from ``t_event`` until the rod came to rest for good: the first sample
    after which every sample stays within ``tol`` of the rest value (the median of the
    last ``rest_window`` s). inf if it was still moving at the end."""
    if len(stamps) < 10:
        return math.inf
    tail = stamps >= stamps[-1] - rest_window
    rest = np.median(x[tail])
    off = np.abs(x - rest) > tol
    if off[-1] or np.ptp(x[tail]) > 2 * tol:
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


def driver_rate(reports: list[tuple[float, float, int]]) -> tuple[float, float] | None:
    """The driver's sensor rate from its own reports: (cycles between the first and the last
    report / the time between their stamps [Hz], that time [s]); ``reports`` are (arrival,
    report stamp, cycles). None without two reports on distinct stamps."""
    if len(reports) < 2:
        return None
    (_, s0, c0), (_, s1, c1) = reports[0], reports[-1]
    if s1 <= s0:
        return None
    return (c1 - c0) / (s1 - s0), s1 - s0


def reception_rate(arrivals: np.ndarray, t0: float, t1: float) -> float:
    """Samples that arrived in [t0, t1] per second."""
    if t1 <= t0:
        return math.nan
    return float(np.sum((arrivals >= t0) & (arrivals <= t1))) / (t1 - t0)


def mm(x: float) -> str:
    return f'{x * 1e3:+.3f} mm' if math.isfinite(x) else 'n/a'


def ms(x: float) -> str:
    return f'{x * 1e3:.1f} ms' if math.isfinite(x) else 'never'


# ------------------------------------------------------------------------------------
# the suite
# ------------------------------------------------------------------------------------

class Suite:
    def __init__(self, args, graph, harness: Harness):
        self.a = args
        self.graph = graph  # the LaunchedGraph running the driver under DRIVER
        self.h = harness
        self.results: dict[str, Result] = {}
        self.declared: dict[str, float] = {}
        self.selected = set(args.only) if args.only else set(CLAUSE_IDS)
        self.started = time.time()
        self.last_move_s = 0.0  # how long move() last streamed its command [s]

    # ---- bookkeeping -----------------------------------------------------------------
    def wanted(self, *clauses: str) -> bool:
        return any(c in self.selected for c in clauses)

    def driver_running(self) -> bool:
        return DRIVER in self.graph.running()

    def driver_status(self) -> int | None:
        return self.graph.returncodes()[DRIVER]

    def record(self, clause: str, within: bool, figure: str, **figures):
        if clause not in self.selected or clause in self.results:
            return
        if not within and not self.driver_running():
            figure += f' (driver exited: {self.driver_status()})'
        judged = KIND[clause] == BEHAVIOUR or self.a.timing
        result = Result(clause, KIND[clause], bool(within), judged, figure, figures)
        self.results[clause] = result
        tag = ('PASS' if within else 'FAIL') if judged else 'TIME'
        print(f'{tag}  {clause:<20} {figure}', flush=True)

    def alive_or_fail(self, *clauses: str) -> bool:
        if self.driver_running():
            return True
        for c in clauses:
            self.record(c, False, f'driver not running (exit status {self.driver_status()})')
        return False

    def still(self, t0: float, t1: float) -> tuple[bool, float, int]:
        """(no motion in [t0, t1], largest excursion [m], samples). A window with fewer
        than 20 samples (a starved driver or observer) is extended past t1 until it has
        them (bounded): it comes after what is judged, with nothing commanded."""
        self.h.wait_samples_until(t1)
        deadline = time.monotonic() + self.a.discovery_timeout
        while True:
            stamps, l1, l2 = self.h.window(t0, t1)
            if len(stamps) >= 20 or time.monotonic() > deadline:
                break
            t1 = max(t1, time.time())
            time.sleep(0.05)
        if len(stamps) < 10:
            return False, math.nan, len(stamps)
        worst = max(excursion(l1), excursion(l2))
        return worst < self.a.still_tol_m, worst, len(stamps)

    def settle(self):
        """Zero commands, then a pause longer than the timeout: the valves closed, the
        driver timed out, as every clause expects to find it."""
        self.h.hold()
        time.sleep(max(0.1, 2 * self.declared['command_timeout_s']))

    # ---- motion ------------------------------------------------------------------------
    def travel(self, since: float, base) -> np.ndarray:
        """|position now - base| per rod [m] (zeros while too few samples)."""
        pos = self.h.position(since)
        return np.zeros(2) if pos is None or base is None else np.abs(pos - base)

    def move(self, f: float, target_m: float, *, publishers=None, limit_s: float = 5.0):
        """Stream (f, f) until both rods travelled ``target_m`` (or one the travel cap, or
        ``limit_s``), then zero commands. Returns (dl1, dl2) [m], start to rest."""
        t0 = time.time()
        base = self.h.position(t1=t0)

        def far_enough():
            d = self.travel(t0, base)
            return bool(d.min() >= target_m or d.max() >= self.a.travel_cap_m)
        t_last, _ = self.h.stream(f, f, until=far_enough, limit_s=limit_s, publishers=publishers)
        self.last_move_s = t_last - t0  # for the failure message: how long it was commanded
        t_end = self.h.hold()
        self.h.wait_samples_until(t_end + 0.1)
        after = self.h.position(t_end + 0.01)
        if base is None or after is None:
            return (math.nan, math.nan)
        return tuple(float(v) for v in after - base)

    def start_moving(self, f: float, limit_s: float = 5.0) -> tuple[float, bool]:
        """Stream (f, f) until both rods move (``--move-min-m``); (last sent, moving)."""
        t0 = time.time()
        base = self.h.position(t1=t0)
        return self.h.stream(f, f, until=lambda: bool(self.travel(t0, base).min() >= self.a.move_min_m),
                             limit_s=limit_s)

    def watch_stop(self, t_event: float, limit_s: float = 5.0, rest_s: float = 0.2):
        """After ``t_event`` (no more valid commands): until both rods rest for ``rest_s``,
        one travels the cap, or ``limit_s``. Returns (stopped, stop delay per rod [s],
        travel after t_event [m])."""
        base = self.h.position(t1=t_event, n=5)
        deadline = time.monotonic() + limit_s
        while True:
            time.sleep(0.02)
            stamps, l1, l2 = self.h.window(t_event - 0.03, math.inf)
            moved = self.travel(t_event, base)
            delays = [stop_delay(stamps, x, t_event, self.a.stop_tol_m, rest_s) for x in (l1, l2)]
            if moved.max() >= self.a.travel_cap_m:
                return False, delays, float(moved.max())
            if len(stamps) and all(math.isfinite(d) for d in delays) \
                    and stamps[-1] >= t_event + max(delays) + rest_s:
                return True, delays, float(moved.max())
            if time.monotonic() > deadline:
                return False, delays, float(moved.max())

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
            if self.wanted('command_timeout', 'timeout_diagnostics', 'timeout_delay'):
                self.command_timeout()
            for kind in BAD_CLASSES:
                if self.wanted(f'bad_{kind}'):
                    self.bad_command(kind)
            if self.wanted('bad_closes_valves', 'bad_close_delay'):
                self.bad_closes_valves()
            if self.wanted('two_commanders'):
                self.two_commanders()
            if self.wanted('emergency_stop', 'estop_delay', 'reset'):
                self.emergency_stop()
            self.stream_clauses()
            self.diagnostics_clause()
        finally:
            if self.wanted('shutdown', 'shutdown_time'):
                self.shutdown()

    def discovery(self) -> bool:
        start = time.time()
        deadline = time.monotonic() + self.a.startup_timeout
        up = False
        while time.monotonic() < deadline and self.driver_running():
            if self.h.count() and self.h.pub.get_subscription_count() >= 1:
                up = True
                break
            time.sleep(0.02)
        first = (self.h.arrivals[0] - start) if self.h.count() else math.inf
        if not up:
            why = ('the driver exited' if not self.driver_running() else
                   f'no piston_lengths within {self.a.startup_timeout:g} s' if not self.h.count() else
                   'no duty_cycles subscriber matched')
            self.record('discovery', False, why)
            return False
        node = f'/{self.a.node_name}'
        services = self.h.obs.wait_for_services([f'{node}/emergency_stop', f'{node}/reset'],
                                                timeout=self.a.discovery_timeout)
        for client in (self.h.estop_client, self.h.reset_client):
            client.wait_for_service(timeout_sec=self.a.discovery_timeout)
        names = ['sensor_rate_hz', 'command_timeout_s', 'max_stamp_age_s', 'max_stamp_lead_s']
        try:
            params = {k: float(v) for k, v in self.h.obs.get_parameters(node, names, timeout=5.0).items()
                      if isinstance(v, (int, float))}
        except TimeoutError:
            params = {}
        self.declared = {'sensor_rate_hz': 1000.0, 'command_timeout_s': 0.05,
                         'max_stamp_age_s': 0.2, 'max_stamp_lead_s': 0.01, **params}
        if self.a.rate_hz:
            self.declared['sensor_rate_hz'] = self.a.rate_hz
        if self.a.command_timeout_s:
            self.declared['command_timeout_s'] = self.a.command_timeout_s
        source = 'from its parameters' if params else 'contract defaults'
        missing = [s.rsplit('/', 1)[1] for s, ok in services.items() if not ok]
        self.record('discovery', not missing,
                    f'first sample after {ms(first)}; services: '
                    + (f'missing ~/{", ~/".join(missing)}' if missing else 'emergency_stop, reset')
                    + f'; declared rate {self.declared["sensor_rate_hz"]:g} Hz, timeout '
                      f'{self.declared["command_timeout_s"] * 1e3:g} ms ({source})',
                    first_sample_s=first, services=services, declared=dict(self.declared),
                    declared_from_parameters=bool(params))
        return True

    def passive(self):
        """No command yet: ``--passive-s`` of samples and diagnostics."""
        t0 = time.time()
        time.sleep(self.a.passive_s)
        t1 = time.time()
        self.h.wait_samples_until(t1)
        self.passive_window = (t0, t1)
        stamps, l1, l2 = self.h.window(-math.inf, t1)  # everything since the start
        drift = max(excursion(l1), excursion(l2)) if len(stamps) >= 20 else math.nan
        self.record('startup_hold', len(stamps) >= 20 and drift < self.a.drift_tol_m,
                    f'largest drift {drift * 1e3:.4f} mm over {len(stamps)} samples before any '
                    f'command (limit {self.a.drift_tol_m * 1e3:g} mm)', drift_m=drift,
                    samples=len(stamps))
        latest = self.h.latest_status(before=t1) or self.h.wait_status(t1, timeout=self.a.discovery_timeout)
        if latest:
            s = latest[1]
            valves = status_values(s).get('valves', '')
            ok = level_of(s.level) == WARN and valves.startswith('closed')
            self.record('startup_diagnostics', ok,
                        f'level {LEVEL_NAMES.get(level_of(s.level), level_of(s.level))}, valves '
                        f'{valves!r}, message {s.message!r}', level=level_of(s.level),
                        message=s.message, valves=valves)
        else:
            self.record('startup_diagnostics', False, 'no /diagnostics status named '
                        f'{self.a.node_name!r}')
        times = [t for t, _ in self.h.statuses(t0, t1)]
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0
        gap = float(max(np.diff(times))) if len(times) > 1 else math.inf
        self.record('diagnostics_rate', rate >= 1.9 and gap <= 0.6,
                    f'{rate:.2f} Hz with no command (largest gap {gap:.2f} s; limits 1.9 Hz, 0.6 s)',
                    rate_hz=rate, largest_gap_s=gap)

    def direction(self):
        if not self.alive_or_fail('direction'):
            return
        d, need = self.a.duty, self.a.move_min_m
        retract = self.move(-d, self.a.step_m)
        time.sleep(0.1)
        extend = self.move(+d, self.a.step_m)
        ok = all(v < -need for v in retract) and all(v > need for v in extend)
        saw_ok = any(level_of(s.level) == OK for _, s in self.h.statuses(self.started))
        self.record('direction', ok and saw_ok,
                    f'f=-{d:g}: dl1 {mm(retract[0])}, dl2 {mm(retract[1])}; '
                    f'f=+{d:g}: dl1 {mm(extend[0])}, dl2 {mm(extend[1])} (each > {need * 1e3:g} mm '
                    'the commanded way)' + ('' if saw_ok else '; no level OK on /diagnostics while '
                                            'following')
                    + ('' if ok else f'; the last move was commanded for {self.last_move_s:.2f} s'),
                    negative_m=retract, positive_m=extend, level_ok_seen=saw_ok)
        self.settle()

    def command_timeout(self):
        if not self.alive_or_fail('command_timeout', 'timeout_diagnostics', 'timeout_delay'):
            return
        timeout = self.declared['command_timeout_s']
        t_last, moving = self.start_moving(-self.a.duty)
        stopped, delays, moved = self.watch_stop(t_last)
        self.h.hold()  # whatever the driver did: closed now (a valid zero command)
        detection = max(delays)
        self.record('command_timeout', moving and stopped,
                    (f'rods at rest {ms(detection)} after the last command, {moved * 1e3:.2f} mm '
                     'later' if stopped else
                     f'rods still moving after the last command ({moved * 1e3:.2f} mm further)')
                    + ('' if moving else '; they never moved under valid commands'),
                    stopped=stopped, detection_s=detection, per_rod_s=delays, travel_m=moved,
                    timeout_s=timeout)
        found = self.h.wait_status(
            t_last, lambda s: level_of(s.level) == ERROR and s.message.startswith('valves closed'),
            timeout=self.a.discovery_timeout)
        if found:
            t, s = found
            self.record('timeout_diagnostics', True, f'{s.message!r} (ERROR) after the last command',
                        delay_s=t - t_last, message=s.message)
        else:
            self.record('timeout_diagnostics', False,
                        "no ERROR status 'valves closed: ...' after the last command "
                        f'(waited {self.a.discovery_timeout:g} s)')
        margin = self.a.timeout_margin_s
        report = (found[0] - t_last) if found else math.inf
        limit, report_limit = timeout + margin, timeout + margin + 0.1
        self.record('timeout_delay', detection <= limit and report <= report_limit,
                    f'rods stopped {ms(detection)} after the last command (limit {limit * 1e3:g} ms), '
                    f'ERROR status after {ms(report)} (limit {report_limit * 1e3:g} ms)',
                    detection_s=detection, report_s=report, limit_s=limit,
                    report_limit_s=report_limit)
        self.settle()

    def bad_command(self, kind: str):
        """Invalid commands of one class at 100 Hz whose valid part would retract the rods if
        applied: nothing may move (the stream ends early if something does), the driver
        keeps publishing, /diagnostics counts them."""
        clause = f'bad_{kind}'
        if not self.alive_or_fail(clause):
            return
        d = -self.a.duty
        age = self.declared['max_stamp_age_s']
        lead = self.declared['max_stamp_lead_s']
        t_ref, window, period = None, self.a.bad_count / 100.0, 0.01
        if kind == 'out_of_order':
            # too late for an order check (a slow round trip): they are too old as well,
            # still refused by a correct driver; the reasons counted say which it was
            t_ref, left = self.applied_reference(age)
            window, period = max(left, 0.02), 0.004
        baseline = self.h.latest_status()
        before = rejected_counts(baseline[1]) if baseline else {}
        t0 = time.time()
        base = self.h.position(t1=t0)
        n = k = 0
        while time.time() - t0 < window or n == 0:
            now = self.h.now()
            if kind == 'nan':
                self.h.send(math.nan, d) if k % 2 else self.h.send(d, math.nan)
            elif kind == 'inf':
                self.h.send(math.inf, d) if k % 2 else self.h.send(d, -math.inf)
            elif kind == 'out_of_range':
                self.h.send(-1.5, -1.5) if k % 2 else self.h.send(d, -1.5)
            elif kind == 'future_stamp':
                self.h.send(d, d, stamp=now + max(0.5, 2 * lead + 0.1))
            elif kind == 'old_stamp':
                self.h.send(d, d, stamp=now - max(1.0, 2 * age))
            elif kind == 'zero_stamp':
                self.h.send(d, d, stamp=0.0)
            elif kind == 'nanosec':
                # sec one less, nanosec one second more: read naively it is exactly now
                whole = int(now)
                self.h.send(d, d, sec=whole - 1, nanosec=int((now - whole) * 1e9) + 1_000_000_000)
            elif kind == 'out_of_order':
                self.h.send(d, d, stamp=t_ref - 0.001)
            n += 1
            k += 1
            if self.travel(t0, base).max() >= self.a.move_min_m:
                break  # it applies them: stop before the rods go further
            time.sleep(max(0.0, t0 + k * period - time.time()))
        t1 = time.time()
        self.h.hold()  # valves closed by a valid command, whatever the driver did
        still, worst, samples = self.still(t0, t1 + 0.1)
        alive = self.driver_running() and self.h.wait_samples_until(t1 + 0.1)
        total_before = before.get('rejected_total', 0)
        after = self.h.wait_status(t1, lambda s: counter(s, 'rejected_total') > total_before,
                                   timeout=self.a.discovery_timeout) or self.h.latest_status()
        counts = rejected_counts(after[1]) if after else {}
        delta = {k: v - before.get(k, 0) for k, v in counts.items() if v != before.get(k, 0)}
        total = delta.pop('rejected_total', 0)
        counted = total >= 1 and bool(delta)
        reasons = ', '.join(f'{k} +{v}' for k, v in sorted(delta.items())) or 'no rejected_<reason> key'
        self.record(clause, still and alive and counted,
                    f'{n} sent: largest excursion {worst * 1e3:.4f} mm (limit '
                    f'{self.a.still_tol_m * 1e3:g} mm); rejected_total +{total} ({reasons})'
                    + ('' if alive else '; the driver stopped publishing'),
                    sent=n, excursion_m=worst, rejected_total_delta=total, rejected_delta=delta,
                    samples=samples, alive=alive)
        self.settle()

    def applied_reference(self, age: float) -> tuple[float, float]:
        """For out-of-order commands: valid commands that move nothing (stamped from t_ref on)
        until the driver reports it follows them, so it has applied one stamped t_ref or
        later; a command stamped just before t_ref is then older than that one, and younger
        than ``age`` (max_stamp_age_s: only its order is wrong) for the seconds left.
        Returns (t_ref, seconds left); retried while the driver takes too long to say so."""
        for _ in range(5):
            self.settle()
            # one refused command first: the driver reports ERROR, so its next OK status
            # (sent at once, on the change) answers the commands below
            t_nan = self.h.send(math.nan, math.nan)
            self.h.wait_status(t_nan, lambda s: level_of(s.level) == ERROR, self.a.discovery_timeout)
            t_ref = self.h.now()
            self.h.stream(TINY_DUTY, TINY_DUTY, limit_s=self.a.discovery_timeout,
                          until=lambda: self.h.seen_status(t_ref, lambda s: level_of(s.level) == OK))
            left = t_ref + age - 0.03 - self.h.now()
            if left >= 0.02:
                break
        return t_ref, left

    def bad_closes_valves(self):
        if not self.alive_or_fail('bad_closes_valves', 'bad_close_delay'):
            return
        timeout = self.declared['command_timeout_s']
        baseline = self.h.latest_status()
        total_before = counter(baseline[1], 'rejected_total') if baseline else 0
        _, moving = self.start_moving(-self.a.duty)
        t_bad = self.h.send(math.nan, math.nan)
        stopped, delays, moved = self.watch_stop(t_bad)
        self.h.hold()
        counted = self.h.wait_status(t_bad, lambda s: valves_closed(s)
                                     and counter(s, 'rejected_total') > total_before,
                                     timeout=self.a.discovery_timeout)
        delay = max(delays)
        self.record('bad_closes_valves', moving and stopped and bool(counted),
                    (f'rods at rest {ms(delay)} after a NaN command, {moved * 1e3:.2f} mm later' if stopped
                     else f'rods still moving after a NaN command ({moved * 1e3:.2f} mm further)')
                    + ('; valves reported closed, the NaN counted' if counted else
                       '; no status with the valves closed and the NaN counted')
                    + ('' if moving else '; the rods never moved under valid commands'),
                    stopped=stopped, delay_s=delay, travel_m=moved, counted=bool(counted))
        limit = 0.5 * timeout
        self.record('bad_close_delay', delay <= limit,
                    f'rods stopped {ms(delay)} after a NaN command (limit {limit * 1e3:g} ms = '
                    'half the timeout)', delay_s=delay, limit_s=limit)
        self.settle()

    def two_commanders(self):
        clause = 'two_commanders'
        if not self.alive_or_fail(clause):
            return
        d = self.a.duty
        wait = self.a.discovery_timeout
        problems = []
        self.h.hold()  # ours is the commander the driver knows
        node, pub2 = self.h.second_commander()
        dropped = False
        try:
            # the second one alone: its very first command must start the conflict
            t0 = time.time()
            base = self.h.position(t1=t0)
            _, reported = self.h.stream(
                -d, -d, publishers=(pub2,), limit_s=wait,
                until=lambda: self.h.seen_status(t0, lambda s: counter(s, 'command_sources') >= 2)
                or self.travel(t0, base).max() >= self.a.move_min_m)
            reported = reported and self.h.seen_status(t0, lambda s: counter(s, 'command_sources') >= 2)
            if not reported:
                problems.append('command_sources >= 2 never reported')
            # both command: every command refused, the valves reported closed
            t1 = time.time()
            self.h.stream(-d, -d, publishers=(self.h.pub, pub2), limit_s=0.3,
                          until=lambda: self.travel(t1, base).max() >= self.a.move_min_m)
            t2 = time.time()
            still_both, worst_both, _ = self.still(t0, t2 + 0.05)
            if not still_both:
                problems.append(f'moved {worst_both * 1e3:.3f} mm with two commanders')
            during = [s for _, s in self.h.statuses(t1, t2)]
            in_effect = self.h.latest_status(before=t1)
            during += [in_effect[1]] if in_effect else []
            closed = bool(during) and all(valves_closed(s) for s in during)
            if not closed:
                problems.append('valves not reported closed meanwhile')
            refused = self.h.trigger(self.h.reset_client, wait)
            if refused is None or refused.success:
                problems.append('~/reset ' + ('did not answer' if refused is None else
                                              'accepted while two commanders publish'))
            self.h.obs.drop(node)
            dropped = True
            # one left: still latched until ~/reset
            t3 = time.time()
            self.h.stream(-d, -d, limit_s=0.3, until=lambda: self.travel(t3, base).max() >= self.a.move_min_m)
            t4 = time.time()
            still_latched, worst_latched, _ = self.still(t3, t4 + 0.05)
            if not still_latched:
                problems.append(f'moved {worst_latched * 1e3:.3f} mm once the second one left, '
                                'before ~/reset')
            self.h.hold()
        finally:
            if not dropped:
                self.h.obs.drop(node)
        # ~/reset once the driver sees one publisher (its graph catches up: retried)
        deadline = time.monotonic() + wait
        accepted = None
        while time.monotonic() < deadline:
            accepted = self.h.trigger(self.h.reset_client, wait)
            if accepted is not None and accepted.success:
                break
            time.sleep(0.2)
        if accepted is None or not accepted.success:
            problems.append('~/reset refused with one commander left'
                            + (f' ({accepted.message})' if accepted is not None else ''))
        t5 = time.time()
        time.sleep(0.25)
        idle_still, idle_worst, _ = self.still(t5, time.time())
        if not idle_still:
            problems.append(f'moved {idle_worst * 1e3:.3f} mm after ~/reset before any command')
        moved = self.move(-d, self.a.step_m)
        resumed = all(m < -self.a.move_min_m for m in moved)
        if not resumed:
            problems.append('the next command did not move')
        self.record(clause, not problems,
                    ('; '.join(problems) if problems else
                     'refused every command and reported command_sources >= 2, latched after the '
                     'second left, ~/reset refused with two and accepted with one')
                    + f'; next command moved dl1 {mm(moved[0])}, dl2 {mm(moved[1])}',
                    reported=reported, valves_closed=closed, excursion_m=worst_both,
                    latched_excursion_m=worst_latched, resumed_m=moved, problems=problems)
        self.settle()

    def emergency_stop(self):
        if not self.alive_or_fail('emergency_stop', 'estop_delay', 'reset'):
            return
        d = self.a.duty
        wait = self.a.discovery_timeout
        timeout = self.declared['command_timeout_s']
        _, moving = self.start_moving(-d)
        call = {'t': time.time(), 'future': self.h.call_async(self.h.estop_client)}
        call['future'].add_done_callback(lambda _: call.setdefault('reply_t', time.time()))
        # valid commands keep coming, until 0.3 s after the answer
        t_end, _ = self.h.stream(-d, -d, limit_s=wait,
                                 until=lambda: time.time() >= call.get('reply_t', math.inf) + 0.3)
        response = call['future'].result() if call['future'].done() else None
        t_call, t_reply = call['t'], call.get('reply_t', math.inf)
        self.h.wait_samples_until(t_end + 0.05)
        still, worst, _ = self.still(t_reply, t_end + 0.05) if math.isfinite(t_reply) else (False, math.nan, 0)
        stamps, l1, l2 = self.h.window(t_call - 0.03, t_end + 0.05)
        delay = max(stop_delay(stamps, x, t_call, self.a.stop_tol_m) for x in (l1, l2))
        err = self.h.wait_status(t_call, lambda s: level_of(s.level) == ERROR, timeout=wait)
        accepted = bool(response and response.success)
        self.record('emergency_stop', moving and accepted and still and bool(err),
                    f'~/emergency_stop {"accepted" if accepted else "REFUSED or unanswered"}; '
                    f'{worst * 1e3:.4f} mm excursion under valid commands after it; diagnostics '
                    + (f'ERROR {err[1].message!r}' if err else 'no ERROR status')
                    + ('' if moving else '; the rods never moved before it'),
                    latched_excursion_m=worst, success=accepted, diagnostics_error=bool(err))
        self.record('estop_delay', delay <= timeout,
                    f'rods stopped {ms(delay)} after the call (limit {timeout * 1e3:g} ms)',
                    delay_s=delay, limit_s=timeout)
        self.h.hold()
        if not self.wanted('reset'):
            self.settle()
            return
        response = self.h.trigger(self.h.reset_client, wait)
        t0 = time.time()
        time.sleep(0.25)  # no command yet: must not resume the old one
        idle_still, idle_worst, _ = self.still(t0, time.time())
        moved = self.move(-d, self.a.step_m)
        resumed = all(m < -self.a.move_min_m for m in moved)
        ok = bool(response and response.success) and idle_still and resumed
        self.record('reset', ok,
                    f'reset {"accepted" if response and response.success else "REFUSED"}; '
                    f'{idle_worst * 1e3:.4f} mm excursion before the next command; next command '
                    f'moved dl1 {mm(moved[0])}, dl2 {mm(moved[1])}',
                    idle_excursion_m=idle_worst, resumed_m=moved)
        self.settle()

    def stream_clauses(self):
        """Over every sample of the run: stamps, frame_id, values; rate and latency."""
        n = self.h.count()
        stamps = np.asarray(self.h.stamps[:n])
        arrivals = np.asarray(self.h.arrivals[:n])
        values = np.stack([np.asarray(self.h.l1[:n]), np.asarray(self.h.l2[:n])])
        if self.wanted('rate'):
            self.rate_clause(arrivals)
        if n < 2:
            for c in ('stamps', 'frame_id', 'values', 'sample_latency'):
                self.record(c, False, f'only {n} samples')
            return
        not_increasing = int(np.sum(np.diff(stamps) <= 0))
        age = arrivals - stamps
        clock_ok = abs(float(np.median(age))) < 1.0  # a wrong clock is off by far more
        self.record('stamps', not_increasing == 0 and clock_ok,
                    f'{n} samples: {not_increasing} not newer than the previous; arrival - stamp '
                    f'median {np.median(age) * 1e3:.2f} ms (on the system clock: within 1 s)',
                    samples=n, not_increasing=not_increasing, age_median_s=float(np.median(age)))
        lead, max_age = self.declared['max_stamp_lead_s'], self.declared['max_stamp_age_s']
        bad_age = int(np.sum((age < -lead) | (age > max_age)))
        self.record('sample_latency', bad_age <= 0.01 * n,
                    f'arrival - stamp median {np.median(age) * 1e3:.2f} ms, max {age.max() * 1e3:.2f} '
                    f'ms, min {age.min() * 1e3:.2f} ms; {bad_age} of {n} outside [-{lead * 1e3:g}, '
                    f'{max_age * 1e3:g}] ms (limit 1 %)', age_median_s=float(np.median(age)),
                    age_max_s=float(age.max()), age_min_s=float(age.min()), bad_age=bad_age)
        frames = sorted(self.h.frame_ids)
        self.record('frame_id', frames == ['elbow_base'] and not self.h.malformed,
                    f'frame_id {", ".join(map(repr, frames))}'
                    + (f'; {self.h.malformed} malformed samples' if self.h.malformed else ''),
                    frame_ids=frames, malformed=self.h.malformed)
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

    def rate_clause(self, arrivals: np.ndarray):
        """The driver's rate from its own cycle counter between its first and last report
        of the run (the report stamps: the driver's clock), beside what reached us."""
        reports = []
        for t, stamp, status in self.h.obs.diagnostics.stamped(self.a.node_name, self.started):
            if 'cycles' in status_values(status):
                reports.append((t, stamp, counter(status, 'cycles')))
        measured = driver_rate(reports)
        if measured is None:
            self.record('rate', False, f'fewer than two reports with a cycles counter '
                        f'({len(reports)} seen)', reports=len(reports))
            return
        rate, span = measured
        declared = self.declared['sensor_rate_hz']
        error = rate / declared - 1.0
        received = reception_rate(arrivals, reports[0][0], reports[-1][0])
        self.record('rate', abs(error) <= 0.05,
                    f"{rate:.1f} Hz by the driver's own counter ({reports[-1][2] - reports[0][2]} "
                    f'cycles in {span:.1f} s of its stamps), declared {declared:g} Hz, '
                    f'{error * 100:+.1f} %; received here {received:.1f} Hz',
                    rate_hz=rate, declared_hz=declared, relative_error=error, span_s=span,
                    received_hz=received, reports=len(reports))

    def diagnostics_clause(self):
        latest = self.h.wait_status(time.time(), timeout=self.a.discovery_timeout) or self.h.latest_status()
        if not latest:
            self.record('diagnostics', False, f'no status named {self.a.node_name!r}')
            return
        s = latest[1]
        values = status_values(s)
        missing = [k for k in REQUIRED_KEYS if k not in values]
        hardware_ok = s.hardware_id == 'elbow'
        commanded = self.wanted('direction', 'command_timeout', 'two_commanders', 'emergency_stop')
        if not commanded:  # latency is only reported once commands arrived
            missing = [k for k in missing if not k.startswith('latency_')]
        latency_samples = counter(s, 'latency_samples')
        ok = hardware_ok and not missing and (latency_samples > 0 or not commanded)
        self.record('diagnostics', ok,
                    f'hardware_id {s.hardware_id!r}, '
                    + (f'missing keys {", ".join(missing)}' if missing else
                       f'every required key; latency median {values.get("latency_median_ms")} ms, '
                       f'p99 {values.get("latency_p99_ms")} ms over {latency_samples} commands'),
                    hardware_id=s.hardware_id, missing=missing, values=values)

    def shutdown(self):
        if not self.driver_running():
            for c in ('shutdown', 'shutdown_time'):
                self.record(c, False, f'already exited (status {self.driver_status()})')
            return
        t0 = time.monotonic()
        self.graph.kill(DRIVER, signal.SIGINT)  # its whole process group
        code = self.graph.wait_exit(DRIVER, self.a.shutdown_timeout)
        took = time.monotonic() - t0
        self.record('shutdown', code == 0,
                    f'exit status {code} {took:.2f} s after SIGINT' if code is not None
                    else f'still running {self.a.shutdown_timeout:g} s after SIGINT',
                    exit_status=code, seconds=took)
        self.record('shutdown_time', code is not None and took <= 5.0,
                    f'exited {took:.2f} s after SIGINT (limit 5 s)' if code is not None
                    else f'still running {took:.1f} s after SIGINT', seconds=took)


def host_load(suite: Suite) -> str | None:
    """A warning when the host, not the driver, may have decided the timing figures: the
    driver's own late_cycles share (from /diagnostics) or the load average per core."""
    notes = []
    latest = suite.h.latest_status()
    if latest:
        cycles, late = counter(latest[1], 'cycles'), counter(latest[1], 'late_cycles')
        if cycles and late / cycles > 0.05:
            notes.append(f'the driver started {late / cycles:.0%} of its {cycles} cycles late')
    try:
        per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
        if per_core > 1.0:
            notes.append(f'load average {per_core:.1f} per core')
    except OSError:
        pass
    if not notes:
        return None
    return ('host overloaded (' + '; '.join(notes) + '): the timing figures measure the host '
            'as much as the driver')


# ------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------

def _clause_list(text: str) -> list[str]:
    out = []
    for item in (c.strip() for c in text.split(',')):
        if item == BEHAVIOUR:
            out += BEHAVIOURAL_IDS
        elif item == TIMING:
            out += TIMING_IDS
        elif item:
            out.append(item)
    return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='elbow conformance', usage='elbow conformance [options] -- <driver command ...>',
        description='Check a hardware driver against docs/hardware_driver.md over DDS.')
    p.add_argument('--node-name', default='plant_sim_node',
                   help="the driver's node name: its services and /diagnostics status (default "
                        'plant_sim_node)')
    p.add_argument('--json', metavar='PATH', help='write every figure to PATH as JSON')
    p.add_argument('--only', type=_clause_list, default=None, metavar='CLAUSE,...',
                   help=f'check only these clauses ({BEHAVIOUR} and {TIMING} name each kind): '
                   + ', '.join(CLAUSE_IDS))
    p.add_argument('--timing', action='store_true',
                   help='judge the timing clauses too (default: report their figures only)')
    p.add_argument('--rate-hz', type=float, default=0.0, help='declared sensor rate (default: '
                   "the driver's sensor_rate_hz parameter, else 1000)")
    p.add_argument('--command-timeout-s', type=float, default=0.0, help='declared command timeout '
                   "(default: the driver's command_timeout_s parameter, else 0.05)")
    from elbow_common.qos import qos_params
    reliabilities = next(q.choices for q in qos_params() if q.name == 'qos_reliability')
    p.add_argument('--qos-reliability', choices=reliabilities, default='best_effort',
                   help='reliability of the duty_cycles publisher (default best_effort)')
    p.add_argument('--duty', type=float, default=0.3, help='duty of the test moves (default 0.3)')
    p.add_argument('--step-m', type=float, default=2e-3,
                   help='a test move ends once both rods travelled this far (default 2e-3)')
    p.add_argument('--travel-cap-m', type=float, default=1e-2,
                   help='no motion the suite provokes or waits out goes further (default 1e-2)')
    p.add_argument('--timeout-margin-s', type=float, default=0.05,
                   help='timing: allowed on top of the command timeout for the host (a cycle of '
                        'a Python driver on a loaded 2-core machine starts up to ~15 ms late; '
                        'default 0.05)')
    p.add_argument('--still-tol-m', type=float, default=1e-4,
                   help='"no motion": 10-sample averages within this of the start (default 1e-4)')
    p.add_argument('--stop-tol-m', type=float, default=3e-5,
                   help='"stopped": every later sample within this of the rest value (default 3e-5)')
    p.add_argument('--drift-tol-m', type=float, default=2e-4,
                   help='start-up drift allowed before any command (default 2e-4)')
    p.add_argument('--move-min-m', type=float, default=5e-4,
                   help='a move counts when a rod travels at least this far (default 5e-4)')
    p.add_argument('--bad-count', type=int, default=30, help='invalid commands sent per class')
    p.add_argument('--passive-s', type=float, default=2.0,
                   help='seconds of samples and diagnostics before the first command (default 2)')
    p.add_argument('--startup-timeout', type=float, default=30.0,
                   help='seconds to wait for the first sample (default 30)')
    p.add_argument('--discovery-timeout', type=float, default=10.0,
                   help='seconds to wait for an answer, a report or a graph change (default 10)')
    p.add_argument('--shutdown-timeout', type=float, default=20.0,
                   help='seconds to wait for the driver to exit after SIGINT (default 20)')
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
    from elbow_tools.launcher import LaunchedGraph
    harness = Harness(args.node_name, args.qos_reliability)
    graph = LaunchedGraph(echo=args.verbose, stdout=sys.stderr, stderr=sys.stderr)
    try:
        graph.start_process(DRIVER, command, group=True)
    except OSError as exc:
        harness.close()
        print(f'elbow conformance: error: cannot start {command[0]!r}: {exc.strerror}', file=sys.stderr)
        return EXIT_USAGE
    print(f'conformance of {" ".join(command)} (node {args.node_name}) against '
          f'docs/hardware_driver.md' + ('' if args.timing else ' (timing reported, not judged)'),
          flush=True)
    suite = Suite(args, graph, harness)
    started = time.monotonic()
    try:
        suite.run()
    finally:
        graph.stop()
        harness.close()
    results = [suite.results[c] for c in CLAUSE_IDS if c in suite.results]
    judged = [r for r in results if r.judged]
    failed = [r.clause for r in judged if not r.within]
    reported = len(results) - len(judged)
    took = time.monotonic() - started
    print(f'conformance: {len(judged) - len(failed)} PASS, {len(failed)} FAIL'
          + (f' ({", ".join(failed)})' if failed else '')
          + (f', {reported} timing reported (--timing judges them)' if reported else '')
          + f' in {took:.1f} s', flush=True)
    load = host_load(suite)
    if load:
        print(f'note: {load}', flush=True)
    lines = graph.logs(DRIVER)
    if failed and lines:
        print('last driver output:\n' + '\n'.join(lines[-8:]), file=sys.stderr)
    if args.json:
        report = {'driver': command, 'node_name': args.node_name, 'declared': suite.declared,
                  'passed': not failed, 'timing_judged': args.timing, 'seconds': took,
                  'host_note': load,
                  'clauses': {r.clause: {'passed': r.passed, 'kind': r.kind, 'judged': r.judged,
                                         'within_limits': r.within, 'figure': r.figure, **r.figures}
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
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


if __name__ == '__main__':
    sys.exit(main())
