"""The elbow graph across two hosts, emulated on this machine with two network namespaces
(``netns.HostPair``): the plant, which stands for the driver on the arm's board, in one; the
reference, fk and controller nodes, as on a control computer, in the other. They find each
other over the veth with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (multicast discovery).

The test process lives in the root namespace and hears neither host. So each host runs a
recorder (topic_recorder.py, beside this module), and a ``Recording`` feeds the recorder's file
into a harness ``Watch`` as the file grows. The arm's recording holds piston_lengths,
duty_cycles as they reach the plant, and /diagnostics. The control computer's holds
controller_state and /diagnostics. Both hosts share this machine's clock, so arrival times
and header stamps from the two can be compared.

``scenario_link_cut`` brings the graph up across the link, cuts the link mid-motion,
restores it, and returns what it measured, as the harness's scenarios do.
"""

from __future__ import annotations

import base64
import importlib
import json
import math
import os
import re
import sys
import threading
import time
from pathlib import Path

import numpy as np
from elbow_msgs.msg import Topics
from rclpy.serialization import deserialize_message

from elbow_common.hazards import MAX_ROD_SPEED_M_S
from elbow_common.params import overlay
from elbow_integration_tests.harness import (
    KILL_SPEED_M_S, MIN_SPEED_M_S, PLANT, RUNNING, STILL_TOL_M, Watch, angle_error_deg,
    between, controller_gains, diag_values, fresh_pid_mismatch, level, median_error_deg,
    plant_timeout, sine_graph, stamp_s)
from elbow_integration_tests.netns import Host, HostPair

RECORDER = Path(__file__).resolve().with_name('topic_recorder.py')  # installed with this module
ARM_TOPICS = (Topics.PISTON_LENGTHS, Topics.DUTY_CYCLES, '/diagnostics')
CONTROL_TOPICS = (Topics.CONTROLLER_STATE, '/diagnostics')
CONTROLLER = 'controller_node'
SILENCE = re.compile(r'no valid command for (\d+) ms')  # CommandGuard's closing message
LOG_TIME = re.compile(r'^\[\w+\] \[(\d+\.\d+)\]')


def two_host_environment() -> dict:
    """The environment of every process on both hosts. It is the session's own, so it keeps
    the test's ROS_DOMAIN_ID (elbow_common.testing.isolate_dds) and the nodes' Fast DDS profile
    (FASTDDS_DEFAULT_PROFILES_FILE, from use_dds_profile). Discovery is opened to the subnet,
    as on two real machines."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    env.pop('ROS_STATIC_PEERS', None)
    return env


def message_class(type_name: str):
    """The class of 'pkg/msg/Type'."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


class Recording:
    """A recorder process in ``host``, started under ``name`` in ``graph``, that writes
    ``topics`` to ``path``, and ``watch``, a harness Watch that a thread feeds from the
    file as it grows."""

    def __init__(self, graph, name: str, host: Host, path: Path, topics):
        self.name, self.path, self.graph = name, Path(path), graph
        self.watch = Watch(graph=graph)
        self.path.write_text('')  # the tail may open it first: the recorder truncates this same file
        self._types: dict[str, type] = {}
        self._stop = threading.Event()
        graph.start_process(name, [*HostPair.exec_prefix(host), sys.executable, str(RECORDER),
                                   str(self.path), *topics])
        self._thread = threading.Thread(target=self._tail, name=f'{name}-tail', daemon=True)
        self._thread.start()

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until the recorder has subscribed (it says so)."""
        self.graph.wait_for_log(self.name, r'topic_recorder: recording', timeout=timeout)

    def _tail(self) -> None:
        with open(self.path, encoding='ascii') as f:
            pending = ''
            while True:
                chunk = f.readline()
                if not chunk:  # the end for now: once stopped, everything has been read
                    if self._stop.is_set():
                        return
                    self._stop.wait(0.005)
                    continue
                pending += chunk
                if pending.endswith('\n'):  # a whole line (the recorder may be mid-write)
                    self._feed(pending)
                    pending = ''

    def _feed(self, line: str) -> None:
        item = json.loads(line)
        if isinstance(item, dict):
            self._types = {topic: message_class(name) for topic, name in item['types'].items()}
            return
        topic, arrival, data = item
        self.watch.record(topic, arrival, deserialize_message(base64.b64decode(data), self._types[topic]))

    def close(self) -> None:
        """After the recorder stopped: read to the end of the file, then stop the tail."""
        self._stop.set()
        self._thread.join(10.0)


def status_in_force(watch: Watch, node: str, until: float):
    """(status, when the node published it) of the report that announced the status ``node``
    held at ``until``: its last report published before then, and the identical ones before
    it (a node repeats its status in every report) back to the first."""
    rows = [(s, p) for _, s, p in list(watch.diags) if s.name == node and p < until]
    assert rows, f'no report from {node} before {until:.3f}'
    status, published = rows[-1]
    for s, p in reversed(rows):
        if s.message != status.message or level(s) != level(status):
            break
        status, published = s, p
    return status, published


def first_row(rows: list, since: float, predicate):
    """The first row arriving at or after ``since`` for which ``predicate(row)`` holds, or None."""
    return next((r for r in between(rows, since) if predicate(r)), None)


def opening(row) -> bool:
    """A duty_cycles row that opens a valve (the watchdog's f = 0 does not)."""
    return (row[2], row[3]) != (0.0, 0.0)


def sample_period(specs) -> float:
    """The plant's sensor period [s], as its spec configures it."""
    from elbow_driver.driver_node import driver_params
    spec = next(s for s in specs if s.name == PLANT)
    rate = {k: v for k, v in spec.parameters.get(PLANT, {}).items() if k == 'sensor_rate_hz'}
    return 1.0 / float(overlay(driver_params(), rate)['sensor_rate_hz'])


def _max_sample_gap(rows: np.ndarray) -> float:
    return float(np.max(np.diff(rows[:, 0]))) if len(rows) > 1 else math.inf


def bring_up_across(graph, hosts: HostPair, arm: Recording, control: Recording, specs,
                    timeout: float = 90.0, settle_s: float = 1.5) -> dict:
    """Start the plant in ``hosts.arm`` and the other nodes in ``hosts.control``. Wait until
    the loop closes across the link: the controller RUNNING, on measurements that crossed
    from the arm, and the plant given an opening command that crossed back. Then wait
    ``settle_s`` s more of tracking. Returns the times it saw, relative to the start."""
    started = time.time()
    graph.start([s for s in specs if s.name == PLANT], prefix=hosts.exec_prefix(hosts.arm))
    graph.start([s for s in specs if s.name != PLANT], prefix=hosts.exec_prefix(hosts.control))
    aw, cw = arm.watch, control.watch
    running_at, _ = cw.wait_mode(RUNNING, started, timeout)
    commanded = aw.wait(lambda: first_row(aw.duty, started, opening), timeout,
                        'an opening duty_cycles reaching the arm')
    closed_at = max(running_at, commanded[0])
    cw.wait(lambda: cw.states and cw.states[-1][0] > closed_at + settle_s, timeout,
            f'{settle_s} s of tracking')
    up = {s.name: first_log_time(graph, s.name) for s in specs}
    return {'nodes_up_s': max(up.values()) - started, 'loop_closed_s': closed_at - started,
            # every node up (its first log line) -> a sample and a command across the link
            'discovery_s': closed_at - max(up.values()), 'tracking_from': closed_at + settle_s}


def first_log_time(graph, name: str) -> float:
    """When ``name`` logged its first line (the node prints one when it is up, e.g. the
    plant's 'waiting for the first valid command'), from the time rcutils puts in it
    (the default format: '[LEVEL] [<seconds>] [node]: ...'); NaN if it has none."""
    for line in graph.logs(name):
        found = LOG_TIME.search(line)
        if found:
            return float(found.group(1))
    return math.nan


def wait_moving_under_control(arm: Watch, control: Watch, min_speed: float, timeout: float = 30.0) -> float:
    """Until a piston moves at >= ``min_speed`` (seen on the arm) while the controller
    tracks (its last 50 ms of controller_state RUNNING, seen on the computer)."""
    def ready():
        recent = between(control.states, time.time() - 0.05)
        if not recent or any(m.mode != RUNNING for _, m in recent):
            return 0.0
        v = arm.speed()
        return v if v >= min_speed else 0.0
    return arm.wait(ready, timeout, f'piston moving at >= {min_speed * 1e3:.0f} mm/s under control')


def scenario_link_cut(graph, hosts: HostPair, workdir: Path, cut_side: str = 'control',
                      track_s: float = 5.0, outage_s: float = 3.0,
                      resume_window_s: tuple[float, float] = (1.5, 3.5)) -> dict:
    """The sine graph across the link. After ``track_s`` of tracking (5 s: one period of the
    sine), mid-motion, take ``cut_side``'s end of the cable down ('arm' or 'control') for
    ``outage_s``. That is longer than the nodes' 2 s DDS lease, so each side drops the
    other's participants and has to discover them again. Then bring it up again. Measured,
    on the arm: the plant's status through the outage, its last valid command, how far the
    rods went after it, and whether they held. On the computer: the controller's modes and
    PID terms while the measurements were missing, its first cycle after the link came
    back, and the tracking error before and after."""
    arm = Recording(graph, 'recorder_arm', hosts.arm, workdir / 'arm.jsonl', ARM_TOPICS)
    control = Recording(graph, 'recorder_control', hosts.control, workdir / 'control.jsonl', CONTROL_TOPICS)
    try:
        arm.wait_ready()
        control.wait_ready()
        return _link_cut(graph, hosts, arm, control, cut_side, track_s, outage_s, resume_window_s)
    finally:
        graph.stop()  # the recorders flush their files when stopped; then read them to the end
        arm.close()
        control.close()


def _link_cut(graph, hosts: HostPair, arm: Recording, control: Recording, cut_side: str,
              track_s: float, outage_s: float, resume_window_s: tuple[float, float]) -> dict:
    aw, cw = arm.watch, control.watch
    specs = sine_graph()
    up = bring_up_across(graph, hosts, arm, control, specs)
    timeout, period = plant_timeout(specs), sample_period(specs)
    gains, nominal = controller_gains(specs)
    cw.wait(lambda: cw.states and cw.states[-1][0] > up['tracking_from'] + track_s, track_s + 30.0,
            f'{track_s} s of tracking across the link')
    # as fast as the sine moves a rod for a good part of each period (it peaks at ~50 mm/s)
    speed = wait_moving_under_control(aw, cw, KILL_SPEED_M_S)
    cut_host = hosts.arm if cut_side == 'arm' else hosts.control

    cut_at = time.time()
    hosts.set_link(cut_host, up=False)
    cut_done = time.time()
    time.sleep(max(0.0, cut_at + outage_s - time.time()))  # the outage itself: nothing is judged on it
    restore_at = time.time()
    hosts.set_link(cut_host, up=True)
    aw.wait_lengths_until(restore_at)
    for watch, node in ((aw, PLANT), (cw, CONTROLLER)):
        watch.wait(lambda: any(p >= restore_at for _, s, p in between(watch.diags, restore_at)
                               if s.name == node), 30.0, f'a {node} report after the link came back')

    # -- the arm's side: the status the plant held through the outage, from the report that
    # announced it (the load may have closed and reopened the valves before the cut took)
    closed, close_at = status_in_force(aw, PLANT, restore_at)
    found = SILENCE.search(closed.message)
    silence_s = int(found.group(1)) * 1e-3 if found else math.nan
    last_valid = close_at - silence_s  # the plant's own account of its last valid command
    crossed = between(aw.duty, cut_at - 1.0, restore_at)  # every command, valid or refused
    late_crossings = [r for r in crossed if r[0] >= cut_done + 0.5]  # the link is down by then
    # The valves can be open from one tick before the last valid command (the simulator
    # applies a command over the tick interval it ends) to the first tick after the
    # timeout. Ticks are one period apart, unless the plant was stalled: take the
    # longest gap between its samples there (samples the recorder missed only lengthen it).
    tick = max(period, _max_sample_gap(aw.lengths_array(last_valid - 2 * period, close_at + 0.05)))
    before_valid = aw.lengths_array(last_valid - 0.05, last_valid)
    moved = aw.lengths_array(last_valid, restore_at)
    travel = (float(np.max(np.abs(moved[:, 1:] - before_valid[-1, 1:])))
              if len(before_valid) and len(moved) else math.nan)
    travel_bound = MAX_ROD_SPEED_M_S * (timeout + 2.0 * tick) + STILL_TOL_M
    hold_deviation = aw.max_deviation(close_at + 0.02, restore_at)
    controller_held, _ = status_in_force(cw, CONTROLLER, restore_at)

    # -- back: the controller's first cycle on a measurement from after the cut
    def resumed():
        return next(((t, m) for t, m in between(cw.states, cut_at)
                     if m.mode == RUNNING and stamp_s(m.header) >= cut_done), None)
    first_at, first = cw.wait(resumed, 60.0, 'controller RUNNING after the link came back')
    plant_follows = aw.wait(lambda: first_row(aw.duty, restore_at, opening), 60.0,
                            'an opening command reaching the arm after the link came back')
    cw.wait(lambda: cw.states and cw.states[-1][0] > first_at + resume_window_s[1], 30.0,
            f'{resume_window_s[1]} s of tracking after the resume')
    moving_after = aw.wait_moving(MIN_SPEED_M_S, timeout=30.0)

    # by stamp (the measurement each state acted on; a watchdog hold's: when it held)
    stamped = sorted(((stamp_s(m.header), m) for _, m in list(cw.states)), key=lambda x: x[0])
    last_running = max(t for t, m in stamped if m.mode == RUNNING and t < cut_done)
    first_stamp = stamp_s(first.header)
    during = [m for t, m in stamped if last_running < t < first_stamp]
    before = [m for m in cw.states_since(up['tracking_from'], cut_at) if m.mode == RUNNING]
    window = cw.states_since(first_at + resume_window_s[0], first_at + resume_window_s[1])
    after = [m for m in window if m.mode == RUNNING]
    return {'cut_side': cut_side, 'outage_s': restore_at - cut_at, 'speed_at_cut_m_s': speed,
            'cut_took_s': cut_done - cut_at,  # `ip link set down` (1.6 s once, with two CPU hogs)
            **{k: v for k, v in up.items() if k != 'tracking_from'},
            'error_before_deg': median_error_deg(before),
            'error_before_p95_deg': float(np.percentile([angle_error_deg(m) for m in before], 95)),
            'running_before': len(before),
            # the arm's side
            'plant_message': closed.message, 'plant_level': level(closed),
            'plant_valves': diag_values(closed).get('valves', ''),
            'plant_silence_s': silence_s, 'timeout_s': timeout, 'tick_s': tick,
            'closed_after_cut_s': close_at - cut_at, 'last_valid_after_cut_s': last_valid - cut_at,
            'last_crossing_after_cut_s': crossed[-1][0] - cut_at if crossed else math.nan,
            'late_crossings': len(late_crossings),
            'travel_after_last_valid_m': travel, 'travel_bound_m': travel_bound,
            'hold_deviation_m': hold_deviation,
            # the controller's side
            'controller_message': controller_held.message,
            'modes_during': sorted({m.mode for m in during}), 'states_during': len(during),
            'max_abs_i_during': max((abs(i) for m in during for i in m.i_term), default=math.nan),
            'max_abs_duty_during': max((abs(f) for m in during for f in m.duty), default=math.nan),
            'first_stamp_after_restore_s': first_stamp - restore_at,
            'first_running_d_term': [float(d) for d in first.d_term],
            'first_running_i_term': [float(i) for i in first.i_term],
            'fresh_pid_mismatch': fresh_pid_mismatch(first, gains, nominal),
            'resume_s': first_at - restore_at, 'plant_follows_s': plant_follows[0] - restore_at,
            'speed_after_m_s': moving_after,
            'error_after_deg': median_error_deg(after), 'running_fraction_after': len(after) / max(1, len(window)),
            'out_of_bounds': aw.out_of_bounds() + cw.out_of_bounds()}
