"""Neural forward kinematics: ONNX runtime wrapper, numpy cross-check, shipped models,
Levenberg-Marquardt training and export (elbow_fk.network, elbow_fk.training)."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from elbow_fk import network
from elbow_fk.kinematics import Geometry, inverse_kinematics, workspace_grid
from elbow_fk.network import (DEFAULT_MODEL, ModelError, NumpyNetwork, OnnxForwardKinematics,
                              load_metadata)

torch = pytest.importorskip('torch')
from elbow_fk import training  # noqa: E402  (needs torch)

torch.set_num_threads(1)
SHIPPED = [DEFAULT_MODEL] + ([network.ACCURATE_MODEL] if network.ACCURATE_MODEL.exists() else [])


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


# ------------------------------------------------------------------ shipped models

@pytest.mark.parametrize('model', SHIPPED, ids=lambda p: p.name)
def test_shipped_model_geometry_matches_default(model, geom):
    meta = load_metadata(model)
    assert geom.matches(meta['geometry'])
    OnnxForwardKinematics(model, geometry=geom)  # the guard accepts it


@pytest.mark.parametrize('model', SHIPPED, ids=lambda p: p.name)
def test_shipped_model_accuracy_on_grid(model, grid):
    poses, lengths = grid
    meta = load_metadata(model)
    err = np.degrees(np.abs(OnnxForwardKinematics(model)(lengths) - poses))
    recorded = meta['accuracy_grid']
    assert err.max() <= recorded['max_abs_error_deg'] + 1e-9
    assert err.mean() <= recorded['mean_abs_error_deg'] + 1e-9
    assert err.max() < 0.35  # the paper's worst case


def test_selected_network_is_table3(geom):
    meta = load_metadata(DEFAULT_MODEL)
    assert meta['architecture']['type'] == 'cascade'
    assert meta['architecture']['hidden'] == 30
    assert meta['preprocessing']['method'] == 'zscore'
    assert meta['training']['algorithm'].startswith('Levenberg-Marquardt')


def test_onnxruntime_matches_torch_for_shipped_model(grid):
    _, lengths = grid
    torch_net = training.load_onnx_result(DEFAULT_MODEL)
    np.testing.assert_allclose(OnnxForwardKinematics()(lengths), torch_net.predict(lengths),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize('model', SHIPPED, ids=lambda p: p.name)
def test_numpy_network_matches_onnxruntime(model, grid):
    _, lengths = grid
    ort_out = OnnxForwardKinematics(model)(lengths)
    np.testing.assert_allclose(NumpyNetwork(model)(lengths), ort_out, rtol=0, atol=1e-12)


def test_single_pose_path_matches_batch(grid):
    _, lengths = grid
    fk, nn = OnnxForwardKinematics(), NumpyNetwork()
    batch = fk(lengths[::97])
    single = np.array([fk(x) for x in lengths[::97]])
    assert fk(lengths[0]).shape == (2,) and nn(lengths[0]).shape == (2,)
    one = fk(lengths[5:6])  # (1, 2) also takes the single-pose path
    assert one.shape == (1, 2)
    np.testing.assert_allclose(one, fk(lengths[5:7])[:1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(single, batch, rtol=0, atol=1e-14)
    out = fk(lengths[0])
    out[:] = 99.0  # the caller owns the returned array
    assert not np.any(fk(lengths[0]) == 99.0)
    assert fk(np.empty((0, 2))).shape == (0, 2)
    with pytest.raises(ValueError):
        fk(np.zeros(3))


def test_runtime_does_not_import_torch():
    code = ('import sys, elbow_fk.network as n; n.OnnxForwardKinematics()([0.03, 0.03]); '
            'n.NumpyNetwork(); sys.exit(int("torch" in sys.modules or "rclpy" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], timeout=60).returncode == 0


# --------------------------------------------------------------- broken model files

def _copy_model(tmp_path, name='m.onnx'):
    dst = tmp_path / name
    shutil.copy(DEFAULT_MODEL, dst)
    shutil.copy(DEFAULT_MODEL.with_suffix('.json'), dst.with_suffix('.json'))
    return dst


@pytest.mark.parametrize('cls', [OnnxForwardKinematics, NumpyNetwork])
def test_missing_model_raises_model_error(tmp_path, cls):
    path = tmp_path / 'absent.onnx'
    with pytest.raises(ModelError, match='absent.onnx.*not found'):
        cls(path)


@pytest.mark.parametrize('cls', [OnnxForwardKinematics, NumpyNetwork])
@pytest.mark.parametrize('damage', ['truncated', 'garbage', 'empty'])
def test_corrupt_model_raises_model_error(tmp_path, cls, damage):
    path = _copy_model(tmp_path)
    blob = path.read_bytes()
    path.write_bytes({'truncated': blob[:len(blob) // 2], 'garbage': b'\x07not a model' * 50,
                      'empty': b''}[damage])
    with pytest.raises(ModelError) as info:
        cls(path)
    assert str(path) in str(info.value) and '\n' not in str(info.value)


def test_missing_or_corrupt_metadata_raises_model_error(tmp_path):
    path = _copy_model(tmp_path)
    meta = path.with_suffix('.json')
    meta.write_text('{"geometry": ')
    with pytest.raises(ModelError, match='m.json.*not valid JSON'):
        OnnxForwardKinematics(path)
    meta.unlink()
    with pytest.raises(ModelError, match='m.json.*not found'):
        load_metadata(path)


def test_metadata_of_another_model_is_refused(tmp_path, small_model):
    path = _copy_model(tmp_path)
    shutil.copy(small_model[1].with_suffix('.json'), path.with_suffix('.json'))
    with pytest.raises(ModelError, match='does not match its metadata'):
        OnnxForwardKinematics(path)


def test_wrong_contract_raises_model_error(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node('Identity', ['x'], ['y'])], 'g',
                              [helper.make_tensor_value_info('x', TensorProto.DOUBLE, ['N', 2])],
                              [helper.make_tensor_value_info('y', TensorProto.DOUBLE, ['N', 2])])
    path = _copy_model(tmp_path)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid('', 17)]), path)
    with pytest.raises(ModelError, match='wrong contract'):
        OnnxForwardKinematics(path)


def test_model_for_other_geometry_is_refused(geom):
    other = Geometry(geom.platform_points * 1.01, geom.base_points, geom.rest_length)
    with pytest.raises(ModelError, match='different geometry'):
        OnnxForwardKinematics(geometry=other)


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
