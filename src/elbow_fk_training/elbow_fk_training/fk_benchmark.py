"""FK benchmark: every forward-kinematics method on the same poses: worst error, time per pose,
and how that compares with scipy's fsolve (the analogue of the paper's MATLAB ``solve``).

Methods: the network (onnxruntime, per model), the network followed by one and two exact
Newton steps (``kinematics.newton_step``), fk_node's whole solver (``FkSolver.solve`` with
the shipped parameters: admission, network, guarded Newton, IK check), the same network in
numpy, exact Newton (``forward_kinematics``), the closed form, and fsolve (from the
workspace centre, with a finite-difference and with the analytic Jacobian).

Accuracy: every method on every pose of the 1-degree grid (the paper's 12,831 training
poses) and of a seeded random set off the grid (default 100,000): batch calls where the
method has them, one call per pose otherwise (fsolve, the solver). Errors in degrees; the
paper's relative error |error| / |true| (in %) is undefined at true = 0, so its mean is
over the poses with |true| >= 1 deg (the count excluded is printed), and the
range-normalised error |error| / (140 deg theta, 90 deg phi) is printed beside it.
Speed: the median time of one call per pose over the same first ``--single`` random poses
for every method; batch: the median of ``--repeats`` calls on ``--batch`` poses. The paper's
Tables 4 and 5 are recomputed too.

    fk_benchmark [--model PATH]... [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from elbow_fk import kinematics as kin

PAPER_ROWS = [  # (theta, phi) deg; paper L1, L2 mm; ANN theta, phi; solve theta, phi (Table 4)
    ((45, 60), (34.97, 15.63), (45.01, 60.01), (50.58, 59.06)),
    ((13, 82), (17.03, 11.81), (12.99, 82.06), (13.79, 80.33)),
    ((-43, 25), (40.14, 56.76), (-42.93, 25.03), (-49.10, 24.64)),
    ((1, 50), (34.09, 33.63), (0.9672, 49.99), (1.101, 49.37)),
    ((50, 1), (69.03, 54.16), (50.12, 1.029), (58.27, 0.7140)),
]
PAPER_TABLE_5 = [  # E_theta, E_phi %: ANN, solve
    ((0.02, 0.02), (12.40, 1.57)),
    ((0.08, 0.07), (6.08, 2.04)),
    ((0.16, 0.12), (14.19, 1.44)),
    ((3.28, 0.02), (10.10, 1.26)),
    ((0.24, 2.90), (16.54, 28.60)),
]
REL_FLOOR_DEG = 1.0
FSOLVE = 'scipy fsolve (finite-difference Jacobian)'


# ----------------------------------------------------------------------------- helpers

def error_stats(estimate: np.ndarray, truth: np.ndarray, geom: kin.Geometry) -> dict:
    """Absolute (deg) and relative (%) errors of (theta, phi) estimates, per angle; NaN
    estimates (a refused sample) are counted apart."""
    err = np.degrees(np.abs(estimate - truth))
    refused = ~np.all(np.isfinite(err), axis=-1)
    err, truth = err[~refused], truth[~refused]
    true_deg = np.abs(np.degrees(truth))
    ranges = np.degrees([np.ptp(geom.theta_limits), np.ptp(geom.phi_limits)])
    out = {'refused': int(np.count_nonzero(refused)), 'n': int(len(estimate))}
    for k, name in enumerate(('theta', 'phi')):
        e = err[:, k]
        keep = true_deg[:, k] >= REL_FLOOR_DEG
        out[name] = {
            'max_abs_deg': float(np.max(e)) if len(e) else math.nan,
            'mean_abs_deg': float(np.mean(e)) if len(e) else math.nan,
            'mean_rel_pct': float(np.mean(e[keep] / true_deg[keep, k]) * 100) if np.any(keep) else math.nan,
            'rel_excluded': int(np.count_nonzero(~keep)),
            'mean_range_pct': float(np.mean(e) / ranges[k] * 100) if len(e) else math.nan,
        }
    out['max_abs_deg'] = max(out['theta']['max_abs_deg'], out['phi']['max_abs_deg'])
    out['mean_abs_deg'] = 0.5 * (out['theta']['mean_abs_deg'] + out['phi']['mean_abs_deg'])
    return out


def median_ns_single(fn, inputs: np.ndarray, warmup: int = 50) -> float:
    """Median wall time of ``fn(x)`` over the rows of ``inputs``, one call per row [ns]."""
    for x in inputs[:warmup]:
        fn(x)
    clock = time.perf_counter_ns
    times = np.empty(len(inputs))
    for i, x in enumerate(inputs):
        t0 = clock()
        fn(x)
        times[i] = clock() - t0
    return float(np.median(times))


def median_ns_batch(fn, batch: np.ndarray, repeats: int) -> float:
    """Median wall time of ``fn(batch)`` over ``repeats`` calls, divided by the batch size [ns]."""
    fn(batch)
    clock = time.perf_counter_ns
    times = np.empty(repeats)
    for i in range(repeats):
        t0 = clock()
        fn(batch)
        times[i] = clock() - t0
    return float(np.median(times)) / len(batch)


def random_poses(geom: kin.Geometry, n: int, seed: int) -> np.ndarray:
    """Uniform poses over the workspace, none on a 1-degree grid node (almost surely)."""
    rng = np.random.default_rng(seed)
    lo = np.array([geom.theta_limits[0], geom.phi_limits[0]])
    hi = np.array([geom.theta_limits[1], geom.phi_limits[1]])
    poses = lo + (hi - lo) * rng.random((n, 2))
    on_grid = np.all(np.abs(np.degrees(poses) - np.round(np.degrees(poses))) < 1e-6, axis=-1)
    return poses[~on_grid]


def make_fsolve(geom: kin.Geometry, analytic_jacobian: bool = False):
    """Single-pose FK with scipy.optimize.fsolve (MINPACK hybrd), from the workspace centre."""
    from scipy.optimize import fsolve

    centre = geom.workspace_centre

    def solve(lengths):
        def residual(a):
            return kin.inverse_kinematics(geom, a[0], a[1]) - lengths

        def fprime(a):
            return kin.jacobian(geom, a[0], a[1])

        return fsolve(residual, centre, fprime=fprime if analytic_jacobian else None,
                      full_output=False)

    return solve


def make_solver(geom: kin.Geometry, onnx_net, **overrides):
    """fk_node's solver with the shipped parameters: (2,) lengths -> (2,) angles, NaN if refused."""
    from elbow_common.params import defaults
    from elbow_fk.fk_solver import FkSolver, fk_params

    solver = FkSolver(geom, onnx_net, {**defaults(fk_params()), **overrides})

    def solve(lengths):
        theta, phi, _ = solver.solve(float(lengths[0]), float(lengths[1]))
        return np.array([theta, phi])

    return solve, solver


def load_network(path: Path, geom: kin.Geometry, threads: int):
    from elbow_fk.network import NumpyNetwork, OnnxForwardKinematics

    return (OnnxForwardKinematics(path, threads=threads, geometry=geom),
            NumpyNetwork(path, geometry=geom))


def _refined(geom, net, steps):
    def run(lengths):
        angles = net(lengths)
        for _ in range(steps):
            angles = kin.newton_step(geom, lengths, angles)
        return angles
    return run


def methods(geom, nets: dict) -> list[tuple[str, object, object]]:
    """(name, single-pose callable, batch callable or None), in the printed order."""
    rows = []
    for label, (onnx_net, numpy_net) in nets.items():
        rows += [(f'{label}: network (onnxruntime)', onnx_net, onnx_net),
                 (f'{label}: network + 1 Newton step', _refined(geom, onnx_net, 1), _refined(geom, onnx_net, 1)),
                 (f'{label}: network + 2 Newton steps', _refined(geom, onnx_net, 2), _refined(geom, onnx_net, 2)),
                 (f'{label}: fk_node solver (refinement_steps 1)', make_solver(geom, onnx_net)[0], None),
                 (f'{label}: network (numpy)', numpy_net, numpy_net)]
    rows.append(('exact Newton (forward_kinematics)', lambda x: kin.forward_kinematics(geom, x),
                 lambda x: kin.forward_kinematics(geom, x)))
    if kin.is_mirror_symmetric(geom):
        rows.append(('closed form (degree-8 polynomial)',
                     lambda x: kin.forward_kinematics_closed_form(geom, x),
                     lambda x: kin.forward_kinematics_closed_form(geom, x)))
    rows += [(FSOLVE, make_fsolve(geom), None),
             ('scipy fsolve (analytic Jacobian)', make_fsolve(geom, True), None)]
    return rows


# ----------------------------------------------------------------------------- sections

def accuracy(geom, rows, datasets) -> dict:
    """{method: {data set: error_stats, 'all': error_stats}} on every pose of every set."""
    out = {}
    for name, single, batch in rows:
        out[name] = {}
        estimates, truths = [], []
        for label, (poses, lengths) in datasets.items():
            est = batch(lengths) if batch is not None else np.array([single(x) for x in lengths])
            out[name][label] = error_stats(est, poses, geom)
            estimates.append(est)
            truths.append(poses)
        out[name]['all'] = error_stats(np.concatenate(estimates), np.concatenate(truths), geom)
    return out


def speed(rows, lengths, n_single: int, batch: int, repeats: int) -> dict:
    """{method: {'single_ns', 'batch_ns'}} on the same poses for every method."""
    out = {}
    for name, single, batched in rows:
        out[name] = {'single_ns': median_ns_single(single, lengths[:n_single]),
                     'batch_ns': median_ns_batch(batched, lengths[:batch], repeats) if batched else None}
    return out


def paper_tables(geom, net, fsolve) -> list[dict]:
    rows = []
    for (pose_deg, paper_l, paper_ann, paper_solve), (paper_e_ann, paper_e_solve) in zip(
            PAPER_ROWS, PAPER_TABLE_5):
        truth = np.radians(pose_deg, dtype=float)
        lengths = kin.inverse_kinematics(geom, *truth)
        ours = net(lengths)
        refined = kin.newton_step(geom, lengths, ours)
        fs = fsolve(lengths)
        rel = lambda est: (np.abs(np.degrees(est) - pose_deg) / np.abs(pose_deg) * 100).tolist()  # noqa: E731
        rows.append({
            'true_deg': list(pose_deg), 'paper_lengths_mm': list(paper_l),
            'lengths_mm': (lengths * 1e3).tolist(),
            'paper_ann_deg': list(paper_ann), 'paper_solve_deg': list(paper_solve),
            'network_deg': np.degrees(ours).tolist(), 'network_newton1_deg': np.degrees(refined).tolist(),
            'fsolve_deg': np.degrees(fs).tolist(),
            'paper_ann_rel_pct': list(paper_e_ann), 'paper_solve_rel_pct': list(paper_e_solve),
            'network_rel_pct': rel(ours), 'network_newton1_rel_pct': rel(refined),
            'fsolve_rel_pct': rel(fs),
        })
    return rows


# ----------------------------------------------------------------------------- printing

def _fmt_time(ns) -> str:
    if ns is None:
        return '-'
    return f'{ns / 1e3:.2f} us' if ns >= 1e3 else f'{ns:.0f} ns'


def print_summary(acc: dict, times: dict, n_poses: int, note: str) -> None:
    fs = times[FSOLVE]['single_ns']
    print(f'\n== Every method on the same {n_poses} poses (worst and mean error over all of them; '
          f'time: {note})')
    width = max(len(m) for m in acc) + 2
    head = (f'{"method":<{width}}{"worst err deg":>14}{"mean err deg":>14}{"refused":>9}'
            f'{"one call":>12}{"batch/pose":>12}{"vs fsolve":>11}')
    print(head)
    print('-' * len(head))
    for name, res in acc.items():
        a, t = res['all'], times[name]
        print(f'{name:<{width}}{a["max_abs_deg"]:14.2e}{a["mean_abs_deg"]:14.2e}{a["refused"]:9d}'
              f'{_fmt_time(t["single_ns"]):>12}{_fmt_time(t["batch_ns"]):>12}'
              f'{fs / t["single_ns"]:10.1f}x')


def print_accuracy(acc: dict) -> None:
    print('\n== Accuracy per data set (abs error in deg; rel = mean |err|/|true| % over |true| >= '
          f'{REL_FLOOR_DEG:g} deg; range = mean |err|/range %)')
    head = (f'{"method":<48}{"data set":<24}{"max th":>9}{"max ph":>9}{"mean th":>10}{"mean ph":>10}'
            f'{"rel th%":>10}{"rel ph%":>10}{"rng th%":>10}{"rng ph%":>10}')
    print(head)
    print('-' * len(head))
    for name, res in acc.items():
        for label, s in res.items():
            if label == 'all':
                continue
            t, p = s['theta'], s['phi']
            print(f'{name[:47]:<48}{label:<24}{t["max_abs_deg"]:9.2e}{p["max_abs_deg"]:9.2e}'
                  f'{t["mean_abs_deg"]:10.2e}{p["mean_abs_deg"]:10.2e}{t["mean_rel_pct"]:10.2e}'
                  f'{p["mean_rel_pct"]:10.2e}{t["mean_range_pct"]:10.2e}{p["mean_range_pct"]:10.2e}')


def print_tables(label: str, rows: list[dict]) -> None:
    print(f'\n== Table 4 recomputed ({label}); inputs: our IK of the true pose '
          f'(paper printed L to 0.01 mm)')
    head = (f'{"L1 mm":>8}{"L2 mm":>8}{"paper L1":>9}{"paper L2":>9} |{"true th":>8}{"ph":>5} |'
            f'{"paper ANN th":>13}{"ph":>8} |{"ours th":>9}{"ph":>9} |{"+1N th":>9}{"ph":>9} |'
            f'{"paper solve":>12}{"ph":>8} |{"fsolve th":>10}{"ph":>9}')
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["lengths_mm"][0]:8.3f}{r["lengths_mm"][1]:8.3f}{r["paper_lengths_mm"][0]:9.2f}'
              f'{r["paper_lengths_mm"][1]:9.2f} |{r["true_deg"][0]:8.0f}{r["true_deg"][1]:5.0f} |'
              f'{r["paper_ann_deg"][0]:13.4g}{r["paper_ann_deg"][1]:8.4g} |'
              f'{r["network_deg"][0]:9.4f}{r["network_deg"][1]:9.4f} |'
              f'{r["network_newton1_deg"][0]:9.4f}{r["network_newton1_deg"][1]:9.4f} |'
              f'{r["paper_solve_deg"][0]:12.4g}{r["paper_solve_deg"][1]:8.4g} |'
              f'{r["fsolve_deg"][0]:10.4f}{r["fsolve_deg"][1]:9.4f}')
    print(f'\n== Table 5 recomputed ({label}): relative error |err|/|true| %')
    head = (f'{"true th":>8}{"ph":>5} |{"paper ANN E_th":>15}{"E_ph":>7} |{"ours E_th":>10}'
            f'{"E_ph":>8} |{"+1N E_th":>10}{"E_ph":>9} |{"paper solve E_th":>17}{"E_ph":>7} |'
            f'{"fsolve E_th":>12}{"E_ph":>9}')
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["true_deg"][0]:8.0f}{r["true_deg"][1]:5.0f} |{r["paper_ann_rel_pct"][0]:15.2f}'
              f'{r["paper_ann_rel_pct"][1]:7.2f} |{r["network_rel_pct"][0]:10.3f}'
              f'{r["network_rel_pct"][1]:8.3f} |{r["network_newton1_rel_pct"][0]:10.1e}'
              f'{r["network_newton1_rel_pct"][1]:9.1e} |{r["paper_solve_rel_pct"][0]:17.2f}'
              f'{r["paper_solve_rel_pct"][1]:7.2f} |{r["fsolve_rel_pct"][0]:12.1e}'
              f'{r["fsolve_rel_pct"][1]:9.1e}')
    mean = lambda key: float(np.mean([r[key] for r in rows]))  # noqa: E731
    print(f'   mean over the 10 entries: paper ANN {mean("paper_ann_rel_pct"):.2f} %, ours '
          f'{mean("network_rel_pct"):.3f} %, ours + 1 Newton {mean("network_newton1_rel_pct"):.1e} %, '
          f'paper solve {mean("paper_solve_rel_pct"):.2f} %, fsolve {mean("fsolve_rel_pct"):.1e} %')


# ----------------------------------------------------------------------------- main

def _default_models() -> list[Path]:
    from elbow_fk.network import ACCURATE_MODEL, DEFAULT_MODEL

    return [DEFAULT_MODEL] + ([ACCURATE_MODEL] if Path(ACCURATE_MODEL).exists() else [])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='fk_benchmark', description=__doc__.splitlines()[0])
    ap.add_argument('--model', action='append', type=Path,
                    help='ONNX model (repeatable; default: the shipped model(s))')
    ap.add_argument('--geometry', help='geometry YAML (default: the shipped one)')
    ap.add_argument('--random', type=int, default=100_000, help='random off-grid poses (accuracy)')
    ap.add_argument('--seed', type=int, default=20240531)
    ap.add_argument('--single', type=int, default=2000, help='poses timed one call each')
    ap.add_argument('--batch', type=int, default=1000, help='batch size for the batch timings')
    ap.add_argument('--repeats', type=int, default=50, help='repeats of each batch timing')
    ap.add_argument('--threads', type=int, default=1, help='onnxruntime threads')
    ap.add_argument('--json', type=Path, help='also save all figures to this JSON file')
    args = ap.parse_args(argv)

    start = time.perf_counter()
    try:
        geom = kin.Geometry.from_yaml(args.geometry)
        kin.check_workspace(geom)
        nets = {}
        for path in args.model or _default_models():
            label = Path(path).stem if Path(path).stem not in nets else str(path)
            nets[label] = load_network(Path(path), geom, args.threads)
        rows = methods(geom, nets)
    except ImportError as exc:
        print(f'fk_benchmark: the network runtime is not available ({exc})', file=sys.stderr)
        return 2
    except ValueError as exc:   # GeometryError, network.ModelError (a model the self-test refuses)
        print(f'fk_benchmark: {exc}', file=sys.stderr)
        return 2

    grid = kin.workspace_grid(geom)
    rand = random_poses(geom, args.random, args.seed)
    datasets = {
        f'grid 1 deg ({len(grid)})': (grid, kin.inverse_kinematics(geom, grid[:, 0], grid[:, 1])),
        f'random off-grid ({len(rand)})': (rand, kin.inverse_kinematics(geom, rand[:, 0], rand[:, 1])),
    }
    n_poses = len(grid) + len(rand)
    print(f'fk_benchmark: geometry {geom.source}; models: '
          + ', '.join(f'{k} ({v[0].path})' for k, v in nets.items()))
    acc = accuracy(geom, rows, datasets)
    note = (f'median of one call per pose on the same {args.single} random poses; batch: median of '
            f'{args.repeats} calls on {args.batch} poses; onnxruntime threads={args.threads}')
    times = speed(rows, datasets[next(k for k in datasets if k.startswith('random'))][1],
                  args.single, args.batch, args.repeats)
    print_summary(acc, times, n_poses, note)
    print_accuracy(acc)
    fsolve = make_fsolve(geom)
    report = {'geometry': geom.source, 'seed': args.seed, 'n_poses': n_poses,
              'python': sys.version.split()[0], 'machine': platform.machine(),
              'relative_error_definition':
                  f'mean |err|/|true| * 100 over |true| >= {REL_FLOOR_DEG} deg; range-normalised: '
                  f'mean |err| / (theta range 140 deg, phi range 90 deg) * 100',
              'accuracy': acc, 'speed': times, 'speed_note': note, 'paper_tables': {}}
    for label, (onnx_net, _) in nets.items():
        tables = paper_tables(geom, onnx_net, fsolve)
        print_tables(label, tables)
        report['paper_tables'][label] = tables
    report['elapsed_s'] = time.perf_counter() - start
    print(f'\n(elapsed {report["elapsed_s"]:.1f} s)')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))
        print(f'saved {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
