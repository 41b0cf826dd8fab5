"""Neural forward kinematics at run time (no torch): the ONNX runtime wrapper, the numpy
cross-check, the shipped models and their metadata, broken model files."""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from elbow_fk import network
from elbow_fk.kinematics import Geometry, inverse_kinematics, workspace_grid
from elbow_fk.network import (DEFAULT_MODEL, ModelError, NumpyNetwork, OnnxForwardKinematics,
                              load_metadata)

SHIPPED = [DEFAULT_MODEL] + ([network.ACCURATE_MODEL] if network.ACCURATE_MODEL.exists() else [])


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


@pytest.fixture(scope='module')
def grid(geom):
    poses = workspace_grid(geom)
    return poses, inverse_kinematics(geom, poses[:, 0], poses[:, 1])


# ------------------------------------------------------------------ shipped models

def test_both_models_are_shipped():
    assert DEFAULT_MODEL.exists() and network.ACCURATE_MODEL.exists()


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


def test_selected_network_is_table3():
    meta = load_metadata(DEFAULT_MODEL)
    assert meta['architecture']['type'] == 'cascade'
    assert meta['architecture']['hidden'] == 30
    assert meta['preprocessing']['method'] == 'zscore'
    assert meta['training']['algorithm'].startswith('Levenberg-Marquardt')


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


@pytest.mark.parametrize('cls', [OnnxForwardKinematics, NumpyNetwork])
def test_pose_is_the_single_pose_call_in_plain_floats(grid, cls):
    _, lengths = grid
    net = cls()
    for l1, l2 in lengths[::211].tolist():
        theta, phi = net.pose(l1, l2)
        assert type(theta) is float and type(phi) is float
        np.testing.assert_array_equal([theta, phi], net(np.array([l1, l2])))


def test_runtime_does_not_import_torch():
    code = ('import sys, elbow_fk.network as n; n.OnnxForwardKinematics()([0.03, 0.03]); '
            'n.NumpyNetwork(); sys.exit(int("torch" in sys.modules or "rclpy" in sys.modules))')
    assert subprocess.run([sys.executable, '-c', code], timeout=120).returncode == 0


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


def test_metadata_of_another_model_is_refused(tmp_path):
    path = _copy_model(tmp_path)
    shutil.copy(network.ACCURATE_MODEL.with_suffix('.json'), path.with_suffix('.json'))
    for cls in (OnnxForwardKinematics, NumpyNetwork):
        with pytest.raises(ModelError, match='does not match its metadata'):
            cls(path)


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
    for cls in (OnnxForwardKinematics, NumpyNetwork):
        with pytest.raises(ModelError, match='different geometry'):
            cls(geometry=other)
