"""The paper's control block (Fig. 4b) without ROS: poses -> elongation errors -> two PIDs.

Shared by controller_node and the offline closed loop, so the graph and the
harness run exactly the same law.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from elbow_control.pid import Pid, PidGains, PidOutput
from elbow_fk import kinematics


class ControlOutput(NamedTuple):
    duty: tuple[float, float]  # valve duty cycles, [-1, 1]
    reference_length: np.ndarray  # l_i* [m]
    measured_length: np.ndarray  # l_i [m]
    error: np.ndarray  # errorl_i = l_i - l_i* (Eq. 5) [m]
    pid: tuple[PidOutput, PidOutput]


class ElbowController:
    """One PID per piston on the elongation error.

    The PIDs act on the tracking error l_i* - l_i (= -errorl_i, so positive gains
    extend a piston that is too short) with the derivative on the measured
    elongation, so a reference step causes no derivative kick.
    """

    def __init__(self, geometry: kinematics.Geometry, gains: PidGains):
        self.geometry = geometry
        self.pids = (Pid(gains), Pid(gains))
        self._poses = np.zeros((2, 2))

    def reset(self):
        for pid in self.pids:
            pid.reset()

    def set_gains(self, gains: PidGains):
        for pid in self.pids:
            pid.set_gains(gains)

    def update(self, reference, measured, dt: float) -> ControlOutput:
        poses = self._poses
        poses[0] = reference
        poses[1] = measured
        lengths = kinematics.inverse_kinematics(self.geometry, poses[:, 0], poses[:, 1])
        reference_length, measured_length = lengths[0], lengths[1]
        error = measured_length - reference_length
        outs = (self.pids[0].update(-error[0], dt, measurement=measured_length[0]),
                self.pids[1].update(-error[1], dt, measurement=measured_length[1]))
        return ControlOutput((float(outs[0].u), float(outs[1].u)), reference_length,
                             measured_length, error, outs)
