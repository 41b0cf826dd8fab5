"""The plant model is ROS-free (the offline loop and the studies run it without ROS), and
so is the driver's command guard it runs behind: importing both loads no rclpy."""

import subprocess
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]

CHECK = '''
import sys
import elbow_driver.command_guard
from elbow_plant_sim import hydraulics
plant = hydraulics.HydraulicPlant(hydraulics.PlantParams.defaults())
plant.step((0.5, -0.5), 0.01)
loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'elbow_msgs'))
print(hydraulics.__file__)
assert not loaded, loaded
'''


def test_importing_the_plant_and_the_guard_does_not_import_rclpy():
    proc = subprocess.run([sys.executable, '-c', CHECK], cwd=PACKAGE_ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().startswith(str(PACKAGE_ROOT))  # this checkout, not another copy
