"""Rerun the paper's Tables 1 and 2: 20 Levenberg-Marquardt trainings per column.

Columns in the paper's order (feed-forward zscore, feed-forward mapminmax, cascade
mapminmax, cascade zscore, feed-forward without pre-processing), for 10 and 30
tansig neurons. Each run r uses seed r for both the 60/20/20 split and the
initialisation. Rows: mean epochs, variance of epochs (N-1), mean MSE (training
set, normalised outputs, at the best-validation epoch), printed beside the paper's.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from elbow_fk.kinematics import Geometry, workspace_grid
from elbow_fk_training.training import LMConfig, accuracy, make_dataset, raw_mse, train

COLUMNS = [('feedforward', 'zscore'), ('feedforward', 'mapminmax'), ('cascade', 'mapminmax'),
           ('cascade', 'zscore'), ('feedforward', 'none')]

SHORT = {'maximum epochs reached': 'epochs', 'validation stop': 'val', 'maximum mu reached': 'mu',
         'minimum gradient reached': 'grad', 'performance goal met': 'goal'}

PAPER = {  # Tables 1 and 2 of the paper, same column order
    10: {'mean_epochs': [638, 703, 601, 761, 908],
         'var_epochs': [1.232e5, 1.036e5, 1.338e5, 1.031e5, 4.274e4],
         'mean_mse': [1.428e-5, 1.654e-5, 1.282e-5, 1.023e-5, 1.53e-5]},
    30: {'mean_epochs': [150, 182, 140, 84, 260],
         'var_epochs': [3.859e3, 1.303e4, 1.622e4, 1.501e3, 6.262e3],
         'mean_mse': [1.428e-6, 1.306e-6, 1.259e-6, 1.288e-6, 9.921e-7]},
}


def summarise(runs: list[dict]) -> dict:
    ep = np.array([r['epochs'] for r in runs], float)
    reasons: dict = {}
    for r in runs:
        reasons[r['stop_reason']] = reasons.get(r['stop_reason'], 0) + 1
    mean = lambda k: float(np.mean([r[k] for r in runs]))  # noqa: E731
    return {'runs': len(runs), 'mean_epochs': float(ep.mean()),
            'var_epochs': float(ep.var(ddof=1)) if len(ep) > 1 else 0.0,
            'mean_mse': mean('mse_train'), 'mean_mse_test': mean('mse_test'),
            'mean_mse_rad2': mean('mse_train_rad2'),
            'mean_grid_max_error_deg': mean('grid_max_error_deg'),
            'max_grid_max_error_deg': float(np.max([r['grid_max_error_deg'] for r in runs])),
            'mean_seconds': mean('seconds'), 'stop_reasons': reasons}


def format_table(hidden: int, summaries: list[dict | None]) -> str:
    heads = [f'{"FF" if k == "feedforward" else "CF"} {p if p != "none" else "-"}' for k, p in COLUMNS]
    lines = [f'Table {1 if hidden == 10 else 2 if hidden == 30 else "-"}: {hidden} neurons '
             f'(ours / paper)',
             f'{"":24s}' + ''.join(f'{h:>22s}' for h in heads)]
    paper = PAPER.get(hidden)
    rows = [('Mean epochs number', 'mean_epochs', '{:.0f}'),
            ('Variance epochs', 'var_epochs', '{:.3e}'),
            ('Mean mse error', 'mean_mse', '{:.3e}')]
    for label, key, fmt in rows:
        cells = []
        for c, s in enumerate(summaries):
            ours = fmt.format(s[key]) if s else '-'
            theirs = fmt.format(paper[key][c]) if paper else '-'
            cells.append(f'{ours} / {theirs}')
        lines.append(f'{label:24s}' + ''.join(f'{c:>22s}' for c in cells))
    extra = [('runs', 'runs', '{:d}'), ('mean test mse', 'mean_mse_test', '{:.3e}'),
             ('mean mse [rad^2]', 'mean_mse_rad2', '{:.3e}'),
             ('mean grid max err [deg]', 'mean_grid_max_error_deg', '{:.3f}'),
             ('worst grid max err [deg]', 'max_grid_max_error_deg', '{:.3f}'),
             ('mean time/training [s]', 'mean_seconds', '{:.1f}')]
    for label, key, fmt in extra:
        lines.append(f'{label:24s}' + ''.join(
            f'{(fmt.format(s[key]) if s else "-"):>22s}' for s in summaries))
    lines.append(f'{"stop reasons":24s}' + ''.join(
        f'{(", ".join(f"{v} {SHORT.get(k, k)}" for k, v in s["stop_reasons"].items()) if s else "-"):>22s}'
        for s in summaries))
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='network_study', description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=20, help='trainings per column (paper: 20)')
    ap.add_argument('--hidden', type=int, nargs='+', default=[10, 30])
    ap.add_argument('--geometry', help='geometry YAML (default: the shipped one)')
    ap.add_argument('--epochs', type=int, default=1000)
    ap.add_argument('--first-seed', type=int, default=0)
    ap.add_argument('--out', default='runs/study.json')
    args = ap.parse_args(argv)
    if args.runs < 1:
        print('network_study: --runs must be >= 1', file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    geom = Geometry.from_yaml(args.geometry)
    grid = workspace_grid(geom)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = LMConfig(epochs=args.epochs, show=0)
    record = {'created': _dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'),
              'geometry': geom.to_dict(), 'runs_per_column': args.runs,
              'lm': vars(cfg), 'torch': torch.__version__, 'paper': PAPER,
              'columns': [{'type': k, 'preprocess': p} for k, p in COLUMNS], 'tables': {}}
    datasets = {}
    t_start = time.perf_counter()
    for hidden in args.hidden:
        table = record['tables'][str(hidden)] = {'runs': [[] for _ in COLUMNS], 'summary': []}
        for c, (kind, pre) in enumerate(COLUMNS):
            for run in range(args.runs):
                seed = args.first_seed + run
                data = datasets.get(seed) or datasets.setdefault(seed, make_dataset(geom, seed))
                res = train(data, kind, hidden, pre, seed, cfg, log=None)
                acc = accuracy(res.predict, geom, grid)
                table['runs'][c].append({
                    'seed': seed, 'epochs': res.epochs, 'best_epoch': res.best_epoch,
                    'stop_reason': res.stop_reason, 'mse_train': res.perf['train'],
                    'mse_val': res.perf['val'], 'mse_test': res.perf['test'],
                    'mse_train_rad2': raw_mse(res, data, data.train),
                    'grid_max_error_deg': acc['max_abs_error_deg'],
                    'grid_mean_error_deg': acc['mean_abs_error_deg'],
                    'seconds': round(res.seconds, 2)})
                print(f'[{time.perf_counter() - t_start:7.0f} s] {hidden:3d} {kind:11s} {pre:9s} '
                      f'run {run + 1:2d}/{args.runs}: {res.epochs:4d} epochs ({res.stop_reason}), '
                      f'mse {res.perf["train"]:.3e}, grid max err {acc["max_abs_error_deg"]:.3f} deg',
                      flush=True)
                out.write_text(json.dumps(record, indent=1) + '\n')
            table['summary'].append(summarise(table['runs'][c]))
        record['total_seconds'] = round(time.perf_counter() - t_start, 1)
        out.write_text(json.dumps(record, indent=1) + '\n')
    print()
    for hidden in args.hidden:
        print(format_table(hidden, record['tables'][str(hidden)]['summary']))
        print()
    print(f'total {record["total_seconds"]:.0f} s; results in {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
