"""The main job (`make run`, `elbow job`): the simulated arm tracks the paper's trapezoids.

Starts the four nodes as separate processes over Fast DDS, records every topic to
an MCAP file, and at the end prints a summary (tracking errors per angle during
motion and at steady state, max duty, loop rate, missed cycles, sensor-to-command
latency, FK error in the loop), writes a Fig. 12-like plot and the summary as JSON
beside it. The JSON path is the last line printed.

A failure stops the job cleanly, with one line on stderr (``elbow job: error: ...``) and
exit status 1: a node exiting early, the graph not coming up, or the recording failing
(disk full, unwritable directory). The graph is stopped (each node closes its valves as
it goes), the MCAP is closed as far as it can be (every whole chunk stays readable,
``elbow_tools.recorder``) and the summary is written if the disk still takes it.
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
from elbow_tools.launcher import LaunchedGraph
from elbow_msgs.msg import ControllerState, Topics

PLANT_TRUTH = '/plant_sim_node/true_angles'
SETTLE_S = 1.0  # hold at the profile's first pose before starting it
# What the job records: the graph's state at display rates (controller_state and the true
# pose at 100 Hz, references, diagnostics). --record-all adds the 1 kHz streams, at a cost:
# on 2 cores the recorder's own subscriptions to them slow the loop it measures.
STREAMS = {'/' + t: graph_mod.TOPIC_TYPES[t] for t in (Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES,
                                                      Topics.DUTY_CYCLES)}
RECORDED = {**{'/' + t: ty for t, ty in graph_mod.TOPIC_TYPES.items() if '/' + t not in STREAMS},
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            PLANT_TRUTH: 'elbow_msgs/msg/ElbowAngles'}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='elbow job', description=__doc__.splitlines()[0])
    ap.add_argument('--profile', default='trapezoid', help='reference profile (default: trapezoid)')
    ap.add_argument('--run-time', type=float, default=0.0,
                    help='seconds of reference to run; 0 = the profile duration + 2 s')
    ap.add_argument('--out', default='', help='output directory (default runs/<date-time>)')
    from elbow_tools.benchmarks import EXECUTORS, RELIABILITIES
    ap.add_argument('--executor', choices=EXECUTORS, default=None,
                    help='executor of every node (default: the nodes\' parameter files)')
    ap.add_argument('--qos', choices=RELIABILITIES, default=None,
                    help='reliability of the sensor and command topics')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='override a node parameter, e.g. controller_node.kp=150')
    ap.add_argument('--deployment', choices=graph_mod.DEPLOYMENTS, default=graph_mod.DEFAULT_DEPLOYMENT,
                    help='processes: one per node; container: reference, fk and controller in one '
                         'process, the plant in its own; single_process (default): all four in one')
    ap.add_argument('--no-visualize', action='store_true',
                    help='leave elbow_visualizer out (no elbow_markers in the recording)')
    ap.add_argument('--realtime', action='store_true',
                    help='add config/realtime.yaml to every node (SCHED_FIFO, pinned CPUs; needs root)')
    ap.add_argument('--no-record', action='store_true', help='skip the MCAP recording')
    ap.add_argument('--record-all', action='store_true',
                    help='record the 1 kHz streams (piston_lengths, elbow_angles, duty_cycles) too')
    ap.add_argument('--quiet', action='store_true', help="don't stream the nodes' logs")
    return ap.parse_args(argv)


def overrides(args) -> dict[str, dict]:
    extra = graph_mod.executor_and_qos(args.deployment, args.executor, args.qos)
    for item in args.set:
        key, _, value = item.partition('=')
        node, _, param = key.partition('.')
        if not (node and param and value):
            raise SystemExit(f'elbow job: --set wants NODE.PARAM=VALUE, got {item!r}')
        extra.setdefault(node, {})[param] = parse_parameter_value(value)
    return extra


class JobError(RuntimeError):
    """The job could not start (nothing was started): one line for the user."""


def _reason(exc: BaseException, path_given: bool = False) -> str:
    """One line for ``exc`` (the file it names too, unless the caller names it)."""
    if isinstance(exc, OSError) and exc.strerror:
        return f'{exc.filename}: {exc.strerror}' if exc.filename and not path_given else exc.strerror
    return str(exc).replace('\n', ' ')


def run(args) -> dict:
    """Run the job; the summary (``error`` is set if it stopped on a failure). JobError if
    it could not even start."""
    from elbow_tools.observer import Observer
    from elbow_tools.recorder import McapRecorder
    from elbow_common.node_main import teardown_bound
    from elbow_common.params import overlay
    from elbow_control import references
    from elbow_control.reference_node import parse_start_message
    from elbow_control.references import make_profile

    out = Path(args.out or Path('runs') / datetime.now().strftime('%Y%m%d-%H%M%S'))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise JobError(f'cannot create the output directory {out}: {_reason(exc, True)}') from None
    extra = overrides(args)
    extra.setdefault('reference_node', {})['start'] = 'on_request'
    specs = graph_mod.elbow_graph(profile=args.profile, parameters=extra, realtime=args.realtime,
                                  deployment=args.deployment, visualize=not args.no_visualize)
    profile = make_profile(args.profile, overlay(references.reference_params(),
                                                 {**extra['reference_node'], 'profile': args.profile}))
    run_time = args.run_time or (profile.duration + 2.0 if math.isfinite(profile.duration) else 10.0)

    # An observer of its own (own context): the job may run inside a process that uses rclpy.
    # On the EventsExecutor: the recorder takes ~500 messages a second, and under
    # SingleThreadedExecutor that was 12-17 % of a core beside the loop it measures (1-2 %
    # now; docs/performance.md, "The main job's recorder").
    obs = Observer('elbow_job', executor='events')
    mcap_path = out / 'run.mcap'
    recorded = {**RECORDED, **(STREAMS if args.record_all else {})}
    try:  # before anything starts: an unwritable directory stops the job here
        recorder = None if args.no_record else McapRecorder(obs.node, recorded, mcap_path)
    except OSError as exc:
        obs.close()
        raise JobError(f'cannot record to {mcap_path}: {_reason(exc, True)}') from None
    graph = LaunchedGraph(echo=not args.quiet)
    codes: dict = {}
    t_start = math.nan
    failure = None

    def check():
        if recorder is not None and recorder.error:
            raise RuntimeError(f'recording failed: {recorder.error}')
        if graph.early_exits:
            raise RuntimeError(f'node(s) exited early: {graph.describe_early_exits()}')

    try:
        # reference_node holds the profile's t = 0 value until ~/start (start: on_request)
        graph.start(specs)
        obs.wait_for_topics({'/' + t: (1, 1) for t in (Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES,
                                                       Topics.DUTY_CYCLES, Topics.REFERENCE_ANGLES)},
                            timeout=30.0, abort=_why(check))
        wait_for_running(obs.node, timeout=30.0, abort=_why(check))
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
            check()
            time.sleep(0.1)
        check()
    except (RuntimeError, TimeoutError, OSError, LookupError, ValueError) as exc:
        failure = _reason(exc)
    finally:
        codes = graph.stop()
        if recorder is not None:  # destroys its subscriptions: bounded as the observer's close
            with teardown_bound(Observer.CLOSE_BOUND_S):
                recorder.close()
    try:
        return _summary(args, out, run_time, t_start, codes, failure, recorder, mcap_path)
    finally:  # last, once the summary is on disk: its teardown can end the process (CLOSE_BOUND_S)
        obs.close()


def _summary(args, out: Path, run_time: float, t_start: float, codes: dict, failure, recorder,
             mcap_path: Path) -> dict:
    """The job's summary, written to ``out``/summary.json as far as the disk takes it."""
    if failure and recorder is not None and recorder.error:
        failure = (f'recording failed: {recorder.error}; the graph was stopped, {mcap_path} keeps '
                   f'{sum(recorder.kept_counts.values())} messages')

    summary = {'profile': args.profile, 'deployment': args.deployment, 'run_time_s': run_time,
               'profile_start_stamp_s': t_start,
               'exit_codes': {n: c for n, c in codes.items()}}
    if failure:
        summary['error'] = failure
    if recorder is not None:
        summary.update(recorded_summary(recorder, out, t_start))
    json_path = out / 'summary.json'
    summary['summary_json'] = str(json_path)
    try:
        json_path.write_text(json.dumps(summary, indent=2, default=float))
    except OSError as exc:
        json_path.unlink(missing_ok=True)  # no half-written file left behind
        summary['summary_json'] = None
        summary['summary_json_error'] = f'{json_path}: {_reason(exc, True)}'
    return summary


def _why(check):
    """``check`` (raises on a failure) as an ``abort`` callable of Observer.wait_until."""
    def why():
        try:
            check()
        except RuntimeError as exc:
            return str(exc)
        return None
    return why


def recorded_summary(recorder, out: Path, t_start: float) -> dict:
    """The figures, the plot and the file of what was recorded (as much of it as exists)."""
    from elbow_tools.recorder import read_mcap
    mcap_path = Path(recorder.path)
    result: dict = {'mcap': str(mcap_path), 'recorded_messages': sum(recorder.kept_counts.values())}
    if recorder.error:
        result['recording_error'] = recorder.error
    try:
        records = read_mcap(mcap_path)
    except Exception as exc:  # noqa: BLE001 -- a damaged file: the summary says so
        result['analysis_error'] = f'{mcap_path} cannot be read: {exc}'
        return result
    try:
        result.update(analyse(records, t_start))
    except (RuntimeError, ValueError) as exc:
        result['analysis_error'] = _reason(exc)
        return result
    png = out / 'tracking.png'
    try:
        plot(records, png, t_start)
        result['plot'] = str(png)
    except OSError as exc:
        png.unlink(missing_ok=True)  # no half-written file left behind
        result['plot_error'] = f'{png}: {_reason(exc, True)}'
    return result


def wait_for_running(node, timeout: float, abort=lambda: None):
    """Until controller_state reports MODE_RUNNING (reference and measurements flowing);
    RuntimeError as soon as ``abort()`` gives a reason."""
    seen = threading.Event()

    def on_state(msg):
        if msg.mode == ControllerState.MODE_RUNNING:
            seen.set()
    sub = node.create_subscription(ControllerState, Topics.CONTROLLER_STATE, on_state, 10)
    deadline = time.monotonic() + timeout
    try:
        while not seen.wait(0.1):
            why = abort()
            if why:
                raise RuntimeError(why)
            if time.monotonic() > deadline:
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
    # in stamp order: the recording is in reception order, and a reliable sample the network
    # lost arrives with its resend, after newer ones (its reception time is the resend's)
    running = sorted((s for s in states if s.mode == ControllerState.MODE_RUNNING),
                     key=lambda s: _stamp(s.header))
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
    result['controller_states'] = int(len(t))
    result['modes_seen'] = sorted({int(m) for m in arrays['modes']})
    result.update(plant_diagnostics(records, t_start))
    result.update(fk_error_in_loop(records))
    return result


def plant_diagnostics(records, t_start: float) -> dict:
    """The loop as the plant counted it over the profile (its /diagnostics from the first
    report after t = 0 to the last): rate, control cycles late or missed (each once: a late
    sensor tick, or no valid command answering the sample before the next tick), and the
    sensor-to-command latency where the command arrives (its last window)."""
    reports = [(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                {kv.key: kv.value for kv in status.values})
               for _, msg in records.get('/diagnostics', []) for status in msg.status
               if status.name == 'plant_sim_node']
    window = [(t, v) for t, v in reports if t >= t_start and 'cycles' in v]
    if not reports:
        return {}
    out = {}
    last = reports[-1][1]
    for key in ('latency_median_ms', 'latency_p99_ms', 'latency_max_ms'):
        if key in last:
            out['sensor_to_command_' + key] = float(last[key])
    if len(window) >= 2:
        (t0, first), (t1, final) = window[0], window[-1]
        cycles = int(final['cycles']) - int(first['cycles'])
        if cycles > 0 and t1 > t0:
            out['loop_rate_hz'] = cycles / (t1 - t0)
            out['control_cycles'] = cycles
            out['missed_or_late_cycles_fraction'] = (
                int(final['missed_cycles']) - int(first['missed_cycles'])) / cycles
            out['plant_late_cycles_fraction'] = (
                int(final['late_cycles']) - int(first['late_cycles'])) / cycles
    return out


def fk_error_in_loop(records) -> dict:
    """|measured (fk_node, as controller_state carries it) - true (plant)| for the samples
    both carry (the two decimate the same stream by the same stamp intervals) [deg]."""
    truth = {(m.header.stamp.sec, m.header.stamp.nanosec): (m.theta, m.phi)
             for _, m in records.get(PLANT_TRUTH, [])}
    measured = {(m.header.stamp.sec, m.header.stamp.nanosec): (m.measured_theta, m.measured_phi)
                for _, m in records.get('/' + Topics.CONTROLLER_STATE, [])
                if m.mode == ControllerState.MODE_RUNNING}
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
    for key in ('mcap', 'plot', 'analysis_error', 'plot_error'):
        if key in summary:
            print(f'  {key}: {summary[key]}')
    if summary.get('summary_json'):
        print(summary['summary_json'], flush=True)
    else:
        print(f'  summary not written: {summary.get("summary_json_error")}', flush=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        summary = run(args)
    except JobError as exc:
        print(f'elbow job: error: {exc}', file=sys.stderr, flush=True)
        return 1
    print_summary(summary)
    if summary.get('error'):
        print(f'elbow job: error: {summary["error"]}', file=sys.stderr, flush=True)
        return 1
    clean = all(c == 0 for c in summary['exit_codes'].values())
    return 0 if clean else 1


if __name__ == '__main__':
    sys.exit(main())
