"""DDS security (SROS2) on this stack: what it does today, pinned by a test.

The goal (docs/safety.md, "Security") is a graph where only controller_node's enclave
may publish duty_cycles and an unauthenticated participant cannot even join. The
Fast DDS of the ROS wheels (ros-fastdds 3.2.3) is built without its security plugins
(no PKI-DH / AES-GCM-GMAC / Access-Permissions code in libfastdds.so), so a node asked
to run secured cannot start. This test pins the property that matters meanwhile:
asked to enforce security, a node fails closed -- it never runs unsecured -- with an
error saying why. If a future wheel brings the plugins, the node starts and this test
tells you to replace it with the real one (an unauthenticated node cannot command).
"""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from elbow_tools.launcher import find_executable

MAKE_KEYSTORE = Path(__file__).resolve().parent / 'fixtures' / 'make_keystore.sh'


@pytest.fixture(scope='module')
def keystore(tmp_path_factory):
    if shutil.which('openssl') is None:
        pytest.skip('openssl not installed')
    path = tmp_path_factory.mktemp('keystore')
    subprocess.run(['bash', str(MAKE_KEYSTORE), str(path), '/elbow/plant_sim_node'], check=True,
                   capture_output=True, timeout=60)
    enclave = path / 'enclaves' / 'elbow' / 'plant_sim_node'
    for name in ('cert.pem', 'key.pem', 'identity_ca.cert.pem', 'permissions_ca.cert.pem',
                 'governance.p7s', 'permissions.p7s'):
        assert (enclave / name).is_file(), name
    # the signed documents verify against the CA, as the DDS security plugins would check them
    for doc in ('governance.p7s', 'permissions.p7s'):
        subprocess.run(['openssl', 'smime', '-verify', '-in', str(enclave / doc), '-CAfile',
                        str(path / 'public' / 'permissions_ca.cert.pem'), '-out', os.devnull],
                       check=True, capture_output=True, timeout=30)
    return path


def _start_secured(keystore, enclave: str, timeout: float = 20.0):
    env = dict(os.environ, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
               ROS_SECURITY_KEYSTORE=str(keystore))
    argv = [find_executable('elbow_plant_sim', 'plant_sim_node'), '--ros-args', '--enclave', enclave]
    try:
        return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:  # it started: security works on this stack
        pytest.fail('plant_sim_node ran with ROS_SECURITY_ENABLE=true: the DDS security plugins '
                    'are present now. Replace this test with the real one: an unauthenticated '
                    f'node cannot command the valves (docs/safety.md). Output: {exc.stdout!r}')


def test_enforced_security_fails_closed_without_the_plugins(keystore):
    done = _start_secured(keystore, '/elbow/plant_sim_node')
    assert done.returncode != 0
    assert "This Fast DDS version doesn't have the security libraries" in done.stderr, done.stderr[-2000:]
    assert 'valves closed' not in done.stdout + done.stderr  # the node never came up


def test_enforced_security_without_an_enclave_refuses_to_start(keystore):
    done = _start_secured(keystore, '/elbow/nobody')
    assert done.returncode != 0
    assert "/elbow/nobody' does not exist" in done.stderr, done.stderr[-2000:]
