"""Training of the neural forward kinematics (torch, Levenberg-Marquardt) and its export:
the exported graph equals the torch network, training is reproducible, and a poorly
trained model is refused by fk_node's start-up self-test."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from elbow_common.params import defaults
from elbow_fk import network
from elbow_fk.fk_solver import FkSolver, fk_params
from elbow_fk.kinematics import Geometry, inverse_kinematics, workspace_grid
from elbow_fk.network import DEFAULT_MODEL, ModelError, NumpyNetwork, OnnxForwardKinematics
from elbow_fk_training import training

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


@pytest.fixture(scope='module')
def grid(geom):
    poses = workspace_grid(geom)
    return poses, inverse_kinematics(geom, poses[:, 0], poses[:, 1])


@pytest.fixture(scope='module')
def small_model(tmp_path_factory, geom):
    """A network trained in about a second on a 5-degree grid, exported."""
    data = training.make_dataset(geom, seed=3, step_deg=5.0)
    cfg = training.LMConfig(epochs=15, show=0)
    result = training.train(data, 'cascade', 6, 'zscore', seed=3, config=cfg, log=None)
    path = tmp_path_factory.mktemp('model') / 'small.onnx'
    meta = training.export(result, data, geom, path, cfg)
    return result, path, meta


def test_onnxruntime_matches_torch_for_shipped_model(grid):
    _, lengths = grid
    torch_net = training.load_onnx_result(DEFAULT_MODEL)
    np.testing.assert_allclose(OnnxForwardKinematics()(lengths), torch_net.predict(lengths),
                               rtol=0, atol=1e-12)


def test_metadata_of_another_model_is_refused(tmp_path, small_model):
    import shutil

    path = tmp_path / 'm.onnx'
    shutil.copy(DEFAULT_MODEL, path)
    shutil.copy(small_model[1].with_suffix('.json'), path.with_suffix('.json'))
    with pytest.raises(ModelError, match='does not match its metadata'):
        OnnxForwardKinematics(path)


# ------------------------------------------------------------------------ training

def test_normal_equations_match_full_jacobian():
    for kind in training.TYPES:
        arch = training.Architecture(kind, 5)
        gen = torch.Generator().manual_seed(0)
        p = torch.randn(arch.n_params, generator=gen, dtype=torch.float64)
        x = torch.randn(40, 2, generator=gen, dtype=torch.float64)
        t = torch.randn(40, 2, generator=gen, dtype=torch.float64)
        jac = arch.jacobian(p, x)
        auto = torch.func.jacrev(lambda q: arch.forward(q, x).reshape(-1))(p)
        torch.testing.assert_close(jac, auto, rtol=1e-12, atol=1e-12)
        jj, je, r = arch.normal_equations(p, x, t)
        res = (arch.forward(p, x) - t).reshape(-1)
        torch.testing.assert_close(jj, jac.T @ jac, rtol=1e-10, atol=1e-10)
        torch.testing.assert_close(je, jac.T @ res, rtol=1e-10, atol=1e-10)


def test_quick_training_lowers_mse_and_exports(small_model, geom):
    result, path, meta = small_model
    hist = result.history
    assert hist[-1][1] < 0.1 * hist[0][1]  # training MSE fell by an order of magnitude
    assert all(b[1] <= a[1] for a, b in zip(hist, hist[1:]))  # LM never accepts a worse step
    assert meta['training']['epochs'] == result.epochs and geom.matches(meta['geometry'])
    fk = OnnxForwardKinematics(path, geometry=geom)
    poses = workspace_grid(geom, np.radians(5.0))
    lengths = inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    np.testing.assert_allclose(fk(lengths), result.predict(lengths), rtol=0, atol=1e-12)
    np.testing.assert_allclose(NumpyNetwork(path)(lengths), fk(lengths), rtol=0, atol=1e-12)
    assert json.loads(path.with_suffix('.json').read_text())['mse']['train'] == result.perf['train']


def test_training_is_reproducible(small_model, geom):
    result = small_model[0]
    data = training.make_dataset(geom, seed=3, step_deg=5.0)
    again = training.train(data, 'cascade', 6, 'zscore', seed=3,
                           config=training.LMConfig(epochs=15, show=0), log=None)
    torch.testing.assert_close(again.params, result.params, rtol=0, atol=0)


def test_split_is_seeded_60_20_20(geom):
    a, b = training.make_dataset(geom, 7), training.make_dataset(geom, 7)
    assert len(a.poses) == 12831
    assert (len(a.train), len(a.val), len(a.test)) == (7699, 2566, 2566)
    np.testing.assert_array_equal(a.train, b.train)
    assert len(np.unique(np.concatenate([a.train, a.val, a.test]))) == 12831
    assert not np.array_equal(a.train, training.make_dataset(geom, 8).train)


@pytest.mark.parametrize('method', training.PREPROCESS)
def test_preprocessing_round_trip(method):
    data = np.random.default_rng(1).normal(3.0, 2.0, (100, 2))
    s = training.Scaling.fit(method, data)
    np.testing.assert_allclose(s.invert(s.apply(data)), data, rtol=0, atol=1e-12)
    xn = s.apply(data)
    if method == 'zscore':
        np.testing.assert_allclose(xn.mean(0), 0, atol=1e-12)
        np.testing.assert_allclose(xn.std(0, ddof=1), 1, atol=1e-12)
    elif method == 'mapminmax':
        np.testing.assert_allclose([xn.min(0), xn.max(0)], [[-1, -1], [1, 1]], atol=1e-12)


def test_train_cli_retrains_for_a_new_geometry(tmp_path, geom):
    import yaml

    d = geom.to_dict()
    d['rest_length'] = d['rest_length'] + 0.002
    yml = tmp_path / 'geometry.yaml'
    yml.write_text(yaml.safe_dump(d))
    out = tmp_path / 'retrained.onnx'
    rc = training.main(['--geometry', str(yml), '--hidden', '4', '--epochs', '5',
                        '--step-deg', '10', '--quiet', '--out', str(out)])
    assert rc == 0
    new = Geometry.from_yaml(yml)
    assert OnnxForwardKinematics(out, geometry=new).metadata['architecture']['hidden'] == 4
    with pytest.raises(ModelError, match='different geometry'):
        OnnxForwardKinematics(out, geometry=geom)


# ------------------------------------------------------- fk_node refuses a poor model

@pytest.fixture(scope='module')
def four_neurons(tmp_path_factory, geom):
    """train_network --hidden 4: its own metadata records a worst error of degrees."""
    out = tmp_path_factory.mktemp('poor') / 'four.onnx'
    assert training.main(['--hidden', '4', '--epochs', '20', '--quiet', '--out', str(out)]) == 0
    return out


def test_a_four_neuron_model_records_its_own_large_error(four_neurons):
    meta = network.load_metadata(four_neurons)
    assert meta['architecture']['hidden'] == 4
    assert meta['accuracy_grid']['max_abs_error_deg'] > 1.0


def test_the_self_test_refuses_a_four_neuron_model(four_neurons, geom):
    net = OnnxForwardKinematics(four_neurons, geometry=geom)
    with pytest.raises(ModelError, match='self-test.*worst error.*above self_test_max_error_rad') as info:
        FkSolver(geom, net, defaults(fk_params()))
    assert str(four_neurons) in str(info.value) and '\n' not in str(info.value)


def test_fk_node_refuses_to_start_with_a_four_neuron_model(four_neurons):
    proc = subprocess.run([sys.executable, '-m', 'elbow_fk.fk_node', '--ros-args', '-p',
                           f'model_path:={four_neurons}'], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith('fk_node: error: ') and 'self-test' in lines[0]
    assert 'self_test_max_error_rad' in lines[0] and 'Traceback' not in proc.stderr
