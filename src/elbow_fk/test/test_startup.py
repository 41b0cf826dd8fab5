"""fk_node refuses to start on a bad file or a model it cannot vouch for: ONE clear line on
stderr naming the file and the problem, status 2, no traceback -- never half-configured.
Each case runs the node as ``ros2 run`` would (its module's main, in a new process) and
waits for it to exit."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys

import pytest
import yaml

from elbow_fk import network
from elbow_fk.kinematics import Geometry

from model_files import write_model

ROS_LOG = re.compile(r'^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] ')


def run_fk_node(*ros_args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'elbow_fk.fk_node', '--ros-args', *ros_args],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def assert_one_clear_line(proc: subprocess.CompletedProcess, *words: str):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, f'fk_node: status {proc.returncode}: {proc.stderr}'
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert len(lines) == 1, f'expected one line, got:\n{proc.stderr}'
    line = lines[0]
    assert line.startswith('fk_node: error: ') and not ROS_LOG.match(line), line
    for word in words:
        assert word in line, f'{word!r} not in {line!r}'


def write_yaml(path, data) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


# ---------------------------------------------------------------------- the model file

def test_missing_model(tmp_path):
    path = tmp_path / 'nowhere.onnx'
    assert_one_clear_line(run_fk_node('-p', f'model_path:={path}'), str(path), 'not found')


def test_truncated_model(tmp_path):
    """The first 300 bytes of the shipped model, its metadata beside it."""
    path = tmp_path / 'truncated.onnx'
    path.write_bytes(network.DEFAULT_MODEL.read_bytes()[:300])
    shutil.copy(network.metadata_path(network.DEFAULT_MODEL), network.metadata_path(path))
    proc = run_fk_node('-p', f'model_path:={path}')
    assert_one_clear_line(proc, str(path))
    assert re.search(r'not a loadable ONNX model|does not match its metadata', proc.stderr)


def test_corrupt_model_with_matching_metadata(tmp_path):
    """Garbage whose sha256 the metadata claims: onnxruntime itself must refuse it."""
    path = tmp_path / 'corrupt.onnx'
    blob = bytes(range(256)) * 40
    path.write_bytes(blob)
    meta = json.loads(network.metadata_path(network.DEFAULT_MODEL).read_text())
    meta['model_sha256'] = hashlib.sha256(blob).hexdigest()
    network.metadata_path(path).write_text(json.dumps(meta))
    assert_one_clear_line(run_fk_node('-p', f'model_path:={path}'), str(path), 'not a loadable ONNX model')


def test_model_without_metadata(tmp_path):
    path = tmp_path / 'lonely.onnx'
    shutil.copy(network.DEFAULT_MODEL, path)
    assert_one_clear_line(run_fk_node('-p', f'model_path:={path}'), 'lonely.json', 'metadata')


def test_model_trained_for_another_geometry(tmp_path):
    """A valid geometry with another rest length, and the shipped (default) model."""
    base = Geometry.from_yaml().to_dict()
    geometry = write_yaml(tmp_path / 'longer_rods.yaml', dict(base, rest_length=base['rest_length'] - 0.005))
    assert_one_clear_line(run_fk_node('-p', f'geometry_file:={geometry}'), 'longer_rods.yaml',
                          'trained for a different geometry')


# ------------------------------------------------------- models the self-test refuses

@pytest.mark.parametrize('kind, words', [
    ('nan', ('self-test', 'non-finite pose')),
    ('four_neurons', ('self-test', 'worst error is', 'above self_test_max_error_rad 0.0044')),
    ('lying_metadata', ('self-test', 'metadata claims a worst error of 0.0100 deg', 'measured 0.2290 deg')),
])
def test_a_model_failing_the_self_test(tmp_path, kind, words):
    path = write_model(tmp_path, kind)
    assert_one_clear_line(run_fk_node('-p', f'model_path:={path}'), str(path), *words)


def test_refinement_steps_0_with_the_default_ik_tolerance():
    assert_one_clear_line(run_fk_node('-p', 'refinement_steps:=0'), 'self-test',
                          'refinement_steps 0 and ik_tolerance_m 2e-05', 'refuses')


# ---------------------------------------------------------------------- the geometry

BAD_GEOMETRIES = {
    # the Jacobian is singular inside the workspace: two poses share elongations
    'not_one_to_one.yaml': lambda d: dict(d, base_points=[[0.025, 0.040, -0.030],
                                                          [-0.025, 0.040, -0.030]]),
    # both rods through one base point on the axis: theta cannot be reached or told apart
    'unreachable.yaml': lambda d: dict(d, rest_length=0.0, base_points=[[0.0, 0.0, -0.08]] * 2),
}


@pytest.mark.parametrize('name', sorted(BAD_GEOMETRIES))
def test_geometry_not_one_to_one_or_unreachable(tmp_path, name):
    path = write_yaml(tmp_path / name, BAD_GEOMETRIES[name](Geometry.from_yaml().to_dict()))
    assert_one_clear_line(run_fk_node('-p', f'geometry_file:={path}'), name, 'not one-to-one')


def test_geometry_not_yaml(tmp_path):
    path = tmp_path / 'broken_geometry.yaml'
    path.write_text('platform_points: [[0, 0, 0]\nbase_points: :::\n')
    assert_one_clear_line(run_fk_node('-p', f'geometry_file:={path}'), 'broken_geometry.yaml', 'YAML')


# ------------------------------------------------------------------- parameter values

def test_a_tolerance_outside_its_range():
    assert_one_clear_line(run_fk_node('-p', 'ik_tolerance_m:=0.01'), 'ik_tolerance_m', 'outside its range')


def test_the_old_box_tolerance_is_gone():
    assert_one_clear_line(run_fk_node('-p', 'workspace_tolerance_m:=0.0005'), 'workspace_tolerance_m')
