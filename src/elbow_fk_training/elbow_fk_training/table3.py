"""Print the paper's Table 3 (the selected network's parameters and performance) beside ours.

Ours is read from the model's metadata (written by ``train_network``), so this needs no
training. With ``--study`` (a ``network_study`` JSON) it also prints how the model compares
with the other seeds of its recipe (the study's cascade-forward zscore 30-neuron column):
the distribution of their worst errors, and where the shipped seed ranks.

    network_table3                                  # the shipped model
    network_table3 --study runs/study.json          # and its place among the seeds
    network_table3 --study a.json b.json            # seeds from several studies together
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

PAPER_TABLE_3 = {'type': 'Cascade forward', 'training': 'Levenberg Marquardt',
                 'output': 'purelin', 'hidden_function': 'tansig', 'neurons': 30, 'epochs': 108,
                 'preprocessing': 'zscore', 'mse': 9.99e-7}
PAPER_WORST_ERROR_DEG = 0.35


def table3_rows(meta: dict) -> list[tuple[str, str, str]]:
    """(row, ours, paper) for the model described by ``meta``."""
    arch, train = meta['architecture'], meta['training']
    kind = {'cascade': 'Cascade forward', 'feedforward': 'Feed forward'}[arch['type']]
    p = PAPER_TABLE_3
    return [
        ('Type', kind, p['type']),
        ('Training function', train['algorithm'], p['training']),
        ('Output layer function', arch['output_function'], p['output']),
        ('Hidden layer function', arch['hidden_function'], p['hidden_function']),
        ('Neurons number', str(arch['hidden']), str(p['neurons'])),
        ('Epochs number', f'{train["epochs"]} (best {train["best_epoch"]}; {train["stop_reason"]})',
         str(p['epochs'])),
        ('Preprocessing function', meta['preprocessing']['method'], p['preprocessing']),
        ('Mean square error', f'{meta["mse"]["train"]:.3e} (training set, normalised)', f'{p["mse"]:.3e}'),
    ]


def extra_rows(meta: dict) -> list[tuple[str, str]]:
    grid, off = meta['accuracy_grid'], meta.get('accuracy_offgrid')
    train = meta['training']
    rows = [('seed (split and initialisation)', str(train['seed'])),
            ('parameters', str(meta['architecture']['parameters'])),
            ('test set mse (normalised)', f'{meta["mse"]["test"]:.3g}'),
            (f'worst error, 1-degree grid ({grid["n_poses"]} poses)',
             f'{grid["max_abs_error_deg"]:.3f} deg at {grid["worst_pose_deg"]} deg '
             f'(paper: {PAPER_WORST_ERROR_DEG} deg)'),
            ('mean error, 1-degree grid', f'{grid["mean_abs_error_deg"]:.4f} deg')]
    if off:
        rows.append((f'worst error, off-grid ({off["n_poses"]} poses)',
                     f'{off["max_abs_error_deg"]:.3f} deg'))
    rows.append(('training time', f'{train["seconds"]:.0f} s ({meta["versions"]["torch"]})'))
    return rows


def recipe_runs(study: dict, hidden: int = 30) -> list[dict]:
    """The runs of the study's cascade zscore column at ``hidden`` neurons ([] if none)."""
    columns = [(c['type'], c['preprocess']) for c in study['columns']]
    table = study['tables'].get(str(hidden))
    if table is None or ('cascade', 'zscore') not in columns:
        return []
    return table['runs'][columns.index(('cascade', 'zscore'))]


def seed_rows(studies: list[dict], seed: int, hidden: int = 30) -> list[tuple[str, str]]:
    """The model's recipe over the seeds of one or more studies (their CF zscore column at
    ``hidden``; a seed in several studies counts once, the same training)."""
    errors = {r['seed']: r['grid_max_error_deg'] for study in studies for r in recipe_runs(study, hidden)}
    if not errors:
        return [('seeds', f'no cascade zscore {hidden}-neuron runs in the study')]
    values = np.array(sorted(errors.values()))
    ranked = sorted(errors, key=errors.get)
    rows = [('seeds trained with this recipe', f'{len(errors)} ({min(errors)}-{max(errors)})'),
            ('their worst grid error', f'min {values[0]:.3f}, median {np.median(values):.3f}, '
                                       f'max {values[-1]:.3f} deg'),
            (f'seeds within the paper\'s {PAPER_WORST_ERROR_DEG} deg',
             f'{int(np.count_nonzero(values <= PAPER_WORST_ERROR_DEG))} of {len(values)}')]
    if seed in errors:
        rows.append((f'seed {seed} (this model)', f'{errors[seed]:.3f} deg: rank {ranked.index(seed) + 1} '
                                                  f'of {len(ranked)} (1 = lowest)'))
    else:
        rows.append((f'seed {seed} (this model)', 'not in the study'))
    return rows


def main(argv=None) -> int:
    from elbow_fk.network import DEFAULT_MODEL, ModelError, load_metadata

    ap = argparse.ArgumentParser(prog='network_table3', description=__doc__.splitlines()[0])
    ap.add_argument('--model', type=Path, default=DEFAULT_MODEL, help='ONNX model (default: shipped)')
    ap.add_argument('--study', type=Path, nargs='+', default=[],
                    help='network_study JSON file(s): place the model among their seeds')
    args = ap.parse_args(argv)
    try:
        meta = load_metadata(args.model)
        studies = [json.loads(path.read_text()) for path in args.study]
        rows = table3_rows(meta)
        extra = extra_rows(meta)
    except (ModelError, OSError, json.JSONDecodeError, KeyError) as exc:
        print(f'network_table3: {exc}', file=sys.stderr)
        return 2
    print(f'Table 3: parameters and performance of the selected network ({args.model.name}; ours / paper)')
    width = max(len(r[0]) for r in rows + extra) + 2
    ours_width = max(len(r[1]) for r in rows) + 2
    print(f'{"":{width}}{"ours":{ours_width}}paper')
    for label, ours, paper in rows:
        print(f'{label:{width}}{ours:{ours_width}}{paper}')
    print()
    for label, value in extra:
        print(f'{label:{width}}{value}')
    if studies:
        print()
        for label, value in seed_rows(studies, meta['training']['seed'], meta['architecture']['hidden']):
            print(f'{label:{width}}{value}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
