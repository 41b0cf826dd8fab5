"""Measure, then decide: three ways fk_node's forward kinematics could be made cheaper.

1. Warm start: Newton from the previous sample's pose instead of the network's answer,
   along sensor trajectories at 1 kHz (5 um rms noise, 2 um quantum, as the simulator's
   sensors): the error against the exact FK of each (noisy) sample, the time per sample,
   and what happens after a gap in the samples.
2. A float32 network: the shipped weights in float32 inside the graph (float64 in and out,
   as the contract says): its error on the 1-degree grid and its time per single pose.
3. The network in numpy instead of onnxruntime, one pose per call.

And where fk_node's solver spends its time per sample (admission, network, refinement).
Times are medians of one call per sample, wall clock and thread CPU time, the lowest of 5
interleaved rounds (the candidates of one figure take turns, so a busy spell of the machine
does not favour one of them).

    fk_decisions [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from elbow_fk import kinematics as kin

DEG = math.pi / 180.0
NOISE_M, QUANTUM_M = 5e-6, 2e-6  # elbow_plant_sim's sensor defaults


def timed(fn, args_list, warmup: int = 50) -> tuple[float, float]:
    """(median wall ns, median thread-CPU ns) of ``fn(*args)`` over ``args_list``."""
    for args in args_list[:warmup]:
        fn(*args)
    wall, cpu = np.empty(len(args_list)), np.empty(len(args_list))
    pc, tt = time.perf_counter_ns, time.thread_time_ns
    for i, args in enumerate(args_list):
        c0, w0 = tt(), pc()
        fn(*args)
        w1, c1 = pc(), tt()
        wall[i], cpu[i] = w1 - w0, c1 - c0
    return float(np.median(wall)), float(np.median(cpu))


def timed_together(candidates: dict, rounds: int = 5) -> dict[str, tuple[float, float]]:
    """``timed`` for each of ``candidates`` ({label: (fn, args_list)}), interleaved over
    ``rounds`` rounds; per candidate the lowest median of its rounds (the round least
    disturbed by whatever else the machine ran)."""
    best = {label: (math.inf, math.inf) for label in candidates}
    for _ in range(rounds):
        for label, (fn, args_list) in candidates.items():
            wall, cpu = timed(fn, args_list)
            best[label] = (min(best[label][0], wall), min(best[label][1], cpu))
    return best


# ------------------------------------------------------------------------- trajectories

def trajectories(geom: kin.Geometry, seconds: float = 6.0) -> dict[str, np.ndarray]:
    """Poses (N, 2) at 1 kHz: the paper's simultaneous trapezoids (theta 0 -> 40 deg, phi 10
    -> 70 deg, 1.5 s ramps) and a sweep of the whole workspace at the rods' top speed (no-load
    90 deg flexion in ~0.7 s: 130 deg/s peak), both angles at once."""
    t = np.arange(0.0, seconds, 1e-3)

    def ramp(t0, t1, a, b):
        return a + (b - a) * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)

    trapezoid = np.stack([ramp(0.5, 2.0, 0.0, 40.0) - ramp(3.5, 5.0, 0.0, 40.0),
                          ramp(0.5, 2.0, 10.0, 70.0) - ramp(3.5, 5.0, 0.0, 60.0)], -1) * DEG
    (t0, t1), (p0, p1) = geom.theta_limits, geom.phi_limits
    period = 2 * math.pi * 0.5 * (p1 - p0) / (130 * DEG)  # peak rate 130 deg/s in phi
    sweep = np.stack([0.5 * (t0 + t1) + 0.5 * (t1 - t0) * np.sin(2 * np.pi * t / (1.3 * period)),
                      0.5 * (p0 + p1) - 0.5 * (p1 - p0) * np.cos(2 * np.pi * t / period)], -1)
    return {'paper trapezoids': trapezoid, 'full-speed sweep': sweep}


def sensed(geom, poses, rng) -> np.ndarray:
    lengths = kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    return np.round((lengths + rng.normal(0.0, NOISE_M, lengths.shape)) / QUANTUM_M) * QUANTUM_M


def warm_start(solver, lengths: np.ndarray, steps: int, network_every_refusal: bool = True):
    """Newton from the previous published pose (the network only for the first sample and,
    if ``network_every_refusal``, to retry a refused one). Returns (angles (N, 2) with NaN
    where refused, refused count, network calls)."""
    refine, box, tol = solver.kinematics.refine, solver.box, solver.tolerance
    out = np.full((len(lengths), 2), np.nan)
    previous, refused, network_calls = None, 0, 0
    for i, (l1, l2) in enumerate(lengths.tolist()):
        if previous is None:
            guess, network_calls = solver.network.pose(l1, l2), network_calls + 1
        else:
            guess = previous
        theta, phi, residual = refine(l1, l2, *guess, steps, box)
        if not residual <= tol and previous is not None and network_every_refusal:
            network_calls += 1
            theta, phi, residual = refine(l1, l2, *solver.network.pose(l1, l2), steps, box)
        if residual <= tol:
            out[i] = theta, phi
            previous = (theta, phi)
        else:
            refused += 1
    return out, refused, network_calls


def measure_warm_start(geom, solver, rng) -> list[dict]:
    rows = []
    for name, poses in trajectories(geom).items():
        lengths = sensed(geom, poses, rng)
        exact = kin.forward_kinematics(geom, lengths, workspace_tol=solver.reachable.widen_rad)
        network = np.array([solver.solve(l1, l2)[:2] for l1, l2 in lengths.tolist()])
        variants = {'network + 1 step (fk_node)': (network, 0, len(lengths))}
        for steps in (1, 2):
            angles, refused, calls = warm_start(solver, lengths, steps)
            variants[f'warm start, {steps} step{"s" if steps > 1 else ""}'] = (angles, refused, calls)
        speed = float(np.max(np.abs(np.diff(poses, axis=0)))) / DEG
        for label, (angles, refused, calls) in variants.items():
            err = np.abs(angles - exact).max(-1) / DEG
            rows.append({'trajectory': name, 'samples': len(lengths), 'max_step_deg': speed,
                         'method': label, 'worst_error_deg': float(np.nanmax(err)),
                         'p99_error_deg': float(np.nanpercentile(err, 99)), 'refused': refused,
                         'network_calls': calls})
    return rows


def measure_gap(geom, solver) -> list[dict]:
    """After a gap (samples lost while the arm moved): how far off may the previous pose be
    before one or two warm-started steps no longer pass the IK check?"""
    rows = []
    refine, box, tol = solver.kinematics.refine, solver.box, solver.tolerance
    rng = np.random.default_rng(3)
    poses = kin.workspace_grid(geom, 5 * DEG)
    for jump_deg in (0.13, 0.5, 1.0, 2.0, 5.0, 13.0):
        for steps in (1, 2):
            passed = 0
            for theta, phi in poses.tolist():
                l1, l2 = kin.inverse_kinematics_single(geom, theta, phi)
                direction = rng.normal(size=2)
                start = np.array([theta, phi]) + jump_deg * DEG * direction / np.linalg.norm(direction)
                passed += refine(l1, l2, *start.tolist(), steps, box)[2] <= tol
            rows.append({'jump_deg': jump_deg, 'steps': steps, 'passed_fraction': passed / len(poses)})
    return rows


# ------------------------------------------------------------------------- float32, numpy

def float32_graph(model_path: Path) -> bytes:
    """The model with float32 weights and arithmetic, float64 in and out (Cast at both ends)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    model = onnx.load(str(model_path))
    graph = model.graph
    for init in graph.initializer:
        init.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(init).astype(np.float32), init.name))
    for node in graph.node:
        node.input[:] = ['lengths_f32' if i == 'lengths' else i for i in node.input]
        node.output[:] = ['angles_f32' if o == 'angles' else o for o in node.output]
    graph.node.insert(0, helper.make_node('Cast', ['lengths'], ['lengths_f32'], to=TensorProto.FLOAT))
    graph.node.append(helper.make_node('Cast', ['angles_f32'], ['angles'], to=TensorProto.DOUBLE))
    onnx.checker.check_model(model)
    return model.SerializeToString()


class BoundSession:
    """A single-pose onnxruntime session with bound float64 buffers (as fk_node runs it)."""

    def __init__(self, blob: bytes):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(blob, opts, providers=['CPUExecutionProvider'])
        self._in, self._out = np.zeros((1, 2)), np.zeros((1, 2))
        self._binding = self.session.io_binding()
        self._binding.bind_ortvalue_input('lengths', ort.OrtValue.ortvalue_from_numpy(self._in))
        self._binding.bind_ortvalue_output('angles', ort.OrtValue.ortvalue_from_numpy(self._out))

    def pose(self, l1, l2):
        self._in[0, 0], self._in[0, 1] = l1, l2
        self.session.run_with_iobinding(self._binding)
        theta, phi = self._out[0].tolist()
        return theta, phi

    def __call__(self, lengths):
        return self.session.run(None, {'lengths': np.asarray(lengths, np.float64)})[0]


def measure_networks(geom, model_path: Path, lengths: np.ndarray) -> list[dict]:
    from elbow_fk.network import NumpyNetwork, OnnxForwardKinematics

    grid = kin.workspace_grid(geom)
    grid_lengths = kin.inverse_kinematics(geom, grid[:, 0], grid[:, 1])
    f64 = BoundSession(Path(model_path).read_bytes())
    f32 = BoundSession(float32_graph(model_path))
    runtime, numpy_net = OnnxForwardKinematics(model_path, geometry=geom), NumpyNetwork(model_path, geometry=geom)
    args = [tuple(x) for x in lengths.tolist()]
    candidates = {'onnxruntime float64 (fk_node)': (runtime.pose, runtime),
                  'onnxruntime float64, raw session': (f64.pose, f64),
                  'onnxruntime float32 inside': (f32.pose, f32),
                  'numpy float64': (numpy_net.pose, numpy_net)}
    times = timed_together({label: (net, args) for label, (net, _) in candidates.items()})
    rows = []
    for label, (_, batch) in candidates.items():
        wall, cpu = times[label]
        err = np.abs(batch(grid_lengths) - grid).max() / DEG
        differs = np.abs(batch(grid_lengths) - runtime(grid_lengths)).max() / DEG
        rows.append({'network': label, 'single_wall_ns': wall, 'single_cpu_ns': cpu,
                     'grid_worst_error_deg': float(err), 'max_difference_from_fk_node_deg': float(differs)})
    return rows


def measure_solver(solver, lengths: np.ndarray) -> list[dict]:
    """Per-sample cost of each stage of ``FkSolver.solve`` and of the whole."""
    args = [tuple(x) for x in lengths.tolist()]
    guesses = [solver.network.pose(*a) for a in args]
    refine, box, steps, tol = solver.kinematics.refine, solver.box, solver.steps, solver.tolerance
    stages = [('admission (reachable set)', lambda l1, l2: solver.reachable.contains(l1, l2, tol), args),
              ('network (onnxruntime pose)', solver.network.pose, args),
              (f'refinement ({steps} guarded Newton step) + IK check',
               lambda l1, l2, t, p: refine(l1, l2, t, p, steps, box), [a + g for a, g in zip(args, guesses)]),
              ('whole solve()', solver.solve, args)]
    times = timed_together({label: (fn, fn_args) for label, fn, fn_args in stages})
    return [{'stage': label, 'wall_ns': times[label][0], 'cpu_ns': times[label][1]}
            for label, _, _ in stages]


# ------------------------------------------------------------------------- the IK check

def measure_box_sweep(geom, net, step_m: float = 0.5e-3) -> list[dict]:
    """The old admission's per-piston box (the workspace's length range +- 0.5 mm) on a grid:
    for each refinement_steps, how many pairs no pose of the joint ranges produces were
    published, how far (the published pose's IK residual) and how far outside the joint
    ranges' image the furthest published one lay. (The widened ranges, the hinge
    overtravel, reach up to 0.44 mm outside that image: pairs there are real poses.)"""
    from scipy.spatial import cKDTree

    from elbow_common.params import defaults
    from elbow_fk.fk_solver import FkSolver, fk_params
    from elbow_fk.reachable import ReachableSet, boundary_poses

    reach = kin.check_workspace(geom)
    lo, hi = float(reach['length_min'].min()) - 5e-4, float(reach['length_max'].max()) + 5e-4
    axis = np.arange(lo, hi + 1e-12, step_m)
    lengths = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
    ring = boundary_poses(geom, 0.0, max_edge_m=2e-6)
    distance = cKDTree(kin.inverse_kinematics(geom, ring[:, 0], ring[:, 1])).query(lengths)[0]
    outside = ~ReachableSet(geom, 0.0, 0.0).contains_many(lengths, 0.0)
    rows = []
    for steps, tolerance in ((0, 5.5e-5), (1, None), (2, None), (3, None)):
        params = defaults(fk_params())
        params['refinement_steps'] = steps
        if tolerance is not None:
            params['ik_tolerance_m'] = tolerance  # what the network alone needs to start
        solver = FkSolver(geom, net, params)
        published, worst_residual, furthest = 0, 0.0, 0.0
        for (l1, l2), d in zip(lengths[outside].tolist(), distance[outside].tolist()):
            theta, phi, reason = solver.solve(l1, l2)
            if reason is None:
                published += 1
                worst_residual = max(worst_residual, solver.residual(l1, l2, theta, phi))
                furthest = max(furthest, d)
        rows.append({'refinement_steps': steps, 'ik_tolerance_m': solver.tolerance,
                     'pairs': len(lengths), 'outside_joint_ranges_image': int(outside.sum()),
                     'published': published, 'worst_residual_m': worst_residual,
                     'furthest_published_m': furthest})
    return rows


# ------------------------------------------------------------------------------- main

def main(argv=None) -> int:
    from elbow_common.params import defaults
    from elbow_fk import network
    from elbow_fk.fk_solver import FkSolver, fk_params

    ap = argparse.ArgumentParser(prog='fk_decisions', description=__doc__.splitlines()[0])
    ap.add_argument('--model', type=Path, default=network.DEFAULT_MODEL)
    ap.add_argument('--samples', type=int, default=5000, help='samples timed per figure')
    ap.add_argument('--json', type=Path)
    args = ap.parse_args(argv)
    geom = kin.Geometry.from_yaml()
    solver = FkSolver(geom, network.OnnxForwardKinematics(args.model, geometry=geom), defaults(fk_params()))
    rng = np.random.default_rng(11)
    poses = trajectories(geom)['full-speed sweep'][:args.samples]
    lengths = sensed(geom, poses, rng)

    report = {'solver': measure_solver(solver, lengths)}
    print(f'== fk_node solver per sample ({len(lengths)} samples of a full-speed sweep; median)')
    for r in report['solver']:
        print(f'  {r["stage"]:<48} {r["wall_ns"] / 1e3:7.2f} us wall {r["cpu_ns"] / 1e3:7.2f} us CPU')

    report['warm_start'] = measure_warm_start(geom, solver, rng)
    print('\n== 1. warm start: error against the exact FK of each noisy sample')
    print(f'  {"trajectory":<18}{"method":<28}{"worst deg":>11}{"p99 deg":>11}{"refused":>9}{"network calls":>15}')
    for r in report['warm_start']:
        print(f'  {r["trajectory"]:<18}{r["method"]:<28}{r["worst_error_deg"]:11.2e}{r["p99_error_deg"]:11.2e}'
              f'{r["refused"]:9d}{r["network_calls"]:15d}')
    print(f'  (largest pose change between samples: '
          + ', '.join(f'{r["trajectory"]} {r["max_step_deg"]:.3f} deg' for r in report['warm_start'][::3]) + ')')
    warm_args = [tuple(x) + tuple(p) for x, p in zip(lengths.tolist(), np.roll(poses, 1, axis=0).tolist())]
    refine, box = solver.kinematics.refine, solver.box
    times = timed_together({
        'fk_node: network + 1 step': (lambda l1, l2, t, p: refine(l1, l2, *solver.network.pose(l1, l2), 1, box),
                                      warm_args),
        'warm start, 1 step': (lambda l1, l2, t, p: refine(l1, l2, t, p, 1, box), warm_args),
        'warm start, 2 steps': (lambda l1, l2, t, p: refine(l1, l2, t, p, 2, box), warm_args)})
    report['warm_start_times_ns'] = {k: {'wall': w, 'cpu': c} for k, (w, c) in times.items()}
    for label, (wall, cpu) in times.items():
        print(f'  {label:<28} (admission not included) {wall / 1e3:6.2f} us wall {cpu / 1e3:6.2f} us CPU')
    report['gap'] = measure_gap(geom, solver)
    print('  after a gap: fraction of 5-degree-grid poses whose warm start from a pose that far off passes the IK check')
    for r in report['gap']:
        print(f'    {r["jump_deg"]:6.2f} deg off, {r["steps"]} step(s): {r["passed_fraction"]:.3f}')

    report['box_sweep'] = measure_box_sweep(geom, solver.network)
    r0 = report['box_sweep'][0]
    print(f'\n== the IK check: a 0.5 mm grid over the old per-piston box ({r0["pairs"]} pairs, '
          f'{r0["outside_joint_ranges_image"]} of them outside the joint ranges\' IK image)')
    for r in report['box_sweep']:
        print(f'  refinement_steps {r["refinement_steps"]} (ik_tolerance_m {r["ik_tolerance_m"]:g}): '
              f'{r["published"]} published (hinge overtravel), worst residual '
              f'{r["worst_residual_m"] * 1e6:.1f} um, furthest {r["furthest_published_m"] * 1e3:.3f} mm '
              f'outside the joint ranges\' image')

    report['networks'] = measure_networks(geom, args.model, lengths)
    print('\n== 2./3. the network per single pose (median) and on the 1-degree grid')
    for r in report['networks']:
        print(f'  {r["network"]:<34} {r["single_wall_ns"] / 1e3:6.2f} us wall {r["single_cpu_ns"] / 1e3:6.2f} us CPU'
              f'  grid worst {r["grid_worst_error_deg"]:.6f} deg, differs from fk_node\'s by '
              f'{r["max_difference_from_fk_node_deg"]:.1e} deg')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))
        print(f'saved {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
