"""The workspace builds and installs the ROS layout, and every package declares what it uses.
(elbow_msgs over Fast DDS between processes: elbow_tools/test/test_messages.py.)"""

import ast
import re
import xml.etree.ElementTree as ET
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
    'elbow_fk_training': ['train_network', 'network_study', 'network_table3', 'fk_benchmark',
                          'fk_decisions'],
    'elbow_control': ['reference_node', 'controller_node'],
    'elbow_plant_sim': ['plant_sim_node'],
    'elbow_bringup': ['elbow_container'],
    'elbow_tools': ['elbow', 'elbow_conformance'],
    'elbow_eval': ['offline_loop'],
    'elbow_description': ['elbow_visualizer', 'elbow_urdf'],
}
PACKAGES = ['elbow_msgs', 'elbow_common', 'elbow_fk', 'elbow_fk_training', 'elbow_control',
            'elbow_driver', 'elbow_plant_sim', 'elbow_description', 'elbow_bringup', 'elbow_eval',
            'elbow_tools', 'elbow_integration_tests']


def test_setup_is_a_no_op_when_nothing_changed():
    result = subprocess.run(['make', '-C', str(ROOT), '-q', 'setup'], capture_output=True, text=True,
                            env={**os.environ, 'ROS_DISTRO': 'jazzy' if SUFFIX else 'kilted'})
    assert result.returncode == 0, 'make setup would rebuild something: ' + result.stdout


@pytest.mark.parametrize('package', PACKAGES)
def test_package_installs_the_ros_layout(package):
    share = INSTALL / package / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / package).is_file()
    assert (share / package / 'package.xml').is_file()
    for exe in EXECUTABLES.get(package, []):  # what `ros2 run <package> <exe>` finds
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


# --------------------------------------------------------------------------------------
# package.xml declares every module a package imports, under a key rosdep resolves
# --------------------------------------------------------------------------------------

#: rosdep keys of third-party Python modules (rosdistro rosdep/python.yaml)
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'scipy': 'python3-scipy',
               'matplotlib': 'python3-matplotlib', 'hypothesis': 'python3-hypothesis',
               'pytest': 'python3-pytest', 'sympy': 'python3-sympy', 'torch': 'python3-torch',
               'onnxruntime': 'python3-onnxruntime-pip', 'psutil': 'python3-psutil'}
#: modules with no rosdep key: requirements.txt pins them, package.xml says so in a comment
NO_ROSDEP_KEY = {'onnx', 'mcap'}
#: ROS Python packages whose module name is not their package name
ROS_MODULES = {'launch_testing_ros': 'launch_testing_ros'}
BUILD_ONLY = {'setuptools', '__future__'}


def _package_dirs():
    for xml in sorted([*ROOT.glob('src/*/package.xml'), ROOT / 'tests' / 'package.xml']):
        yield ET.parse(xml).getroot().findtext('name'), xml.parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def _key(module: str) -> str | None:
    if module in ROSDEP_KEYS:
        return ROSDEP_KEYS[module]
    if module in NO_ROSDEP_KEY:
        return None
    return ROS_MODULES.get(module, module)  # a ROS package: its module is its name


@pytest.mark.parametrize('package, where', list(_package_dirs()))
def test_package_xml_declares_every_import(package, where):
    root = ET.parse(where / 'package.xml').getroot()
    runtime = {e.text for e in root if e.tag in ('depend', 'exec_depend')}
    testing = runtime | {e.text for e in root if e.tag == 'test_depend'}
    local = {p.stem for p in where.rglob('*.py')} | {p.parent.name for p in where.rglob('__init__.py')}
    missing = []
    for path in sorted(where.rglob('*.py')):
        if '__pycache__' in path.parts or path.name == 'setup.py':
            continue
        is_test = 'test' in path.relative_to(where).parts[0] or package == 'elbow_integration_tests'
        for module in sorted(_imports(path)):
            if module in sys.stdlib_module_names or module in BUILD_ONLY or module == package:
                continue
            if module in local and not module.startswith('elbow'):
                continue  # a helper next to the tests
            key = _key(module)
            if key is None:
                assert module in (ROOT / 'requirements.txt').read_text(), module
                continue
            if key not in (testing if is_test else runtime):
                missing.append(f'{path.relative_to(ROOT)} imports {module}: '
                               f'<{"test_depend" if is_test else "exec_depend"}>{key}</...>')
    assert not missing, '\n'.join(missing)


def test_the_declared_keys_are_ones_rosdep_knows():
    # the third-party keys in use, each checked by hand against rosdistro's python.yaml
    # (python3-pytorch-pip is end-of-life there; onnx and mcap have no key at all)
    for package, where in _package_dirs():
        keys = {e.text for e in ET.parse(where / 'package.xml').getroot() if e.tag.endswith('depend')}
        third_party = {k for k in keys if re.match(r'python3-', k)}
        assert third_party <= set(ROSDEP_KEYS.values()), (package, third_party - set(ROSDEP_KEYS.values()))


@pytest.mark.parametrize('package, where', list(_package_dirs()))
def test_no_package_depends_on_one_above_it(package, where):
    """DESIGN.md's order: a package's run-time elbow_* dependencies come before it (a test may
    check against a package above, e.g. the supervisor against the driver's guard). With
    test_package_xml_declares_every_import this holds for every import, so the controller
    installs on the real arm without the simulator, even for its tests."""
    root = ET.parse(where / 'package.xml').getroot()
    runtime = {e.text for e in root if e.tag in ('depend', 'exec_depend', 'build_depend')}
    mine = PACKAGES.index(package)
    above = sorted(d for d in runtime if d in PACKAGES and PACKAGES.index(d) >= mine)
    assert not above, f'{package} depends on {above}, listed after it'
    if package == 'elbow_control':
        assert 'elbow_plant_sim' not in {e.text for e in root}
