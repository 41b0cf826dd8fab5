"""Bad files and bad start-up values: the node must exit at start with ONE clear line on
stderr naming the file (or the argument) and the problem, a non-zero status, and no
traceback -- never start half-configured.

Each case runs the installed node executable directly (as ``ros2 run`` would), with its
ROS arguments, and waits for it to exit (bounded).
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess

import pytest
import yaml

from elbow_control.launcher import find_executable
from elbow_fk import network
from elbow_fk.kinematics import Geometry

NODES = {'fk_node': 'elbow_fk', 'controller_node': 'elbow_control',
         'plant_sim_node': 'elbow_plant_sim', 'reference_node': 'elbow_control'}
ROS_LOG = re.compile(r'^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] ')


def run_node(node: str, *ros_args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([find_executable(NODES[node], node), '--ros-args', *ros_args],
                          capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def assert_one_clear_line(proc: subprocess.CompletedProcess, node: str, *words: str):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode != 0, f'{node} started (status {proc.returncode}): {proc.stderr}'
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert len(lines) == 1, f'expected one line, got:\n{proc.stderr}'
    line = lines[0]
    assert line.startswith(f'{node}: error: ') and not ROS_LOG.match(line), line
    for word in words:
        assert word in line, f'{word!r} not in {line!r}'
    print(f'\n  [{proc.returncode}] {line}')


def geometry_dict() -> dict:
    return Geometry.from_yaml().to_dict()


def write_yaml(path, data) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


# ------------------------------------------------------------------------------------
# the FK model
# ------------------------------------------------------------------------------------

def test_missing_model(tmp_path):
    path = tmp_path / 'nowhere.onnx'
    assert_one_clear_line(run_node('fk_node', '-p', f'model_path:={path}'), 'fk_node',
                          str(path), 'not found')


def test_truncated_model(tmp_path):
    """The first 300 bytes of the shipped model, its metadata beside it."""
    path = tmp_path / 'truncated.onnx'
    path.write_bytes(network.DEFAULT_MODEL.read_bytes()[:300])
    shutil.copy(network.metadata_path(network.DEFAULT_MODEL), network.metadata_path(path))
    proc = run_node('fk_node', '-p', f'model_path:={path}')
    assert_one_clear_line(proc, 'fk_node', str(path))
    assert re.search(r'not a loadable ONNX model|does not match its metadata', proc.stderr)


def test_corrupt_model_with_matching_metadata(tmp_path):
    """Garbage whose sha256 the metadata claims: onnxruntime itself must refuse it."""
    path = tmp_path / 'corrupt.onnx'
    blob = bytes(range(256)) * 40
    path.write_bytes(blob)
    meta = json.loads(network.metadata_path(network.DEFAULT_MODEL).read_text())
    meta['model_sha256'] = hashlib.sha256(blob).hexdigest()
    network.metadata_path(path).write_text(json.dumps(meta))
    assert_one_clear_line(run_node('fk_node', '-p', f'model_path:={path}'), 'fk_node',
                          str(path), 'not a loadable ONNX model')


def test_model_without_metadata(tmp_path):
    path = tmp_path / 'lonely.onnx'
    shutil.copy(network.DEFAULT_MODEL, path)
    assert_one_clear_line(run_node('fk_node', '-p', f'model_path:={path}'), 'fk_node',
                          'lonely.json', 'metadata')


def test_model_trained_for_another_geometry(tmp_path):
    """A valid geometry with another rest length, and the shipped (default) model."""
    geometry = write_yaml(tmp_path / 'longer_rods.yaml',
                          dict(geometry_dict(), rest_length=geometry_dict()['rest_length'] - 0.005))
    assert_one_clear_line(run_node('fk_node', '-p', f'geometry_file:={geometry}'), 'fk_node',
                          'longer_rods.yaml', 'trained for another geometry')


# ------------------------------------------------------------------------------------
# the geometry
# ------------------------------------------------------------------------------------

BAD_GEOMETRIES = {
    # the Jacobian is singular inside the workspace: two poses share elongations
    'not_one_to_one.yaml': lambda d: dict(d, base_points=[[0.025, 0.040, -0.030],
                                                          [-0.025, 0.040, -0.030]]),
    # both rods through one base point on the axis: theta cannot be reached or told apart
    'unreachable.yaml': lambda d: dict(d, rest_length=0.0, base_points=[[0.0, 0.0, -0.08]] * 2),
}


@pytest.mark.parametrize('node', ['fk_node', 'controller_node', 'plant_sim_node'])
@pytest.mark.parametrize('name', sorted(BAD_GEOMETRIES))
def test_geometry_not_one_to_one_or_unreachable(tmp_path, node, name):
    path = write_yaml(tmp_path / name, BAD_GEOMETRIES[name](geometry_dict()))
    assert_one_clear_line(run_node(node, '-p', f'geometry_file:={path}'), node, name,
                          'not one-to-one')


def test_geometry_not_yaml(tmp_path):
    path = tmp_path / 'broken_geometry.yaml'
    path.write_text('platform_points: [[0, 0, 0]\nbase_points: :::\n')
    assert_one_clear_line(run_node('controller_node', '-p', f'geometry_file:={path}'),
                          'controller_node', 'broken_geometry.yaml', 'YAML')


# ------------------------------------------------------------------------------------
# parameter files and start-up values
# ------------------------------------------------------------------------------------

def test_plant_yaml_with_a_string_where_a_number_is(tmp_path):
    path = tmp_path / 'plant_typo.yaml'
    path.write_text("plant_sim_node:\n  ros__parameters:\n    supply_pressure_pa: '7 MPa'\n")
    assert_one_clear_line(run_node('plant_sim_node', '--params-file', str(path)), 'plant_sim_node',
                          str(path), 'supply_pressure_pa', 'floating-point', "'7 MPa'")


def test_plant_yaml_with_an_integer_where_a_float_is(tmp_path):
    """rclpy types parameters strictly: 1 is an integer, not the double 1.0."""
    path = tmp_path / 'plant_int.yaml'
    path.write_text('plant_sim_node:\n  ros__parameters:\n    bore_diameter_m: 1\n')
    assert_one_clear_line(run_node('plant_sim_node', '--params-file', str(path)), 'plant_sim_node',
                          str(path), 'bore_diameter_m', 'written with a dot')


def test_plant_yaml_that_is_not_yaml(tmp_path):
    path = tmp_path / 'plant_broken.yaml'
    path.write_text('plant_sim_node:\n  ros__parameters:\n    stroke_min_m: [-0.007, -0.007\n')
    assert_one_clear_line(run_node('plant_sim_node', '--params-file', str(path)), 'plant_sim_node',
                          str(path), 'not a valid YAML', 'line ')


def test_missing_params_file(tmp_path):
    path = tmp_path / 'no_such_params.yaml'
    assert_one_clear_line(run_node('plant_sim_node', '--params-file', str(path)), 'plant_sim_node',
                          str(path), 'cannot read')


def test_start_up_value_outside_its_range_names_the_argument():
    assert_one_clear_line(run_node('controller_node', '-p', 'kp:=-5.0'), 'controller_node',
                          '-p kp:=-5.0', 'outside its range')


def test_start_up_value_not_one_of_the_choices():
    assert_one_clear_line(run_node('controller_node', '-p', 'antiwindup:=clamp'), 'controller_node',
                          'antiwindup', "'clamp' is not one of")


# ------------------------------------------------------------------------------------
# references
# ------------------------------------------------------------------------------------

def test_malformed_reference_csv(tmp_path):
    path = tmp_path / 'waypoints_bad.csv'
    path.write_text('t_s,theta_rad,phi_rad\n0,0,0.5\n1,abc,0.6\n')
    assert_one_clear_line(run_node('reference_node', '-p', 'profile:=csv', '-p', f'csv_file:={path}'),
                          'reference_node', f'{path}:3', 'theta_rad', 'not a number')


def test_missing_reference_csv(tmp_path):
    path = tmp_path / 'nowhere.csv'
    assert_one_clear_line(run_node('reference_node', '-p', 'profile:=csv', '-p', f'csv_file:={path}'),
                          'reference_node', str(path))


def test_reference_profile_out_of_the_joint_range():
    """115 deg of flexion: inside the parameter's range (+-2 pi), outside the joint's (0..90)."""
    assert_one_clear_line(run_node('reference_node', '-p', 'profile:=constant',
                                   '-p', 'constant_phi_rad:=2.0'),
                          'reference_node', 'outside the joint range')
