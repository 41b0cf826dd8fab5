"""elbow_msgs over Fast DDS between two processes: every field of every interface arrives
as it was sent (fixtures/roundtrip.py is each end)."""

import json
import subprocess
import sys

import pytest

from process_helpers import FIXTURES

pytestmark = pytest.mark.graph  # real node processes over DDS


@pytest.mark.parametrize('type_name', ['PistonLengths', 'ElbowAngles', 'DutyCycles', 'ControllerState'])
def test_message_round_trips_between_two_processes(type_name):
    script = str(FIXTURES / 'roundtrip.py')
    sub = subprocess.Popen([sys.executable, script, 'sub', type_name], stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, script, 'pub', type_name], stdout=subprocess.PIPE, text=True)
    try:
        sent = json.loads(pub.stdout.readline())
        received_line = sub.stdout.readline()
        assert sub.wait(timeout=120) == 0, received_line
        assert pub.wait(timeout=120) == 0
    finally:
        for proc in (pub, sub):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    received = json.loads(received_line)
    assert received == sent
    assert received['header']['frame_id'] and received['header']['stamp']['sec'] != 0
