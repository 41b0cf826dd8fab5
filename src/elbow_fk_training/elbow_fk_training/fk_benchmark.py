"""FK benchmark: accuracy and speed of the neural FK against the exact solvers.

Accuracy: the 1-degree grid (the paper's 12,831 training poses) and random poses off
the grid (seeded, uniform over the workspace), for the network alone and followed by
one and two Newton steps (``kinematics.newton_step``); paper Tables 4 and 5 recomputed.
Speed: median time per pose, in one run, of onnxruntime (single pose and batch), the
same network in numpy, exact Newton, the closed form and scipy.optimize.fsolve (the
analogue of the MATLAB ``solve`` the paper compares against).

Errors are in degrees. The paper's relative error |error| / |true| (in %) is undefined
at true = 0 (theta = 0 and phi = 0 are both in the grid), so its mean is taken over the
poses with |true| >= 1 deg only (the count excluded is printed); the range-normalised
error |error| / (angle range: 140 deg for theta, 90 deg for phi), which covers every
pose, is printed beside it.

    fk_benchmark [--model PATH]... [--json out.json]      (or python -m elbow_fk.benchmark)
"""

from __future__ import annotations

import argparse
import json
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


# ----------------------------------------------------------------------------- helpers

def error_stats(estimate: np.ndarray, truth: np.ndarray, geom: kin.Geometry) -> dict:
    """Absolute (deg) and relative (%) errors of (theta, phi) estimates, per angle."""
    err = np.degrees(np.abs(estimate - truth))
    true_deg = np.abs(np.degrees(truth))
    ranges = np.degrees([np.ptp(geom.theta_limits), np.ptp(geom.phi_limits)])
    out = {}
    for k, name in enumerate(('theta', 'phi')):
        e = err[:, k]
        keep = true_deg[:, k] >= REL_FLOOR_DEG
        finite = bool(np.all(np.isfinite(e)))
        out[name] = {
            'max_abs_deg': float(np.max(e)) if finite else float('nan'),
            'mean_abs_deg': float(np.mean(e)) if finite else float('nan'),
            'mean_rel_pct': float(np.mean(e[keep] / true_deg[keep, k]) * 100) if finite else float('nan'),
            'rel_excluded': int(np.count_nonzero(~keep)),
            'mean_range_pct': float(np.mean(e) / ranges[k] * 100) if finite else float('nan'),
        }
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


def load_network(path: Path, geom: kin.Geometry, threads: int):
    from elbow_fk.network import NumpyNetwork, OnnxForwardKinematics

    return (OnnxForwardKinematics(path, threads=threads, geometry=geom),
            NumpyNetwork(path, geometry=geom))


def _refine(geom, lengths, angles, steps):
    for _ in range(steps):
        angles = kin.newton_step(geom, lengths, angles)
    return angles


# ----------------------------------------------------------------------------- sections

def accuracy(geom, net, datasets) -> dict:
    out = {}
    for name, (poses, lengths) in datasets.items():
        raw = net(lengths)
        out[name] = {'n': len(poses)}
        for steps, label in ((0, 'network'), (1, 'network + 1 Newton'), (2, 'network + 2 Newton')):
            out[name][label] = error_stats(_refine(geom, lengths, raw, steps), poses, geom)
    return out


def paper_tables(geom, net, fsolve) -> list[dict]:
    rows = []
    for (pose_deg, paper_l, paper_ann, paper_solve), (paper_e_ann, paper_e_solve) in zip(
            PAPER_ROWS, PAPER_TABLE_5):
        truth = np.radians(pose_deg, dtype=float)
        lengths = kin.inverse_kinematics(geom, *truth)
        ours = net(lengths)
        refined = _refine(geom, lengths, ours, 1)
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


def speed(geom, nets: dict, poses, lengths, n_single: int, batch: int, repeats: int,
          fsolve_n: int) -> list[dict]:
    """Rows: method, mode, ns per pose, max abs error (deg) on the timed sample."""
    single_l, single_p = lengths[:n_single], poses[:n_single]
    batch_l, batch_p = lengths[:batch], poses[:batch]
    rows = []

    def add(method, mode, ns, est, truth):
        err = float(np.max(np.degrees(np.abs(np.asarray(est) - truth))))
        rows.append({'method': method, 'mode': mode, 'ns_per_pose': ns, 'max_abs_err_deg': err})

    def single(method, fn, inputs=single_l, truth=single_p):
        ns = median_ns_single(fn, inputs)
        add(method, 'single', ns, [fn(x) for x in inputs], truth)

    def batched(method, fn):
        add(method, f'batch {batch}', median_ns_batch(fn, batch_l, repeats), fn(batch_l), batch_p)

    for label, (onnx_net, numpy_net) in nets.items():
        single(f'{label}: onnxruntime', onnx_net)
        batched(f'{label}: onnxruntime', onnx_net)
        single(f'{label}: numpy', numpy_net)
        batched(f'{label}: numpy', numpy_net)
        single(f'{label}: onnxruntime + 1 Newton step',
               lambda x, f=onnx_net: kin.newton_step(geom, x, f(x)))
        batched(f'{label}: onnxruntime + 1 Newton step',
                lambda x, f=onnx_net: kin.newton_step(geom, x, f(x)))
    single('exact Newton (forward_kinematics)', lambda x: kin.forward_kinematics(geom, x))
    batched('exact Newton (forward_kinematics)', lambda x: kin.forward_kinematics(geom, x))
    if kin.is_mirror_symmetric(geom):
        single('closed form (degree-8 polynomial)',
               lambda x: kin.forward_kinematics_closed_form(geom, x))
        batched('closed form (degree-8 polynomial)',
                lambda x: kin.forward_kinematics_closed_form(geom, x))
    single('scipy fsolve (finite-difference Jacobian)', make_fsolve(geom),
           lengths[:fsolve_n], poses[:fsolve_n])
    single('scipy fsolve (analytic Jacobian)', make_fsolve(geom, True),
           lengths[:fsolve_n], poses[:fsolve_n])
    return rows


# ----------------------------------------------------------------------------- printing

def _fmt_time(ns: float) -> str:
    return f'{ns / 1e3:9.2f} us' if ns >= 1e3 else f'{ns:9.0f} ns'


def print_accuracy(label: str, acc: dict) -> None:
    print(f'\n== Accuracy: {label}')
    print(f'   (abs error in deg; rel = mean |err|/|true| % over |true| >= {REL_FLOOR_DEG:g} deg; '
          f'range = mean |err|/range %)')
    head = (f'{"data set":<26}{"method":<21}{"max th":>9}{"max ph":>9}{"mean th":>10}'
            f'{"mean ph":>10}{"rel th%":>10}{"rel ph%":>10}{"rng th%":>10}{"rng ph%":>10}')
    print(head)
    print('-' * len(head))
    for name, res in acc.items():
        for method, s in res.items():
            if method == 'n':
                continue
            t, p = s['theta'], s['phi']
            print(f'{name:<26}{method:<21}{t["max_abs_deg"]:9.2e}{p["max_abs_deg"]:9.2e}'
                  f'{t["mean_abs_deg"]:10.2e}{p["mean_abs_deg"]:10.2e}{t["mean_rel_pct"]:10.2e}'
                  f'{p["mean_rel_pct"]:10.2e}{t["mean_range_pct"]:10.2e}{p["mean_range_pct"]:10.2e}')
        first = next(v for k, v in res.items() if k != 'n')
        print(f'{"":<26}(n = {res["n"]}; rel excludes {first["theta"]["rel_excluded"]} poses '
              f'for theta, {first["phi"]["rel_excluded"]} for phi)')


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


def print_speed(rows: list[dict], meta: dict) -> None:
    print(f'\n== Speed per pose (median over repeats, time.perf_counter_ns; {meta["note"]})')
    width = max(len(r['method']) for r in rows) + 2
    head = f'{"method":<{width}}{"mode":<12}{"time/pose":>13}{"max abs err deg":>17}'
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["method"]:<{width}}{r["mode"]:<12}{_fmt_time(r["ns_per_pose"]):>13}'
              f'{r["max_abs_err_deg"]:17.2e}')


def verdict(rows: list[dict], model_labels: list[str]) -> list[str]:
    """Plain-language answer to the paper's speed claim, from the measured rows."""
    t = {(r['method'], r['mode']): r for r in rows}

    def get(method, single=True):
        for (m, mode), r in t.items():
            if m == method and (mode == 'single') == single:
                return r
        return None

    fs = get('scipy fsolve (finite-difference Jacobian)')
    nt, nt_b = get('exact Newton (forward_kinematics)'), get('exact Newton (forward_kinematics)', False)
    cf = get('closed form (degree-8 polynomial)')
    exact_err = max(r['max_abs_err_deg'] for r in (nt, nt_b, cf) if r)
    lines = []
    for label in model_labels:
        ox, ox_b = get(f'{label}: onnxruntime'), get(f'{label}: onnxruntime', False)
        ref, ref_b = get(f'{label}: onnxruntime + 1 Newton step'), get(
            f'{label}: onnxruntime + 1 Newton step', False)
        us = lambda r: r['ns_per_pose'] / 1e3  # noqa: E731
        lines.append(
            f'{label}: single pose, network (onnxruntime) {us(ox):.2f} us vs scipy fsolve '
            f'{us(fs):.1f} us: ratio network/fsolve = {us(ox) / us(fs):.3f} '
            f'({us(fs) / us(ox):.0f}x faster) -> the paper\'s claim '
            + ('HOLDS against fsolve.' if us(ox) < us(fs) else 'does NOT hold against fsolve.'))
        lines.append(
            f'{label}: single pose, network/exact Newton = {us(ox):.2f}/{us(nt):.2f} us = '
            f'{us(ox) / us(nt):.3f}'
            + (f'; network/closed form = {us(ox) / us(cf):.3f}' if cf else '')
            + f'; batch of {ox_b["mode"].split()[-1]}: network/Newton = '
              f'{ox_b["ns_per_pose"]:.0f}/{nt_b["ns_per_pose"]:.0f} ns = '
              f'{ox_b["ns_per_pose"] / nt_b["ns_per_pose"]:.3f} -> the network is '
            + ('faster than a well-implemented exact Newton too' if ox['ns_per_pose'] < nt['ns_per_pose']
               and ox_b['ns_per_pose'] < nt_b['ns_per_pose'] else
               'NOT faster than a well-implemented exact Newton in every mode') + '.')
        lines.append(
            f'{label}: but it is not exact: max error {ox["max_abs_err_deg"]:.3g} deg alone, '
            f'{ref["max_abs_err_deg"]:.3g} deg after 1 Newton step ({us(ref):.2f} us single, '
            f'{ref_b["ns_per_pose"]:.0f} ns batch), vs <= {exact_err:.1g} deg for the exact '
            f'solvers (fsolve: {fs["max_abs_err_deg"]:.1g} deg at its default xtol); single pose, '
            f'network + 1 Newton step / exact Newton = {us(ref) / us(nt):.2f}.')
    return lines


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
    ap.add_argument('--fsolve', type=int, default=1000, help='poses timed with fsolve')
    ap.add_argument('--threads', type=int, default=1, help='onnxruntime threads')
    ap.add_argument('--json', type=Path, help='also save all figures to this JSON file')
    args = ap.parse_args(argv)

    start = time.perf_counter()
    try:
        geom = kin.Geometry.from_yaml(args.geometry)
        kin.check_workspace(geom)
    except kin.GeometryError as exc:
        print(f'fk_benchmark: {exc}', file=sys.stderr)
        return 2
    try:
        models = args.model or _default_models()
        nets = {}
        for path in models:
            label = Path(path).stem
            if label in nets:
                label = str(path)
            nets[label] = load_network(Path(path), geom, args.threads)
    except ImportError as exc:
        print(f'fk_benchmark: the network runtime is not available ({exc})', file=sys.stderr)
        return 2
    except ValueError as exc:   # network.ModelError
        print(f'fk_benchmark: {exc}', file=sys.stderr)
        return 2

    grid = kin.workspace_grid(geom)
    rand = random_poses(geom, args.random, args.seed)
    datasets = {
        f'grid 1 deg ({len(grid)})': (grid, kin.inverse_kinematics(geom, grid[:, 0], grid[:, 1])),
        f'random off-grid ({len(rand)})': (rand, kin.inverse_kinematics(geom, rand[:, 0], rand[:, 1])),
    }
    fsolve = make_fsolve(geom)
    print(f'fk_benchmark: geometry {geom.source}; models: '
          + ', '.join(f'{k} ({v[0].path})' for k, v in nets.items()))
    report = {'geometry': geom.source, 'seed': args.seed, 'models': {}, 'python': sys.version.split()[0],
              'machine': platform.machine(), 'relative_error_definition':
              f'mean |err|/|true| * 100 over |true| >= {REL_FLOOR_DEG} deg; range-normalised: '
              f'mean |err| / (theta range 140 deg, phi range 90 deg) * 100'}
    for label, (onnx_net, numpy_net) in nets.items():
        grid_l = datasets[next(iter(datasets))][1]
        agree = float(np.max(np.abs(onnx_net(grid_l) - numpy_net(grid_l))))
        acc = accuracy(geom, onnx_net, datasets)
        print_accuracy(f'{label} (onnxruntime; numpy network agrees to {np.degrees(agree):.1e} deg)', acc)
        rows = paper_tables(geom, onnx_net, fsolve)
        print_tables(label, rows)
        report['models'][label] = {'path': str(onnx_net.path), 'onnx_vs_numpy_max_rad': agree,
                                   'accuracy': acc, 'paper_tables': rows}

    poses, lengths = datasets[next(k for k in datasets if k.startswith('random'))]
    note = (f'single: {args.single} poses one call each (fsolve: {args.fsolve}); batch: '
            f'{args.repeats} repeats of {args.batch} poses; onnxruntime threads={args.threads}')
    rows = speed(geom, nets, poses, lengths, args.single, args.batch, args.repeats, args.fsolve)
    print_speed(rows, {'note': note})
    lines = verdict(rows, list(nets))
    print('\n== Verdict')
    for line in lines:
        print('  ' + line)
    report.update({'speed': rows, 'speed_note': note, 'verdict': lines,
                   'elapsed_s': time.perf_counter() - start})
    print(f'\n(elapsed {report["elapsed_s"]:.1f} s)')
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))
        print(f'saved {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
