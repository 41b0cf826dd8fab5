"""The 1 kHz closed loop over DDS, measured against its limits (`make bench`, `elbow bench`).

One command runs, side by side in one invocation (interleaved, ``--repeats`` rounds):

* for every configuration ``[DEPLOYMENT:]EXECUTOR/RELIABILITY[@VARIANT]``: the graph
  (plant_sim_node, fk_node, controller_node, reference_node; the trapezoids repeated
  forever) in its deployment -- ``processes`` (one process per node, the graph of `ros2 run`),
  ``container`` (reference, fk and controller in elbow_container, the plant in its own),
  ``single_process`` (all four in one) -- for ``--duration`` s after a warm-up, and a bare DDS
  ping-pong (``elbow_tools.pingpong``) with the same executor and QoS, once per round;
* once: the lower bounds that need no DDS -- the offline loop (``elbow_eval.offline_loop``,
  the same core classes) per cycle, and the nodes' work through their cores in-process
  (``--callbacks``, in a subprocess).

Per graph configuration, measured over the window [warm-up end, warm-up end + duration]:

  sensor rate        plant_sim_node diagnostics: cycles / wall time
  late/missed        control cycles late or missed, counted where the loop closes
                     (plant_sim_node diagnostics missed_cycles), each once: its sensor tick
                     was late (timer period > 1.5 nominal; also shown alone: plant late), or
                     no valid command answering its sample arrived before the next tick
  latency            sensor-to-command latency where the command arrives (plant
                     diagnostics latency_*: now - stamp of the sample the command came from).
                     The node keeps the last 5000 samples, so the run is read as back-to-back
                     5000-sample windows: median = median of the window medians, p99 = the
                     WORST window p99 (an upper bound of the whole-run p99)
  fk processing      fk_node diagnostics processing_* (perf_counter around its callback), same windows
  CPU                per process, (utime + stime) from /proc/<pid>/stat over the window, % of
                     one core; loop CPU per cycle = the loop's processes together (not the visualizer) / sensor cycles
  vs ping-pong       latency median / (3 hops x RTT median / 2): 1.0 would be a graph that
                     costs no more than three bare DDS hops
  host floor         just before the graph starts, ``--host-floor-duration`` s of a process
                     that only wakes on the sensor grid (``elbow_tools.host_floor``; with the
                     config's scheduling under @rt): the rate and late ticks the host alone
                     allows in that minute
  steal              CPU time the hypervisor stole from each CPU over the window (/proc/stat)

The machine is noisy (shared): the load average and the machine's total CPU use are
recorded per configuration; compare configurations within one invocation, by ratio.

    python -m elbow_tools.benchmarks [--duration 20] [--json out.json] [--repeats 1]
        [--configs container:events/best_effort,processes:events/best_effort@rt,...]
        [--pingpong-duration 10] [--host-floor-duration 10] [--offline-duration 5]
        [--no-callbacks] [--rate 1000]
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import platform
import statistics
import struct
import subprocess
import sys
import time
from datetime import datetime

from elbow_bringup.graph import DEFAULT_DEPLOYMENT, DEPLOYMENTS
from elbow_common.node_main import process_params
from elbow_common.qos import qos_params
from elbow_tools.host_floor import steal_percent, steal_seconds

# the choices of the nodes' own parameters 'executor' and 'qos_reliability'
EXECUTORS = next(p.choices for p in process_params() if p.name == 'executor')
RELIABILITIES = next(p.choices for p in qos_params() if p.name == 'qos_reliability')
# the three deployments on the default executor and QoS, then the same with config/realtime*.yaml
DEFAULT_CONFIGS = tuple(f'{d}:events/best_effort' for d in DEPLOYMENTS) + tuple(
    f'{d}:events/best_effort@rt' for d in DEPLOYMENTS)
LOOP_TOPICS = ('/piston_lengths', '/elbow_angles', '/duty_cycles')
HOPS = 3  # plant -> fk -> controller -> plant
CLK_TCK = os.sysconf('SC_CLK_TCK')


# ------------------------------------------------------------------------------ /proc
def proc_cpu_seconds(pid: int) -> float | None:
    """utime + stime of process ``pid`` (all its threads) [s]; None if it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def machine_cpu() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine, from /proc/stat."""
    with open('/proc/stat') as f:
        values = [int(v) for v in f.readline().split()[1:]]
    idle = values[3] + (values[4] if len(values) > 4 else 0)
    return float(sum(values) - idle), float(sum(values))


def load_average() -> float:
    with open('/proc/loadavg') as f:
        return float(f.read().split()[0])


def machine_info() -> dict:
    info = {'nproc': os.cpu_count(), 'python': platform.python_version(),
            'platform': platform.platform(), 'rmw': os.environ.get('RMW_IMPLEMENTATION', ''),
            'ros_domain_id': os.environ.get('ROS_DOMAIN_ID', '0')}
    try:
        out = subprocess.run(['lscpu'], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            key, _, value = line.partition(':')
            if key.strip() in ('Model name', 'CPU(s)', 'Hypervisor vendor'):
                info[key.strip()] = value.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return info


# Configs named EXECUTOR/RELIABILITY@rt run with elbow_bringup's realtime.yaml layered on
# (the graph) and the same scheduling for the ping-pong pair (ping beside the plant,
# pong on the fk core).
REALTIME_VARIANT = 'rt'


def is_realtime(variant: str) -> bool:
    """'rt' and 'rt_<anything>' (rt plus that variant's own settings) run real-time."""
    return variant == REALTIME_VARIANT or variant.startswith(REALTIME_VARIANT + '_')


def _realtime_pingpong_parameters(role: str) -> list[str]:
    from elbow_bringup.graph import realtime_file
    from elbow_common.parameter_files import load_ros_parameters
    node = 'plant_sim_node' if role == 'ping' else 'fk_node'
    params = load_ros_parameters(realtime_file('processes'), node)
    return [arg for key in ('realtime_priority', 'cpu_affinity', 'cpu_dma_latency_us')
            for arg in ('-p', f"{key}:={params[key]!r}" if isinstance(params[key], str)
                        else f'{key}:={params[key]}')]


def sensor_rate_hz(args) -> float:
    """The loop's sensor rate: ``--rate``, else the driver's declared sensor_rate_hz."""
    if args.rate:
        return float(args.rate)
    from elbow_common.params import defaults
    from elbow_driver.driver_node import driver_params
    return float(defaults(driver_params())['sensor_rate_hz'])


def host_floor_command(args, deployment: str, variant: str, specs) -> list[str]:
    """The host floor's command line: on the sensor rate; under @rt with the real-time
    file's scheduling of the process that holds the plant (whose tick it stands for)."""
    argv = [sys.executable, '-m', 'elbow_tools.host_floor', '--duration',
            str(args.host_floor_duration), '--rate', str(sensor_rate_hz(args))]
    if is_realtime(variant):
        from elbow_bringup.graph import process_of, realtime_file
        from elbow_common.parameter_files import load_ros_parameters
        params = load_ros_parameters(realtime_file(deployment), process_of(specs, 'plant_sim_node'))
        argv += ['--realtime-priority', str(params['realtime_priority']), '--cpu-affinity',
                 str(params['cpu_affinity']), '--cpu-dma-latency-us', str(params['cpu_dma_latency_us'])]
    return argv


def run_host_floor(args, deployment: str, variant: str, specs, log) -> dict:
    """The host floor (``elbow_tools.host_floor``) in a fresh interpreter."""
    from elbow_tools.host_floor import RESULT_PREFIX
    proc = subprocess.run(host_floor_command(args, deployment, variant, specs), capture_output=True,
                          text=True, timeout=60 + 2 * args.host_floor_duration, env=variant_env(args, variant))
    for line in proc.stdout.splitlines():
        if line.startswith(RESULT_PREFIX):
            out = json.loads(line[len(RESULT_PREFIX):])
            log(f"  host floor: {out['rate_hz']:.1f} Hz, {100 * out['late_tick_fraction']:.3f} % late ticks "
                f"({out['late_tick_mean_periods']:.1f} periods on average)")
            return out
    raise RuntimeError(f'host floor failed (status {proc.returncode}): {proc.stderr[-2000:]}')


def realtime_refused() -> str | None:
    """Why realtime.yaml cannot be applied here (None: it can), from a probe process."""
    probe = ('import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1)); '
             'open("/dev/cpu_dma_latency", "wb").close()')
    proc = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True)
    if proc.returncode == 0:
        return None
    return ('config/realtime.yaml needs SCHED_FIFO and /dev/cpu_dma_latency (root or '
            'CAP_SYS_NICE): ' + (proc.stderr.strip().splitlines() or ['refused'])[-1])


# ------------------------------------------------------------------------------ observer
class LoopWatch:
    """The benchmark's view of the graph: an ``Observer`` on the EventsExecutor (a fraction
    of SingleThreadedExecutor's CPU per message) that takes only /diagnostics: the loop is
    judged by the plant's own counters, never by what a subscriber of its topics sees."""

    def __init__(self):
        from elbow_tools.observer import Observer
        self.obs = Observer('elbow_bench', executor='events')
        self.node = self.obs.node

    def reset(self):
        self.obs.diagnostics.clear()

    def diagnostics_of(self, name: str, since: float = -math.inf, until: float = math.inf):
        """(arrival [s, time.time()], values) of ``name``'s reports."""
        return self.obs.diagnostics.values_of(name, since, until)

    def wait_for(self, predicate, timeout: float, what: str, graph=None):
        self.obs.wait_until(predicate, timeout, what, abort=lambda: (
            f'node(s) exited early: {graph.describe_early_exits()}'
            if graph is not None and graph.early_exits else None))

    def publishers(self, topic: str) -> int:
        return self.node.count_publishers(topic)

    def close(self):
        self.obs.close()


# ------------------------------------------------------------------------------ one graph run
def latency_window_size() -> int:
    """Samples in one latency window of the nodes' diagnostics (LatencyWindow's default)."""
    from elbow_common.latency import LatencyWindow
    return int(inspect.signature(LatencyWindow).parameters['size'].default)


def windowed(diags: list[tuple[float, dict]], prefix: str, start_samples: int) -> dict:
    """Median of the window medians and worst window p99 from diagnostics that report a
    LatencyWindow (``<prefix>_median_ms``, ``_p99_ms``, ``_samples``), reading only
    non-overlapping windows that lie wholly after ``start_samples``."""
    size = latency_window_size()
    medians, p99s, maxes = [], [], []
    next_at = start_samples + size
    for _, values in diags:
        try:
            samples = int(values[f'{prefix}_samples'])
        except (KeyError, ValueError):
            continue
        if samples >= next_at:
            medians.append(float(values[f'{prefix}_median_ms']))
            p99s.append(float(values[f'{prefix}_p99_ms']))
            maxes.append(float(values[f'{prefix}_max_ms']))
            next_at = samples + size
    if not medians:  # too short a run for one whole window: the last report, flagged
        for _, values in reversed(diags):
            if f'{prefix}_median_ms' in values:
                return {'median_ms': float(values[f'{prefix}_median_ms']),
                        'p99_ms': float(values[f'{prefix}_p99_ms']),
                        'max_ms': float(values[f'{prefix}_max_ms']), 'windows': 0}
        return {}
    return {'median_ms': statistics.median(medians), 'p99_ms': max(p99s),
            'p99_window_median_ms': statistics.median(p99s), 'max_ms': max(maxes),
            'windows': len(medians)}


def loop_cycle_stats(first: dict, last: dict) -> dict:
    """Late or missed control cycles where the loop closes, between two plant diagnostics
    reports: ``missed_cycles`` counts each cycle once whose sensor tick was late (> 1.5
    periods) or whose sample no valid command answered before the next tick. Its parts,
    which can overlap: late ticks, commands later than one period, samples never answered."""
    delta = {k: int(last[k]) - int(first[k])
             for k in ('cycles', 'late_cycles', 'commands', 'late_commands', 'missed_cycles')}
    cycles = max(1, delta['cycles'])
    no_command = max(0, delta['cycles'] - delta['commands'])
    return {'loop_late_or_missed': delta['missed_cycles'],
            'loop_late_or_missed_fraction': delta['missed_cycles'] / cycles,
            'late_tick_fraction': delta['late_cycles'] / cycles,
            'late_command_fraction': delta['late_commands'] / cycles,
            'no_command_fraction': no_command / cycles}


def variant_env(args, variant: str) -> dict | None:
    """The environment of a config's processes: ours plus the variant's KEY=VALUE pairs
    (``--variant NAME:KEY=VALUE,...``; ``PYTHONPATH`` is prepended, not replaced)."""
    if not variant:
        return None
    env = dict(os.environ)
    for key, value in args.variants[variant].items():
        if '.' in key:  # NODE.PARAM: a parameter override (run_graph_config), not environment
            continue
        if key == 'PYTHONPATH' and env.get('PYTHONPATH'):
            value = value + os.pathsep + env['PYTHONPATH']
        env[key] = value
    return env


def run_graph_config(obs: LoopWatch, deployment: str, executor: str, reliability: str, args, log,
                     variant: str = '') -> dict:
    from elbow_bringup import graph as graph_mod
    from elbow_common.parameter_files import parse_parameter_value
    from elbow_tools.launcher import LaunchedGraph

    extra = graph_mod.executor_and_qos(deployment, executor, reliability)
    extra.setdefault('reference_node', {})['trapezoid_repeats'] = 0  # the Fig. 12 trapezoids, forever
    if args.rate:
        extra['plant_sim_node']['sensor_rate_hz'] = float(args.rate)
    variant_params = [f'{k}={v}' for k, v in args.variants.get(variant, {}).items() if '.' in k]
    for item in args.set + variant_params:
        key, _, value = item.partition('=')
        node, _, param = key.partition('.')
        for name in graph_mod.LOOP_NODE_NAMES if node == '*' else (node,):
            extra.setdefault(name, {})[param] = parse_parameter_value(value)
    specs = graph_mod.elbow_graph(parameters=extra, realtime=is_realtime(variant), deployment=deployment)

    obs.wait_for(lambda: all(obs.publishers(t) == 0 for t in LOOP_TOPICS + ('/reference_angles',)),
                 30.0, 'the previous graph to leave the DDS graph')
    obs.reset()
    graph = LaunchedGraph(echo=False, env=variant_env(args, variant))
    result: dict = {'config': config_name(deployment, executor, reliability, variant),
                    'deployment': deployment, 'processes': [spec.name for spec in specs]}
    if args.host_floor_duration > 0:  # the host in the minute of this graph, nothing running
        result['host_floor'] = run_host_floor(args, deployment, variant, specs, log)
    try:
        graph.start(specs)
        obs.wait_for(lambda: all(obs.node.count_publishers(t) >= 1 and obs.node.count_subscribers(t) >= 1
                                 for t in LOOP_TOPICS), 60.0, 'loop connected', graph)
        obs.wait_for(lambda: any(v.get('mode') == 'running'
                                 for _, v in obs.diagnostics_of('controller_node')),
                     60.0, 'controller running', graph)
        time.sleep(args.warmup)  # steady state: the warm-up is part of the method, not a sync
        pids = {name: graph.process(name).pid for name in graph.names}
        cpu0 = {name: proc_cpu_seconds(pid) for name, pid in pids.items()}
        own0 = proc_cpu_seconds(os.getpid())
        busy0, total0 = machine_cpu()
        steal0 = steal_seconds()
        load0 = load_average()
        t0 = time.time()
        plant_before = obs.diagnostics_of('plant_sim_node')
        fk_before = obs.diagnostics_of('fk_node')
        deadline = t0 + args.duration
        while time.time() < deadline:
            if graph.early_exits:
                raise RuntimeError(f'node(s) exited early: {graph.describe_early_exits()}')
            time.sleep(min(0.1, max(0.0, deadline - time.time())))
        t1 = time.time()
        cpu1 = {name: proc_cpu_seconds(pid) for name, pid in pids.items()}
        own1 = proc_cpu_seconds(os.getpid())
        busy1, total1 = machine_cpu()
        steal1 = steal_seconds()
        load1 = load_average()
        wall = t1 - t0
        # one more diagnostics period so the window's last report has arrived
        n_plant = len(obs.diagnostics_of('plant_sim_node'))
        obs.wait_for(lambda: len(obs.diagnostics_of('plant_sim_node')) > n_plant, 5.0, 'plant diagnostics')
    finally:
        codes = graph.stop()
    plant = obs.diagnostics_of('plant_sim_node', t0, t1 + 1.0)
    fk = obs.diagnostics_of('fk_node', t0, t1 + 1.0)
    in_window = [v for t, v in plant if t <= t1]
    result.update(duration_s=wall, exit_codes=codes,
                  load_average=[load0, load1],
                  machine_cpu_percent=100.0 * (busy1 - busy0) / (total1 - total0) * (os.cpu_count() or 1),
                  bench_process_cpu_percent=100.0 * (own1 - own0) / wall,
                  steal_percent=steal_percent(steal0, steal1, wall))
    if len(in_window) >= 2:
        first, last = in_window[0], in_window[-1]
        t_first = next(t for t, v in plant if v is first)
        t_last = next(t for t, v in plant if v is last)
        cycles = int(last['cycles']) - int(first['cycles'])
        result['sensor_rate_hz'] = cycles / (t_last - t_first)
        result['plant_late_fraction'] = (int(last['late_cycles']) - int(first['late_cycles'])) / max(1, cycles)
        commands = int(last.get('latency_samples', 0)) - int(first.get('latency_samples', 0))
        result['commands_per_sample'] = commands / max(1, cycles)
        if 'missed_cycles' in last and 'missed_cycles' in first:
            result.update(loop_cycle_stats(first, last))
    start_lat = int((plant_before[-1][1] if plant_before else {}).get('latency_samples', 0))
    start_fk = int((fk_before[-1][1] if fk_before else {}).get('processing_samples', 0))
    result['latency'] = windowed(plant, 'latency', start_lat)
    result['fk_processing'] = windowed(fk, 'processing', start_fk)
    result['fk_compute'] = windowed(fk, 'compute', start_fk)
    result['cpu_percent'] = {name: (100.0 * (cpu1[name] - cpu0[name]) / wall
                                    if cpu0[name] is not None and cpu1[name] is not None else None)
                             for name in pids}
    # every process of the loop, the reference included (a container holds it): the same work
    # in each deployment; the display (elbow_visualizer, outside the loop) is reported apart
    display = {spec.name for spec in specs if graph_mod.DISPLAY in spec.roles}
    result['cpu_percent_loop_total'] = sum(v for n, v in result['cpu_percent'].items()
                                           if v is not None and n not in display)
    rate = result.get('sensor_rate_hz')
    if rate:  # CPU time per sensor cycle [us]: the figure to set against the offline loop's
        result['cpu_us_per_cycle'] = {n: (v * 1e4 / rate if v is not None else None)
                                      for n, v in result['cpu_percent'].items()}
        result['cpu_us_per_cycle_loop_total'] = result['cpu_percent_loop_total'] * 1e4 / rate
    log(f'  graph {result["config"]}: {_short(result)}')
    return result


def _short(r: dict) -> str:
    lat = r.get('latency', {})
    return (f"rate {r.get('sensor_rate_hz', math.nan):.1f} Hz, late/missed "
            f"{100 * r.get('loop_late_or_missed_fraction', math.nan):.3f} %, latency "
            f"{lat.get('median_ms', math.nan):.3f}/{lat.get('p99_ms', math.nan):.3f} ms, loop CPU "
            f"{r.get('cpu_us_per_cycle_loop_total', math.nan):.0f} us/cycle, load {r['load_average'][0]:.1f}")


# ------------------------------------------------------------------------------ ping-pong
def run_pingpong(executor: str, reliability: str, args, log, variant: str = '') -> dict:
    from elbow_tools.launcher import LaunchedGraph
    from elbow_tools.pingpong import RECORDING_LINE, RESULT_PREFIX

    def argv(role):
        return [sys.executable, '-m', 'elbow_tools.pingpong', '--ros-args', '-r',
                f'__node:=elbow_bench_{role}', '-p', f'role:={role}', '-p', f'executor:={executor}',
                '-p', f'qos_reliability:={reliability}', '-p', f'rate_hz:={sensor_rate_hz(args)}',
                '-p', f'duration_s:={float(args.pingpong_duration)}'] + [
                    arg for item in args.set if item.startswith('*.')
                    for arg in ('-p', item[2:].replace('=', ':=', 1))] + (  # e.g. realtime_priority
                    _realtime_pingpong_parameters(role) if is_realtime(variant) else [])
    graph = LaunchedGraph(echo=False, env=variant_env(args, variant))
    try:
        graph.start_process('pong', argv('pong'))
        graph.wait_for_log('pong', r'pong ready', timeout=60.0)
        graph.start_process('ping', argv('ping'))
        pids = {'ping': graph.process('ping').pid, 'pong': graph.process('pong').pid}
        graph.wait_for_log('ping', RECORDING_LINE, timeout=60.0)
        cpu0 = {n: proc_cpu_seconds(p) for n, p in pids.items()}
        t0 = time.monotonic()
        load0 = load_average()
        line = graph.wait_for_log('ping', RESULT_PREFIX, timeout=60.0 + 2 * args.pingpong_duration)
        wall = time.monotonic() - t0
        cpu1 = {n: proc_cpu_seconds(p) for n, p in pids.items()}
    finally:
        graph.stop()
    result = json.loads(line.split(RESULT_PREFIX, 1)[1])
    result['config'] = pingpong_name(executor, reliability, variant)
    result['load_average'] = load0
    # over the recording window (steady state); per message: one take + one publish (pong)
    result['cpu_percent'] = {n: 100.0 * (cpu1[n] - cpu0[n]) / wall for n in pids}
    result['cpu_us_per_message'] = {n: 1e6 * (cpu1[n] - cpu0[n]) / max(1, result['received'])
                                    for n in pids}
    log(f"  ping-pong {result['config']}: RTT {result['rtt_median_ms']:.3f}/{result['rtt_p99_ms']:.3f} ms, "
        f"lost {100 * result['lost_fraction']:.2f} %")
    return result


# ------------------------------------------------------------------------------ offline
def run_offline_bound(duration: float, log) -> dict:
    """(a) The offline loop: the graph's core work per cycle with no DDS and no executor."""
    import numpy as np

    from elbow_common.params import defaults
    from elbow_control.control_law import ElbowController
    from elbow_eval import offline_loop
    from elbow_fk import kinematics, network
    from elbow_fk.fk_solver import FkSolver, fk_params
    from elbow_plant_sim.hydraulics import HydraulicPlant, PlantParams

    res = offline_loop.run_offline(duration=duration)
    steps = res.settings['refinement_steps']
    out = {'cycles': int(len(res.t)), 'refinement_steps': steps,
           'run_offline_mean_us': res.wall_time_s / len(res.t) * 1e6,
           'realtime_factor': res.realtime_factor}
    # The same core calls, one timer per stage, for the per-cycle distribution.
    geom = kinematics.Geometry.from_yaml()
    plant = HydraulicPlant(PlantParams.defaults(), geom)
    solver = FkSolver(geom, network.OnnxForwardKinematics(network.DEFAULT_MODEL, geometry=geom),
                      defaults(fk_params()))  # fk_node's, as it runs it
    law = ElbowController(geom, offline_loop.shipped_gains())
    profile = offline_loop.shipped_profile()
    rng = np.random.default_rng(42)
    n = int(duration * 1000)
    refs = profile.sample(np.arange(n) * 1e-3)
    times = np.zeros((n, 5))
    cpu = np.zeros(n)
    pc, tt = time.perf_counter, time.thread_time
    for k in range(n):
        c0 = tt()
        a = pc()
        m = plant.measure(rng)
        b = pc()
        theta, phi, _ = solver.solve(float(m[0]), float(m[1]))
        angles = (theta, phi)
        c = pc()
        o = law.update(refs[k], angles, 1e-3)
        d = pc()
        plant.step(o.duty, 1e-3)
        e = pc()
        cpu[k] = tt() - c0
        times[k] = (b - a, c - b, d - c, e - d, e - a)
    out['cycle_cpu_median_us'] = float(np.median(cpu) * 1e6)  # CPU time: no preemption in it
    for j, name in enumerate(('measure', 'fk', 'control_law', 'plant_step', 'cycle')):
        out[f'{name}_median_us'] = float(np.median(times[:, j]) * 1e6)
        out[f'{name}_p99_us'] = float(np.percentile(times[:, j], 99) * 1e6)
    log(f"  offline loop: {out['cycle_median_us']:.1f} us/cycle median ({out['cycle_cpu_median_us']:.1f} us "
        f"CPU), {out['cycle_p99_us']:.1f} p99 (run_offline mean {out['run_offline_mean_us']:.1f} us)")
    return out


# ------------------------------------------------------------------------------ callbacks
def callbacks_main(cycles: int) -> dict:
    """In-process, no DDS: each node's work per sample through the same ROS-free cores
    and wire format its callback runs (plant tick: guard, arm, encode; fk: decode, source
    guard, solver, encode; controller: decode, supervisor, encode; plant command: decode,
    guard), chained as the loop chains them, paced at 1 kHz, each timed. What DDS and the
    executor add on top is the graph figure minus this one. Run in a subprocess."""
    import numpy as np

    from elbow_common import wire
    from elbow_common.clock import SystemClock
    from elbow_common.params import defaults
    from elbow_common.sources import Publisher
    from elbow_common.stamps import split_ns
    from elbow_control.supervisor import ControllerSupervisor, controller_params
    from elbow_driver.command_guard import CommandGuard
    from elbow_driver.driver_node import driver_params
    from elbow_fk import kinematics, network
    from elbow_fk.fk_solver import FkSolver, fk_params
    from elbow_common.sources import SourceGuard
    from elbow_common.stamps import StampGuard
    from elbow_plant_sim.plant_sim_node import SimulatedArm, sim_params

    clock = SystemClock()
    gids = {t: bytes([i]) * 16 for i, t in enumerate(('lengths', 'angles', 'duty', 'reference'))}
    plant_params = defaults(driver_params() + sim_params())
    arm = SimulatedArm(plant_params)
    guard = CommandGuard(1e-3, plant_params, clock, lambda: [Publisher(gids['duty'], '/controller_node')])
    geom = kinematics.Geometry.from_yaml()
    fk_p = {**defaults(fk_params()), 'max_stamp_age_s': 0.1, 'max_stamp_lead_s': 0.01}
    solver = FkSolver(geom, network.OnnxForwardKinematics(network.DEFAULT_MODEL, geometry=geom), fk_p)
    sensors = SourceGuard('piston_lengths', StampGuard(0.1, 0.01),
                          lambda: [Publisher(gids['lengths'], '/plant_sim_node')], auto_clear_s=1.0)
    sup = ControllerSupervisor(defaults(controller_params()), geom, clock, lambda topic: [
        Publisher(gids['angles' if topic == 'elbow_angles' else 'reference'], '/x')])
    enc = {k: wire.Encoder('elbow_base') for k in ('lengths', 'angles', 'duty')}
    times = np.zeros((cycles, 4))
    cpu = np.zeros((cycles, 4))
    pc, tt = time.perf_counter, time.thread_time
    start = pc()
    for k in range(cycles):
        if k % 10 == 0:  # the 100 Hz reference, as reference_node sends it (untimed)
            sec, nanosec = split_ns(time.time_ns())
            sup.on_reference(gids['reference'], sec, nanosec, 0.3, 0.8)
        ca, a = tt(), pc()
        command, dt = guard.on_tick()
        arm.write(command)
        l1, l2 = arm.read(min(dt, 0.05))
        sec, nanosec = split_ns(time.time_ns())
        lengths = enc['lengths'].encode(sec, nanosec, l1, l2)
        guard.sample_published(sec, nanosec)
        cb, b = tt(), pc()
        msg = wire.decode(lengths)
        sensors.admit(gids['lengths'], msg.sec, msg.nanosec, clock.stamp_now(), clock.monotonic())
        theta, phi, _ = solver.solve(msg.first, msg.second)
        angles = enc['angles'].encode(msg.sec, msg.nanosec, theta, phi)
        cc, c = tt(), pc()
        msg = wire.decode(angles)
        cycle = sup.on_measurement(gids['angles'], msg.sec, msg.nanosec, msg.first, msg.second)
        duty = enc['duty'].encode(cycle.sec, cycle.nanosec, *cycle.duty)
        cd, d = tt(), pc()
        msg = wire.decode(duty)
        guard.on_command(gids['duty'], msg.sec, msg.nanosec, msg.first, msg.second)
        ce, e = tt(), pc()
        times[k] = (b - a, c - b, d - c, e - d)
        cpu[k] = (cb - ca, cc - cb, cd - cc, ce - cd)
        wait = start + (k + 1) * 1e-3 - pc()
        if wait > 0:
            time.sleep(wait)
    out = {'cycles': cycles, 'controller_mode': int(sup.mode),
           'fk_refinement_steps': int(fk_p['refinement_steps'])}
    for j, name in enumerate(('plant_tick', 'fk_sample', 'controller_sample', 'plant_command')):
        out[f'{name}_median_us'] = float(np.median(times[:, j]) * 1e6)
        out[f'{name}_p99_us'] = float(np.percentile(times[:, j], 99) * 1e6)
        # thread CPU time: robust to preemption on a loaded machine (the wall figures are not)
        out[f'{name}_cpu_median_us'] = float(np.median(cpu[:, j]) * 1e6)
    out['loop_median_us'] = float(np.median(times.sum(axis=1)) * 1e6)
    out['loop_cpu_median_us'] = float(np.median(cpu.sum(axis=1)) * 1e6)
    return out


def run_callbacks(cycles: int, log) -> dict:
    proc = subprocess.run([sys.executable, '-m', 'elbow_tools.benchmarks', '--callbacks-only',
                           str(cycles)], capture_output=True, text=True, timeout=120 + cycles / 100)
    for line in proc.stdout.splitlines():
        if line.startswith('callbacks result: '):
            out = json.loads(line.split(': ', 1)[1])
            log(f"  core work in-process (CPU time): fk {out['fk_sample_cpu_median_us']:.1f} us, "
                f"controller {out['controller_sample_cpu_median_us']:.1f} us, plant tick "
                f"{out['plant_tick_cpu_median_us']:.1f} us, command {out['plant_command_cpu_median_us']:.1f} us")
            return out
    raise RuntimeError(f'callback benchmark failed (status {proc.returncode}): {proc.stderr[-2000:]}')


# ------------------------------------------------------------------------------ summary
def aggregate(runs: list[dict]) -> dict:
    """Median over repeats of every numeric figure (nested one level)."""
    if len(runs) == 1:
        return runs[0]
    out = {}
    for key, value in runs[0].items():
        if isinstance(value, bool) or key in ('config', 'exit_codes'):
            out[key] = value
        elif isinstance(value, (int, float)):
            vals = [r[key] for r in runs if isinstance(r.get(key), (int, float))]
            out[key] = statistics.median(vals) if vals else None
        elif isinstance(value, dict):
            out[key] = {k: statistics.median([r[key][k] for r in runs
                                              if isinstance(r.get(key, {}).get(k), (int, float))] or [math.nan])
                        if isinstance(v, (int, float)) else v for k, v in value.items()}
        elif isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
            out[key] = [statistics.median([r[key][i] for r in runs]) for i in range(len(value))]
        else:
            out[key] = value
    out['repeats'] = len(runs)
    return out


def _f(value, fmt='{:.3f}'):
    return 'n/a' if value is None or (isinstance(value, float) and math.isnan(value)) else fmt.format(value)


def _cpu_cells(cpu: dict, fmt: str = '{:.0f}') -> str:
    return ', '.join(f"{name} {_f(value, fmt)}" for name, value in cpu.items())


def table(report: dict) -> str:
    """The markdown table (one row per configuration) and the lower-bound lines."""
    rows = ['| deployment:executor/QoS[@variant] | sensor rate [Hz] | late/missed cycles [%] | '
            'plant late ticks [%] | latency median / p99 [ms] | fk processing median / p99 [us] '
            '(of which before publish) | CPU per process [% of a core] | loop CPU per cycle [us] (visualizer apart) | '
            'ping-pong RTT median / p99 [ms] | latency / (3 x RTT/2) | host floor just before: rate [Hz], '
            'late ticks [%] | steal [% of each CPU] | load (1 min) |',
            '|' + '---|' * 13]
    for config, r in report['graph'].items():
        lat, fkp, cpu = r.get('latency', {}), r.get('fk_processing', {}), r.get('cpu_percent', {})
        fkc, floor = r.get('fk_compute', {}), r.get('host_floor', {})
        pp = report.get('pingpong', {}).get(config.split(':', 1)[1], {})
        rows.append(
            f"| {config} | {_f(r.get('sensor_rate_hz'), '{:.1f}')} "
            f"| {_f(100 * r['loop_late_or_missed_fraction'] if 'loop_late_or_missed_fraction' in r else None, '{:.3f}')} "
            f"| {_f(100 * r['plant_late_fraction'] if 'plant_late_fraction' in r else None, '{:.3f}')} "
            f"| {_f(lat.get('median_ms'))} / {_f(lat.get('p99_ms'))} "
            f"| {_f(1e3 * fkp['median_ms'] if 'median_ms' in fkp else None, '{:.1f}')} / "
            f"{_f(1e3 * fkp['p99_ms'] if 'p99_ms' in fkp else None, '{:.1f}')} "
            f"({_f(1e3 * fkc['median_ms'] if 'median_ms' in fkc else None, '{:.1f}')} / "
            f"{_f(1e3 * fkc['p99_ms'] if 'p99_ms' in fkc else None, '{:.1f}')}) "
            f"| {_cpu_cells(cpu)} "
            f"| {_f(r.get('cpu_us_per_cycle_loop_total'), '{:.0f}')} "
            f"| {_f(pp.get('rtt_median_ms'))} / {_f(pp.get('rtt_p99_ms'))} "
            f"| {_f(r.get('latency_vs_pingpong'), '{:.2f}')} "
            f"| {_f(floor.get('rate_hz'), '{:.1f}')}, "
            f"{_f(100 * floor['late_tick_fraction'] if 'late_tick_fraction' in floor else None, '{:.3f}')} "
            f"| {_cpu_cells(r.get('steal_percent', {}), '{:.2f}')} "
            f"| {_f(r['load_average'][0], '{:.1f}')} |")
    lines = ['\n'.join(rows)]
    off = report.get('offline')
    if off:
        lines.append(f"offline loop (no DDS, {off['cycles']} cycles, refinement_steps={off['refinement_steps']}): "
                     f"cycle {off['cycle_median_us']:.1f} us median / {off['cycle_p99_us']:.1f} us p99 wall, "
                     f"{off['cycle_cpu_median_us']:.1f} us CPU median (measure {off['measure_median_us']:.1f}, "
                     f"fk {off['fk_median_us']:.1f}, control law {off['control_law_median_us']:.1f}, plant step "
                     f"{off['plant_step_median_us']:.1f} us); run_offline mean {off['run_offline_mean_us']:.1f} us/cycle")
    cb = report.get('callbacks')
    if cb:
        names = (('plant tick', 'plant_tick'), ('fk', 'fk_sample'),
                 ('controller', 'controller_sample'), ('plant command', 'plant_command'))
        lines.append('node callbacks in-process (no DDS delivery, 1 kHz; CPU-time median, wall median / p99 '
                     '[us]): ' + ', '.join(
                         f"{label} {cb[key + '_cpu_median_us']:.1f} ({cb[key + '_median_us']:.1f} / "
                         f"{cb[key + '_p99_us']:.1f})" for label, key in names)
                     + f"; whole chain {cb['loop_cpu_median_us']:.1f} CPU")
    return '\n\n'.join(lines)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog='elbow bench', description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=20.0, metavar='S',
                    help='measured seconds per graph configuration (default 20; 60 for the target run)')
    ap.add_argument('--warmup', type=float, default=3.0, metavar='S',
                    help='seconds of running loop before measuring (default 3)')
    ap.add_argument('--configs', default=','.join(DEFAULT_CONFIGS),
                    help='comma-separated [DEPLOYMENT:]EXECUTOR/RELIABILITY[@VARIANT] list (default: '
                         'the three deployments on events/best_effort, then each @rt: its '
                         'config/realtime*.yaml, which needs root)')
    ap.add_argument('--repeats', type=int, default=1, help='interleaved rounds over the configs (median)')
    ap.add_argument('--pingpong-duration', type=float, default=10.0, metavar='S',
                    help='seconds of ping-pong per configuration (0 = skip)')
    ap.add_argument('--host-floor-duration', type=float, default=10.0, metavar='S',
                    help='seconds of the host floor before each graph configuration (0 = skip)')
    ap.add_argument('--offline-duration', type=float, default=5.0, metavar='S',
                    help='simulated seconds of the offline loop (0 = skip)')
    ap.add_argument('--callback-cycles', type=int, default=5000,
                    help='cycles of the in-process callback benchmark (0 = skip)')
    ap.add_argument('--no-callbacks', action='store_true', help='skip the in-process callback benchmark')
    ap.add_argument('--rate', type=float, default=None, help='sensor rate [Hz] (default: the driver\'s sensor_rate_hz)')
    ap.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                    help='extra parameter override for every graph run (repeatable; NODE = * sets it on every node)')
    ap.add_argument('--json', metavar='PATH', help='also write every figure as JSON')
    ap.add_argument('--variant', action='append', default=[], metavar='NAME:KEY=VALUE[,KEY=VALUE]',
                    help='extra environment (KEY=VALUE) or parameters (NODE.PARAM=VALUE, NODE = * for '
                         'all) for the configs named EXECUTOR/RELIABILITY@NAME, e.g. '
                         'udp:FASTDDS_BUILTIN_TRANSPORTS=UDPv4, old:PYTHONPATH=/path/to/other/code or '
                         "pinned:fk_node.cpu_affinity='1',plant_sim_node.cpu_affinity='0'. The variant "
                         f'{REALTIME_VARIANT!r} needs no --variant: it layers config/realtime.yaml on every '
                         f'node; a variant named {REALTIME_VARIANT}_NAME does that and adds its own settings')
    ap.add_argument('--callbacks-only', type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.variants = {}
    for item in args.variant:
        name, _, pairs = item.partition(':')
        env = dict(pair.split('=', 1) for pair in pairs.split(',') if '=' in pair)
        if not name or not env:
            ap.error(f'--variant: {item!r} is not NAME:KEY=VALUE[,KEY=VALUE]')
        args.variants[name] = env
    configs = []
    for item in args.configs.split(','):
        head, _, variant = item.strip().partition('@')
        deployment, _, base = head.rpartition(':')
        deployment = deployment or DEFAULT_DEPLOYMENT
        executor, _, reliability = base.partition('/')
        if executor not in EXECUTORS or reliability not in RELIABILITIES or deployment not in DEPLOYMENTS:
            ap.error(f'--configs: {item!r} is not [DEPLOYMENT:]EXECUTOR/RELIABILITY[@VARIANT] with '
                     f'DEPLOYMENT in {DEPLOYMENTS}, EXECUTOR in {EXECUTORS} and RELIABILITY in '
                     f'{RELIABILITIES}')
        if variant == REALTIME_VARIANT:
            args.variants.setdefault(REALTIME_VARIANT, {})
        if variant and variant not in args.variants:
            ap.error(f'--configs: variant {variant!r} has no --variant {variant}:KEY=VALUE')
        configs.append((deployment, executor, reliability, variant))
    args.config_list = configs
    if args.json:  # before the minutes of running, not after them (as main_job's --out)
        folder = os.path.dirname(os.path.abspath(args.json))
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            ap.error(f'--json: cannot make the folder {folder}: {exc.strerror}')
        if os.path.isdir(args.json) or not os.access(folder, os.W_OK):
            ap.error(f'--json: {args.json} is not a file this user can write')
    return args


def pingpong_name(executor: str, reliability: str, variant: str = '') -> str:
    return f'{executor}/{reliability}' + (f'@{variant}' if variant else '')


def config_name(deployment: str, executor: str, reliability: str, variant: str = '') -> str:
    return f'{deployment}:' + pingpong_name(executor, reliability, variant)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.callbacks_only is not None:
        print('callbacks result: ' + json.dumps(callbacks_main(args.callbacks_only)), flush=True)
        return 0

    def log(text):
        print(text, file=sys.stderr, flush=True)

    started = datetime.now().isoformat(timespec='seconds')
    report: dict = {'started': started, 'machine': machine_info(), 'load_at_start': load_average(),
                    'args': {k: v for k, v in vars(args).items()
                             if k not in ('config_list', 'callbacks_only', 'variant')}}
    log(f'elbow bench: {len(args.config_list)} configs x {args.repeats} round(s), {args.duration:g} s each '
        f'(load {report["load_at_start"]:.2f} on {os.cpu_count()} CPUs)')
    if not args.no_callbacks and args.callback_cycles > 0:
        report['callbacks'] = run_callbacks(args.callback_cycles, log)
    if args.offline_duration > 0:
        report['offline'] = run_offline_bound(args.offline_duration, log)
    graph_runs: dict[str, list] = {}
    pp_runs: dict[str, list] = {}
    failures: list[str] = []
    obs = LoopWatch()
    try:
        for round_ in range(args.repeats):
            order = args.config_list if round_ % 2 == 0 else list(reversed(args.config_list))
            pinged = set()
            for deployment, executor, reliability, variant in order:
                key = config_name(deployment, executor, reliability, variant)
                pp_key = pingpong_name(executor, reliability, variant)
                refused = realtime_refused() if is_realtime(variant) else None
                if refused:
                    log(f'  {key}: skipped: {refused}')
                    report.setdefault('skipped', {})[key] = refused
                    continue
                try:
                    if args.pingpong_duration > 0 and pp_key not in pinged:  # once per round
                        pinged.add(pp_key)
                        pp_runs.setdefault(pp_key, []).append(
                            run_pingpong(executor, reliability, args, log, variant))
                    result = run_graph_config(obs, deployment, executor, reliability, args, log, variant)
                    graph_runs.setdefault(key, []).append(result)
                except (RuntimeError, TimeoutError, OSError, ValueError) as exc:
                    log(f'  {key}: FAILED: {exc}')
                    failures.append(f'{key}: {exc}')
    except BaseException:
        obs.close()
        raise
    # the figures are out before the observer closes: its teardown can deadlock in Fast DDS
    # and then ends the process (Observer.CLOSE_BOUND_S)
    report['graph'] = {k: aggregate(v) for k, v in graph_runs.items()}
    report['graph_runs'] = graph_runs
    report['pingpong'] = {k: aggregate(v) for k, v in pp_runs.items()}
    for key, r in report['graph'].items():
        pp = report['pingpong'].get(key.split(':', 1)[1])
        lat = r.get('latency', {}).get('median_ms')
        if pp and pp.get('rtt_median_ms') and lat:
            r['latency_vs_pingpong'] = lat / (HOPS * pp['rtt_median_ms'] / 2.0)
    report['failures'] = failures
    report['load_at_end'] = load_average()
    report['finished'] = datetime.now().isoformat(timespec='seconds')
    try:
        text = table(report)
        print(text)
        print(f"\nload average {report['load_at_start']:.2f} at start, {report['load_at_end']:.2f} at end "
              f"({os.cpu_count()} CPUs); {report['machine'].get('Model name', '')}; python "
              f"{report['machine']['python']}")
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(report, f, indent=2, default=str)
            print(args.json)
        for failure in failures:
            print(f'FAILED {failure}', file=sys.stderr)
        sys.stdout.flush()
    finally:  # an observer left open at exit aborts the interpreter (its DDS threads)
        obs.close()
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
