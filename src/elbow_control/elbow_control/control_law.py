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

    def reset(self):
        for pid in self.pids:
            pid.reset()

    def set_gains(self, gains: PidGains):
        for pid in self.pids:
            pid.set_gains(gains)

    def update(self, reference, measured, dt: float) -> ControlOutput:
        # Two single poses: the inverse kinematics in plain floats (kinematics' scalar form
        # of the same Eq. 1-3), several times cheaper than numpy on a (2, 2) array.
        geom = self.geometry
        r1, r2 = kinematics._ik_scalar(geom, float(reference[0]), float(reference[1]))
        m1, m2 = kinematics._ik_scalar(geom, float(measured[0]), float(measured[1]))
        e1, e2 = m1 - r1, m2 - r2
        outs = (self.pids[0].update(-e1, dt, measurement=m1),
                self.pids[1].update(-e2, dt, measurement=m2))
        return ControlOutput((float(outs[0].u), float(outs[1].u)), np.array((r1, r2)),
                             np.array((m1, m2)), np.array((e1, e2)), outs)
