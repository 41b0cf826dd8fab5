"""The ROS-free core stays ROS-free: importing it (and using it) loads neither rclpy nor
torch, so tools, the offline loop and a driver author's scripts need neither."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize('module', ['elbow_fk.kinematics', 'elbow_fk.network', 'elbow_fk.fk_solver',
                                    'elbow_fk.reachable'])
def test_core_module_does_not_import_rclpy(module):
    code = (f'import sys, {module}; '
            'bad = [m for m in ("rclpy", "torch", "elbow_msgs") if m in sys.modules]; '
            'print(bad); sys.exit(1 if bad else 0)')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_solving_a_sample_does_not_import_rclpy():
    code = ('import sys\n'
            'from elbow_common.params import defaults\n'
            'from elbow_fk import kinematics, network\n'
            'from elbow_fk.fk_solver import FkSolver, fk_params\n'
            'geom = kinematics.Geometry.from_yaml()\n'
            'solver = FkSolver(geom, network.OnnxForwardKinematics(geometry=geom), defaults(fk_params()))\n'
            'assert solver.solve(0.03, 0.03)[2] is None\n'
            'sys.exit(1 if "rclpy" in sys.modules else 0)\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
