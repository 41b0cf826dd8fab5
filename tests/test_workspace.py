"""The workspace builds, installs the ROS layout, and carries elbow_msgs over Fast DDS."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUFFIX = os.environ.get('ELBOW_DISTRO_SUFFIX', '')
INSTALL = ROOT / f'install{SUFFIX}'
FIXTURES = Path(__file__).resolve().parent / 'fixtures'
EXECUTABLES = {
    'elbow_fk': ['fk_node'],
    'elbow_fk_training': ['train_network', 'network_study', 'fk_benchmark'],
    'elbow_control': ['reference_node', 'controller_node'],
    'elbow_plant_sim': ['plant_sim_node'],
    'elbow_bringup': ['elbow_container'],
    'elbow_tools': ['elbow', 'elbow_conformance'],
    'elbow_eval': ['offline_loop'],
}
PACKAGES = ['elbow_msgs', 'elbow_common', 'elbow_fk', 'elbow_fk_training', 'elbow_control',
            'elbow_driver', 'elbow_plant_sim', 'elbow_bringup', 'elbow_eval', 'elbow_tools']


def test_setup_is_a_no_op_when_nothing_changed():
    result = subprocess.run(['make', '-C', str(ROOT), '-q', 'setup'], capture_output=True, text=True,
                            env={**os.environ, 'ROS_DISTRO': 'jazzy' if SUFFIX else 'kilted'})
    assert result.returncode == 0, 'make setup would rebuild something: ' + result.stdout


@pytest.mark.parametrize('package', PACKAGES)
def test_package_installs_the_ros_layout(package):
    share = INSTALL / package / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / package).is_file()
    assert (share / package / 'package.xml').is_file()
    for exe in EXECUTABLES.get(package, []):
        path = INSTALL / package / 'lib' / package / exe
        assert path.is_file() and os.access(path, os.X_OK), path


def test_data_is_installed_under_share():
    assert (INSTALL / 'elbow_fk/share/elbow_fk/config/geometry.yaml').is_file()
    assert list((INSTALL / 'elbow_fk/share/elbow_fk/models').glob('*.onnx'))
    assert (INSTALL / 'elbow_bringup/share/elbow_bringup/launch/elbow.launch.py').is_file()
    for deployment in ('', '_container', '_single_process'):
        assert (INSTALL / f'elbow_bringup/share/elbow_bringup/config/realtime{deployment}.yaml').is_file()
    assert (INSTALL / 'elbow_common/share/elbow_common/config/fastdds_profile.xml').is_file()


def test_interfaces_carry_units_in_their_comments():
    for name in ('PistonLengths', 'ElbowAngles', 'DutyCycles', 'ControllerState'):
        text = (INSTALL / f'elbow_msgs/share/elbow_msgs/msg/{name}.msg').read_text()
        assert 'std_msgs/Header header' in text
        assert any(unit in text for unit in ('[m]', '[rad]', '[-1, 1]')), name


@pytest.mark.parametrize('type_name', ['PistonLengths', 'ElbowAngles', 'DutyCycles', 'ControllerState'])
def test_message_round_trips_between_two_processes(type_name):
    script = str(FIXTURES / 'roundtrip.py')
    sub = subprocess.Popen([sys.executable, script, 'sub', type_name], stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, script, 'pub', type_name], stdout=subprocess.PIPE, text=True)
    try:
        sent = json.loads(pub.stdout.readline())
        received_line = sub.stdout.readline()
        assert sub.wait(timeout=40) == 0, received_line
        assert pub.wait(timeout=40) == 0
    finally:
        for proc in (pub, sub):
            if proc.poll() is None:
                proc.kill()
    received = json.loads(received_line)
    assert received == sent
    assert received['header']['frame_id'] and received['header']['stamp']['sec'] != 0
