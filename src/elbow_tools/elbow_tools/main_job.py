"""The main job (`make run`, `elbow job`): the simulated arm tracks the paper's trapezoids.

Starts the four nodes as separate processes over Fast DDS, records every topic to
an MCAP file, and at the end prints a summary (tracking errors per angle during
motion and at steady state, max duty, loop rate, missed cycles, sensor-to-command
latency, FK error in the loop), writes a Fig. 12-like plot and the summary as JSON
beside it. The JSON path is the last line printed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from elbow_bringup import graph as graph_mod
from elbow_eval import metrics
from elbow_common.parameter_files import parse_parameter_value
from elbow_tools.launcher import LaunchedGraph, describe_returncode
from elbow_msgs.msg import ControllerState, Topics

PLANT_TRUTH = '/plant_sim_node/true_angles'
SETTLE_S = 1.0  # hold at the profile's first pose before starting it
RECORDED = {**{'/' + t: ty for t, ty in graph_mod.TOPIC_TYPES.items()},
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            PLANT_TRUTH: 'elbow_msgs/msg/ElbowAngles'}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='elbow job', description=__doc__.splitlines()[0])
    ap.add_argument('--profile', default='trapezoid', help='reference profile (default: trapezoid)')
    ap.add_argument('--run-time', type=float, default=0.0,
                    help='seconds of reference to run; 0 = the profile duration + 2 s')
    ap.add_argument('--out', default='', help='output directory (default runs/<date-time>)')
    ap.add_argument('--executor', choices=('events', 'single_threaded'), default=None,
                    help='executor of every node (default: the nodes\' parameter files)')
    ap.add_argument('--qos', choices=('best_effort', 'reliable'), default=None,
                    help='reliability of the sensor and command topics')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='override a node parameter, e.g. controller_node.kp=150')
    ap.add_argument('--deployment', choices=graph_mod.DEPLOYMENTS, default='processes',
                    help='processes: one per node; container: reference, fk and controller in one '
                         'process, the plant in its own; single_process: all four in one')
    ap.add_argument('--realtime', action='store_true',
                    help='add config/realtime.yaml to every node (SCHED_FIFO, pinned CPUs; needs root)')
    ap.add_argument('--no-record', action='store_true', help='skip the MCAP recording')
    ap.add_argument('--quiet', action='store_true', help="don't stream the nodes' logs")
    return ap.parse_args(argv)


def overrides(args) -> dict[str, dict]:
    extra: dict[str, dict] = {}
    common = {}
    if args.executor:
        common['executor'] = args.executor
    if args.qos:
        common['qos_reliability'] = args.qos
    if common and args.deployment == 'processes':
        for name in graph_mod.NODE_NAMES:
            extra[name] = dict(common)
    elif common:  # the executor is the container's (and the separate plant's) process parameter
        extra[graph_mod.CONTAINER] = {k: v for k, v in common.items() if k == 'executor'}
        for name in graph_mod.NODE_NAMES:
            extra[name] = {k: v for k, v in common.items() if k != 'executor'}
        if args.deployment == 'container':
            extra['plant_sim_node'] = dict(common)
        extra = {n: v for n, v in extra.items() if v}
    for item in args.set:
        key, _, value = item.partition('=')
        node, _, param = key.partition('.')
        if not (node and param and value):
            raise SystemExit(f'elbow job: --set wants NODE.PARAM=VALUE, got {item!r}')
        extra.setdefault(node, {})[param] = parse_parameter_value(value)
    return extra


def run(args) -> dict:
    from elbow_tools.observer import Observer
    from elbow_tools.recorder import McapRecorder, read_mcap
    from elbow_common.params import overlay
    from elbow_control import references
    from elbow_control.reference_node import parse_start_message
    from elbow_control.references import make_profile

    out = Path(args.out or Path('runs') / datetime.now().strftime('%Y%m%d-%H%M%S'))
    out.mkdir(parents=True, exist_ok=True)
    extra = overrides(args)
    extra.setdefault('reference_node', {})['start'] = 'on_request'
    specs = graph_mod.elbow_graph(profile=args.profile, parameters=extra, realtime=args.realtime,
                                  deployment=args.deployment)
    profile = make_profile(args.profile, overlay(references.reference_params(),
                                                 {**extra['reference_node'], 'profile': args.profile}))
    run_time = args.run_time or (profile.duration + 2.0 if math.isfinite(profile.duration) else 10.0)

    # An observer of its own (own context): the job may run inside a process that uses rclpy.
    obs = Observer('elbow_job')
    mcap_path = out / 'run.mcap'
    recorder = None if args.no_record else McapRecorder(obs.node, RECORDED, mcap_path)
    graph = LaunchedGraph(echo=not args.quiet)
    codes: dict = {}
    t_start = math.nan
    try:
        # reference_node holds the profile's t = 0 value until ~/start (start: on_request)
        graph.start(specs)
        obs.wait_for_topics({'/' + Topics.PISTON_LENGTHS: (1, 1), '/' + Topics.MEASURED_ANGLES: (1, 1),
                             '/' + Topics.DUTY_CYCLES: (1, 1), '/' + Topics.REFERENCE_ANGLES: (1, 1)},
                            timeout=30.0)
        wait_for_running(obs.node, timeout=30.0)
        # The arm has been brought to the profile's t = 0 pose; start the profile now,
        # so the recording holds all of it whatever discovery took.
        time.sleep(SETTLE_S)
        reply = obs.call_trigger('/reference_node/start')
        if not reply.success:
            raise RuntimeError(f'reference_node did not start its profile: {reply.message}')
        t_start = parse_start_message(reply.message)
        started = time.monotonic()
        print(f'elbow job: graph connected; running {args.profile} for {run_time:.1f} s', flush=True)
        while time.monotonic() - started < run_time:
            if graph.early_exits:
                raise RuntimeError('node(s) exited early: ' + ', '.join(
                    f'{n} ({describe_returncode(c)})' for n, c in graph.early_exits.items()))
            time.sleep(0.1)
    finally:
        codes = graph.stop()
        if recorder is not None:
            recorder.close()
        obs.close()

    summary = {'profile': args.profile, 'deployment': args.deployment, 'run_time_s': run_time,
               'profile_start_stamp_s': t_start,
               'exit_codes': {n: c for n, c in codes.items()}}
    if recorder is not None:
        summary.update(analyse(read_mcap(mcap_path), t_start))
        summary['mcap'] = str(mcap_path)
        png = out / 'tracking.png'
        summary['plot'] = str(png)
        plot(read_mcap(mcap_path, [Topics.CONTROLLER_STATE]), png, t_start)
    json_path = out / 'summary.json'
    summary['summary_json'] = str(json_path)
    json_path.write_text(json.dumps(summary, indent=2, default=float))
    return summary


def wait_for_running(node, timeout: float):
    """Until controller_state reports MODE_RUNNING (reference and measurements flowing)."""
    seen = threading.Event()

    def on_state(msg):
        if msg.mode == ControllerState.MODE_RUNNING:
            seen.set()
    sub = node.create_subscription(ControllerState, Topics.CONTROLLER_STATE, on_state, 10)
    try:
        if not seen.wait(timeout):
            raise TimeoutError(f'the controller did not start tracking within {timeout:.0f} s')
    finally:
        node.destroy_subscription(sub)


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def controller_arrays(records, t_start: float) -> dict[str, np.ndarray]:
    """Per control cycle from /controller_state, from the profile's t = 0 on:
    time since t = 0, reference, measured, duty, mode."""
    states = [m for _, m in records.get('/' + Topics.CONTROLLER_STATE, [])
              if _stamp(m.header) >= t_start]
    running = [s for s in states if s.mode == ControllerState.MODE_RUNNING]
    if not running:
        raise RuntimeError('the controller never ran: no RUNNING controller_state recorded')
    t = np.array([_stamp(s.header) for s in running])
    return {
        't': t - t_start,
        'reference': np.array([(s.reference_theta, s.reference_phi) for s in running]),
        'measured': np.array([(s.measured_theta, s.measured_phi) for s in running]),
        'duty': np.array([tuple(s.duty) for s in running]),
        'modes': np.array([s.mode for s in states]),
    }


def analyse(records, t_start: float) -> dict:
    arrays = controller_arrays(records, t_start)
    t = arrays['t']
    # profile=None: motion is read off the recorded reference, whose clock started in
    # reference_node, not at the first controller_state recorded here.
    result = metrics.tracking_metrics(t, arrays['reference'], arrays['measured'], arrays['duty'])
    periods = np.diff(t)
    result['loop_rate_hz'] = float(len(t) - 1) / float(t[-1] - t[0]) if len(t) > 1 else 0.0
    nominal = float(np.median(periods)) if len(periods) else 0.0
    result['missed_or_late_cycles_fraction'] = float(np.mean(periods > 1.5 * nominal)) if len(periods) else 0.0
    result['control_cycles'] = int(len(t))
    result['modes_seen'] = sorted({int(m) for m in arrays['modes']})
    result.update(plant_diagnostics(records))
    result.update(fk_error_in_loop(records))
    return result


def plant_diagnostics(records) -> dict:
    """The plant's last /diagnostics figures: sensor-to-command latency measured where the
    command arrives (now - stamp of the sample it was computed from), cycles, late cycles."""
    last = None
    for _, msg in records.get('/diagnostics', []):
        for status in msg.status:
            if status.name == 'plant_sim_node':
                last = {kv.key: kv.value for kv in status.values}
    if last is None:
        return {}
    out = {}
    for key in ('latency_median_ms', 'latency_p99_ms', 'latency_max_ms'):
        if key in last:
            out['sensor_to_command_' + key] = float(last[key])
    if 'cycles' in last and 'late_cycles' in last and int(last['cycles']):
        out['plant_late_cycles_fraction'] = int(last['late_cycles']) / int(last['cycles'])
    return out


def fk_error_in_loop(records) -> dict:
    """|measured (fk_node) - true (plant)| for samples with the same stamp [deg]."""
    def by_stamp(topic):
        return {(m.header.stamp.sec, m.header.stamp.nanosec): (m.theta, m.phi)
                for _, m in records.get(topic, [])}
    truth, measured = by_stamp(PLANT_TRUTH), by_stamp('/' + Topics.MEASURED_ANGLES)
    common = sorted(set(truth) & set(measured))
    if not common:
        return {}
    err = np.degrees(np.abs(np.array([measured[k] for k in common]) - np.array([truth[k] for k in common])))
    return {'fk_error_in_loop_max_deg': [float(v) for v in err.max(axis=0)],
            'fk_error_in_loop_mean_deg': [float(v) for v in err.mean(axis=0)],
            'fk_error_in_loop_samples': len(common)}


def plot(records, path: Path, t_start: float):
    arrays = controller_arrays(records, t_start)
    metrics.plot_tracking(arrays, path, title='elbow: four nodes over Fast DDS, trapezoidal references')


def print_summary(summary: dict):
    def pair(fmt, *keys):
        values = [summary.get(k) for k in keys]
        if any(v is None for v in values):
            return 'n/a'
        return ' / '.join(fmt.format(v) for v in values)
    fk_max = summary.get('fk_error_in_loop_max_deg')
    rows = [
        ('RMS error during motion (theta / phi)', pair('{:.3f}', 'theta_rms_motion_deg', 'phi_rms_motion_deg'), 'deg'),
        ('max error during motion (theta / phi)', pair('{:.3f}', 'theta_max_motion_deg', 'phi_max_motion_deg'), 'deg'),
        ('steady-state error, worst hold (theta / phi)', pair('{:.4f}', 'theta_ss_deg', 'phi_ss_deg'), 'deg'),
        ('max |duty| (valve 1 / valve 2)', pair('{:.3f}', 'f1_max_abs_duty', 'f2_max_abs_duty'), ''),
        ('loop rate', pair('{:.1f}', 'loop_rate_hz'), 'Hz'),
        ('missed or late control cycles', pair('{:.2%}', 'missed_or_late_cycles_fraction'), ''),
        ('sensor-to-command latency median / p99',
         pair('{:.3f}', 'sensor_to_command_latency_median_ms', 'sensor_to_command_latency_p99_ms'), 'ms'),
        ('FK error in the loop, max (theta / phi)',
         'n/a' if fk_max is None else ' / '.join(f'{v:.4f}' for v in fk_max), 'deg'),
    ]
    print('\nelbow job summary (%s, %.1f s)' % (summary['profile'], summary['run_time_s']))
    for label, value, unit in rows:
        print(f'  {label:<46} {value:>20} {unit}')
    print('  node exit codes: ' + ', '.join(f'{n}={c}' for n, c in summary['exit_codes'].items()))
    for key in ('mcap', 'plot'):
        if key in summary:
            print(f'  {key}: {summary[key]}')
    print(summary['summary_json'], flush=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    summary = run(args)
    print_summary(summary)
    clean = all(c == 0 for c in summary['exit_codes'].values())
    return 0 if clean else 1


if __name__ == '__main__':
    sys.exit(main())
