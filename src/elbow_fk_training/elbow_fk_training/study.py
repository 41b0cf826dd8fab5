"""Rerun the paper's Tables 1 and 2: Levenberg-Marquardt trainings over seeds, per column.

Columns in the paper's order (feed-forward zscore, feed-forward mapminmax, cascade
mapminmax, cascade zscore, feed-forward without pre-processing), for 10 and 30 tansig
neurons. Run r uses seed ``first_seed + r`` for both the 60/20/20 split and the
initialisation, so the cascade-zscore-30 run of seed s is ``train_network --seed s``.
Rows: the paper's (mean epochs, variance of epochs (N-1), mean MSE on the training set,
normalised outputs, at the best-validation epoch) ours beside theirs, then the spread over
seeds: MSE and the worst error on the 1-degree grid (median and range).

The trainings go in rounds, one seed for every column per round, so a time budget
(``--budget``) stops after the last complete round that fits: every column then has the
same seeds. Without a budget it runs ``--runs`` rounds (the paper: 20).

    network_study                    # the paper's protocol: 20 seeds per column (~1 h here)
    network_study --budget 300       # as many complete rounds as fit in ~5 minutes
    network_study --from-json runs/study.json     # print the tables of a saved study
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import numpy as np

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
PAPER_WORST_ERROR_DEG = 0.35  # the paper's worst case of its chosen network (Section 4.2)


def column_label(kind: str, preprocess: str) -> str:
    return f'{"FF" if kind == "feedforward" else "CF"} {preprocess if preprocess != "none" else "-"}'


def parse_column(text: str) -> tuple[str, str]:
    """'cascade:zscore' -> ('cascade', 'zscore'), one of COLUMNS."""
    kind, _, pre = text.partition(':')
    if (kind, pre) not in COLUMNS:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected one of {", ".join(f"{k}:{p}" for k, p in COLUMNS)}')
    return kind, pre


def summarise(runs: list[dict]) -> dict:
    ep = np.array([r['epochs'] for r in runs], float)
    err = np.array([r['grid_max_error_deg'] for r in runs], float)
    mse = np.array([r['mse_train'] for r in runs], float)
    reasons: dict = {}
    for r in runs:
        reasons[r['stop_reason']] = reasons.get(r['stop_reason'], 0) + 1
    mean = lambda k: float(np.mean([r[k] for r in runs]))  # noqa: E731
    best = runs[int(np.argmin(err))]
    return {'runs': len(runs), 'seeds': [r['seed'] for r in runs],
            'mean_epochs': float(ep.mean()),
            'var_epochs': float(ep.var(ddof=1)) if len(ep) > 1 else 0.0,
            'mean_mse': float(mse.mean()), 'median_mse': float(np.median(mse)),
            'min_mse': float(mse.min()), 'max_mse': float(mse.max()),
            'mean_mse_test': mean('mse_test'), 'mean_mse_rad2': mean('mse_train_rad2'),
            'median_grid_max_error_deg': float(np.median(err)),
            'min_grid_max_error_deg': float(err.min()), 'max_grid_max_error_deg': float(err.max()),
            'runs_within_paper_worst': int(np.count_nonzero(err <= PAPER_WORST_ERROR_DEG)),
            'best_seed': int(best['seed']), 'mean_seconds': mean('seconds'),
            'stop_reasons': reasons}


def format_table(hidden: int, columns: list[tuple[str, str]], summaries: list[dict | None]) -> str:
    width = 24
    lines = [f'Table {1 if hidden == 10 else 2 if hidden == 30 else "-"}: {hidden} neurons '
             f'(ours / paper)',
             f'{"":28s}' + ''.join(f'{column_label(k, p):>{width}s}' for k, p in columns)]
    paper = PAPER.get(hidden)
    paper_col = [COLUMNS.index(c) for c in columns]
    rows = [('Mean epochs number', 'mean_epochs', '{:.0f}'),
            ('Variance epochs', 'var_epochs', '{:.3e}'),
            ('Mean mse error', 'mean_mse', '{:.3e}')]
    for label, key, fmt in rows:
        cells = []
        for c, s in zip(paper_col, summaries):
            ours = fmt.format(s[key]) if s else '-'
            theirs = fmt.format(paper[key][c]) if paper else '-'
            cells.append(f'{ours} / {theirs}')
        lines.append(f'{label:28s}' + ''.join(f'{c:>{width}s}' for c in cells))

    def cell(s, text):
        return f'{(text(s) if s else "-"):>{width}s}'

    extra = [
        ('runs (seeds)', lambda s: f'{s["runs"]} ({s["seeds"][0]}-{s["seeds"][-1]})'),
        ('mse median', lambda s: f'{s["median_mse"]:.3e}'),
        ('mse min..max', lambda s: f'{s["min_mse"]:.2e}..{s["max_mse"]:.2e}'),
        ('grid worst err median [deg]', lambda s: f'{s["median_grid_max_error_deg"]:.3f}'),
        ('grid worst err min..max',
         lambda s: f'{s["min_grid_max_error_deg"]:.3f}..{s["max_grid_max_error_deg"]:.3f}'),
        (f'runs <= paper {PAPER_WORST_ERROR_DEG} deg', lambda s: f'{s["runs_within_paper_worst"]} of {s["runs"]}'),
        ('best seed (grid worst err)', lambda s: f'{s["best_seed"]}'),
        ('mean test mse', lambda s: f'{s["mean_mse_test"]:.3e}'),
        ('mean time/training [s]', lambda s: f'{s["mean_seconds"]:.1f}'),
        ('stop reasons', lambda s: ', '.join(f'{v} {SHORT.get(k, k)}' for k, v in s['stop_reasons'].items())),
    ]
    for label, text in extra:
        lines.append(f'{label:28s}' + ''.join(cell(s, text) for s in summaries))
    return '\n'.join(lines)


def print_tables(record: dict) -> None:
    columns = [(c['type'], c['preprocess']) for c in record['columns']]
    for hidden, table in record['tables'].items():
        summaries = [summarise(runs) if runs else None for runs in table['runs']]
        print(format_table(int(hidden), columns, summaries))
        print()


def run_study(geom, hidden_sizes, columns, runs: int, budget_s: float | None, config,
              first_seed: int = 0, out: Path | None = None, clock=time.perf_counter,
              log=print) -> dict:
    """Train in rounds (one seed, every hidden size and column) until ``runs`` rounds are
    done or the next round would end past ``budget_s`` (its duration predicted as the mean
    of the rounds so far; the first round always runs). Returns the record (also written
    to ``out`` after every training)."""
    import torch

    from elbow_fk.kinematics import workspace_grid
    from elbow_fk_training.training import accuracy, make_dataset, raw_mse, train

    grid = workspace_grid(geom)
    record = {'created': _dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'),
              'geometry': geom.to_dict(), 'rounds_requested': runs, 'budget_s': budget_s,
              'lm': vars(config), 'torch': torch.__version__, 'paper': PAPER,
              'columns': [{'type': k, 'preprocess': p} for k, p in columns],
              'tables': {str(h): {'runs': [[] for _ in columns]} for h in hidden_sizes}}
    start = clock()
    rounds_done = 0
    for r in range(runs):
        elapsed = clock() - start
        if budget_s is not None and rounds_done and elapsed + elapsed / rounds_done > budget_s:
            log(f'budget {budget_s:.0f} s: stopping after {rounds_done} complete rounds '
                f'({elapsed:.0f} s; the next would take ~{elapsed / rounds_done:.0f} s)')
            break
        seed = first_seed + r
        data = make_dataset(geom, seed)
        for hidden in hidden_sizes:
            table = record['tables'][str(hidden)]
            for c, (kind, pre) in enumerate(columns):
                res = train(data, kind, hidden, pre, seed, config, log=None)
                acc = accuracy(res.predict, geom, grid)
                table['runs'][c].append({
                    'seed': seed, 'epochs': res.epochs, 'best_epoch': res.best_epoch,
                    'stop_reason': res.stop_reason, 'mse_train': res.perf['train'],
                    'mse_val': res.perf['val'], 'mse_test': res.perf['test'],
                    'mse_train_rad2': raw_mse(res, data, data.train),
                    'grid_max_error_deg': acc['max_abs_error_deg'],
                    'grid_mean_error_deg': acc['mean_abs_error_deg'],
                    'seconds': round(res.seconds, 2)})
                log(f'[{clock() - start:7.0f} s] seed {seed:2d} {hidden:3d} {kind:11s} {pre:9s}: '
                    f'{res.epochs:4d} epochs ({res.stop_reason}), mse {res.perf["train"]:.3e}, '
                    f'grid worst err {acc["max_abs_error_deg"]:.3f} deg')
                if out is not None:
                    out.write_text(json.dumps(record, indent=1) + '\n')
        rounds_done += 1
    record['rounds_done'] = rounds_done
    record['total_seconds'] = round(clock() - start, 1)
    if out is not None:
        out.write_text(json.dumps(record, indent=1) + '\n')
    return record


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='network_study', description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=20, help='seeds per column (paper: 20)')
    ap.add_argument('--budget', type=float, metavar='SECONDS',
                    help='stop after the last complete round that fits in this many seconds')
    ap.add_argument('--hidden', type=int, nargs='+', default=[10, 30])
    ap.add_argument('--columns', type=parse_column, nargs='+', metavar='TYPE:PREPROCESS',
                    help='a subset of the columns, e.g. cascade:zscore (default: all five)')
    ap.add_argument('--geometry', help='geometry YAML (default: the shipped one)')
    ap.add_argument('--epochs', type=int, default=1000)
    ap.add_argument('--first-seed', type=int, default=0)
    ap.add_argument('--out', default='runs/study.json')
    ap.add_argument('--from-json', type=Path, metavar='STUDY_JSON',
                    help='print the tables of a saved study and exit (no training)')
    args = ap.parse_args(argv)
    if args.from_json:
        try:
            record = json.loads(args.from_json.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            print(f'network_study: {args.from_json}: {exc}', file=sys.stderr)
            return 2
        print_tables(record)
        return 0
    if args.runs < 1 or args.epochs < 1 or (args.budget is not None and args.budget <= 0):
        print('network_study: --runs and --epochs must be >= 1, --budget > 0', file=sys.stderr)
        return 2
    import torch

    from elbow_fk.kinematics import Geometry
    from elbow_fk_training.training import LMConfig

    torch.set_num_threads(1)
    geom = Geometry.from_yaml(args.geometry)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    record = run_study(geom, args.hidden, args.columns or COLUMNS, args.runs, args.budget,
                       LMConfig(epochs=args.epochs, show=0), args.first_seed, out)
    print()
    print_tables(record)
    print(f'{record["rounds_done"]} rounds in {record["total_seconds"]:.0f} s; results in {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
