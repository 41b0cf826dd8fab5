"""The study of Tables 1-2 (network_study) and Table 3 (network_table3): rounds of seeds, the
time budget (driven by a fake clock, not the wall), the printed tables."""

import json

import pytest

from elbow_fk.kinematics import Geometry
from elbow_fk_training import study, table3
from elbow_fk_training.training import LMConfig

TINY = LMConfig(epochs=2, show=0)
COLUMNS = [('cascade', 'zscore'), ('feedforward', 'none')]


class FakeClock:
    """Time that moves only when ``advance`` is called: here by the study's log line after
    each training, so every training 'takes' ``per_training`` seconds."""

    def __init__(self, per_training: float):
        self.per_training, self.now, self.lines = per_training, 0.0, []

    def __call__(self) -> float:
        return self.now

    def log(self, line: str) -> None:
        self.lines.append(line)
        if line.startswith('['):  # one per training
            self.now += self.per_training


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


def test_rounds_give_every_column_the_same_seeds(geom, tmp_path):
    out = tmp_path / 'study.json'
    record = study.run_study(geom, [2, 3], COLUMNS, runs=3, budget_s=None, config=TINY,
                             first_seed=4, out=out, log=lambda *_: None)
    assert record['rounds_done'] == 3
    for hidden in ('2', '3'):
        for runs in record['tables'][hidden]['runs']:
            assert [r['seed'] for r in runs] == [4, 5, 6]
    assert json.loads(out.read_text())['rounds_done'] == 3


@pytest.mark.parametrize('budget, rounds', [(150.0, 2), (180.0, 3), (1.0, 1)])
def test_the_budget_stops_after_the_last_round_that_fits(geom, budget, rounds):
    # 2 trainings of 30 s per round: a round takes 60 s; a round starts only if it is
    # predicted to end within the budget (the first always runs)
    clock = FakeClock(30.0)
    record = study.run_study(geom, [2], COLUMNS, runs=20, budget_s=budget, config=TINY,
                             clock=clock, log=clock.log)
    assert record['rounds_done'] == rounds
    assert all(len(runs) == rounds for runs in record['tables']['2']['runs'])
    assert any(f'stopping after {rounds} complete rounds' in line for line in clock.lines)


def test_tables_print_ours_beside_the_paper_with_the_spread(geom, tmp_path, capsys):
    out = tmp_path / 'study.json'
    study.run_study(geom, [10], COLUMNS, runs=2, budget_s=None, config=TINY, out=out,
                    log=lambda *_: None)
    assert study.main(['--from-json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'Table 1: 10 neurons (ours / paper)' in text
    assert '/ 761' in text and '/ 908' in text  # the paper's mean epochs, CF zscore and FF -
    for row in ('grid worst err median', 'grid worst err min..max', 'best seed', 'runs (seeds)'):
        assert row in text
    assert '2 (0-1)' in text


def test_bad_study_arguments_are_refused(capsys):
    assert study.main(['--runs', '0']) == 2
    assert study.main(['--budget', '-1']) == 2
    with pytest.raises(SystemExit):
        study.main(['--columns', 'cascade:standard'])


def test_table3_prints_the_shipped_network_beside_the_paper(capsys):
    assert table3.main([]) == 0
    text = capsys.readouterr().out
    assert 'Cascade forward' in text and 'Levenberg' in text and '108' in text and '9.990e-07' in text
    assert 'worst error, 1-degree grid (12831 poses)' in text and '0.229 deg' in text


def test_table3_places_the_model_among_the_study_seeds(tmp_path, capsys):
    runs = [{'seed': s, 'grid_max_error_deg': e} for s, e in [(4, 0.4), (5, 0.229), (6, 0.3)]]
    record = {'columns': [{'type': 'cascade', 'preprocess': 'zscore'}],
              'tables': {'30': {'runs': [runs]}}}
    path = tmp_path / 'study.json'
    path.write_text(json.dumps(record))
    assert table3.main(['--study', str(path)]) == 0
    text = capsys.readouterr().out
    assert 'seeds trained with this recipe' in text and '3 (4-6)' in text
    assert 'min 0.229, median 0.300, max 0.400 deg' in text
    assert '0.229 deg: rank 1 of 3' in text
    assert '2 of 3' in text  # within the paper's 0.35 deg
    more = {'columns': record['columns'], 'tables': {'30': {'runs': [[
        {'seed': 6, 'grid_max_error_deg': 0.3}, {'seed': 7, 'grid_max_error_deg': 0.5}]]}}}
    other = tmp_path / 'more.json'
    other.write_text(json.dumps(more))
    assert table3.main(['--study', str(path), str(other)]) == 0
    text = capsys.readouterr().out
    assert '4 (4-7)' in text and 'rank 1 of 4' in text  # seed 6 counted once


# -------------------------------------------------------------- the FK benchmark's figures

def test_fk_benchmark_judges_every_method_on_the_same_poses(tmp_path):
    from elbow_fk_training import fk_benchmark

    out = tmp_path / 'bench.json'
    assert fk_benchmark.main(['--random', '300', '--single', '20', '--batch', '20', '--repeats', '2',
                              '--json', str(out)]) == 0
    report = json.loads(out.read_text())
    n = 12831 + report['accuracy'][fk_benchmark.FSOLVE]['random off-grid (300)']['n']
    assert report['n_poses'] == n
    for method, res in report['accuracy'].items():
        assert res['all']['n'] == n and res['all']['refused'] == 0, method
    acc = {m: r['all']['max_abs_deg'] for m, r in report['accuracy'].items()}
    assert acc[fk_benchmark.FSOLVE] < 1e-5 and acc['exact Newton (forward_kinematics)'] < 1e-9
    assert acc['fk_cascade30_zscore: network (onnxruntime)'] == pytest.approx(0.229, abs=5e-4)
    assert acc['fk_cascade30_zscore: fk_node solver (refinement_steps 1)'] < 0.002
    assert set(report['speed']) == set(report['accuracy'])


# -------------------------------------------------------------- measure, then decide

@pytest.fixture(scope='module')
def shipped_solver(geom):
    from elbow_common.params import defaults
    from elbow_fk import network
    from elbow_fk.fk_solver import FkSolver, fk_params

    return FkSolver(geom, network.OnnxForwardKinematics(geometry=geom), defaults(fk_params()))


def test_warm_start_follows_a_trajectory_with_the_network_once(geom, shipped_solver):
    import numpy as np

    from elbow_fk import kinematics as kin
    from elbow_fk_training import fk_decisions

    poses = fk_decisions.trajectories(geom, seconds=1.0)['full-speed sweep']
    lengths = fk_decisions.sensed(geom, poses, np.random.default_rng(0))
    exact = kin.forward_kinematics(geom, lengths, workspace_tol=shipped_solver.reachable.widen_rad)
    for steps, bound in ((1, 0.01), (2, 1e-5)):
        angles, refused, calls = fk_decisions.warm_start(shipped_solver, lengths, steps)
        assert refused == 0 and calls == 1
        assert np.degrees(np.abs(angles - exact)).max() < bound


def test_the_box_sweep_publishes_only_hinge_overtravel(geom, shipped_solver):
    from elbow_fk_training import fk_decisions

    rows = fk_decisions.measure_box_sweep(geom, shipped_solver.network, step_m=2e-3)
    assert [r['refinement_steps'] for r in rows] == [0, 1, 2, 3]
    for r in rows:
        assert r['outside_joint_ranges_image'] > 500
        assert r['worst_residual_m'] <= r['ik_tolerance_m']
        assert r['furthest_published_m'] < 0.44e-3 + r['ik_tolerance_m']


def test_the_float32_graph_keeps_the_contract(geom):
    import numpy as np

    from elbow_fk import kinematics as kin
    from elbow_fk import network
    from elbow_fk_training import fk_decisions

    session = fk_decisions.BoundSession(fk_decisions.float32_graph(network.DEFAULT_MODEL))
    poses = kin.workspace_grid(geom, np.radians(5.0))
    lengths = kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    out = session(lengths)
    assert out.dtype == np.float64 and out.shape == lengths.shape
    reference = network.OnnxForwardKinematics()(lengths)
    assert 0 < np.abs(out - reference).max() < np.radians(1e-3)  # float32 rounding, no more
    assert session.pose(*lengths[7].tolist()) == pytest.approx(tuple(out[7]), abs=1e-12)
