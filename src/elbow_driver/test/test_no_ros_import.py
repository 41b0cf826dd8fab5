"""The guard is ROS-free: importing it (and using it) loads no rclpy."""

import subprocess
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]

CHECK = '''
import sys
from elbow_common.clock import FakeClock
from elbow_driver import command_guard
guard = command_guard.CommandGuard(0.001, {'command_timeout_s': 0.05, 'max_stamp_age_s': 0.1,
                                           'max_stamp_lead_s': 0.01}, FakeClock(), lambda: [])
guard.on_tick()
loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'elbow_msgs'))
print(command_guard.__file__)
assert not loaded, loaded
'''


def test_importing_the_command_guard_does_not_import_rclpy():
    proc = subprocess.run([sys.executable, '-c', CHECK], cwd=PACKAGE_ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith(str(PACKAGE_ROOT))  # this checkout, not another copy
