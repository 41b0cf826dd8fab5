"""The forward kinematics fk_node runs on each piston-length sample, without ROS:
admission of the lengths, the network, exact refinement, and the checks on the answer.

``FkSolver.solve(l1, l2)`` returns the pose (theta, phi) [rad] it can vouch for, or the
reason it refuses the sample. fk_node publishes the pose or counts the reason; it never
publishes a NaN or an angle outside the joint ranges.
"""

from __future__ import annotations

import math

import numpy as np

from elbow_common.params import Param
from elbow_fk import kinematics


def fk_params() -> list[Param]:
    """fk_node's parameters (besides stamps, QoS and diagnostics)."""
    return [
        Param('model_path', '', 'ONNX forward-kinematics network; empty = the shipped one '
              '(models/fk_cascade30_zscore.onnx, the paper\'s Table 3 network)', read_only=True),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one; the model '
              'must have been trained for it', read_only=True),
        Param('refinement_steps', 1, 'exact Newton steps applied to the network answer: 0 = the '
              'paper (the network alone, worst case 0.23 deg on the 1-degree grid), 1 = 0.002 deg '
              'for ~4 us more', (0, 3)),
        Param('workspace_tolerance_m', 0.0005, 'lengths further than this outside the workspace '
              'range are rejected [m]; safety limit', (0.0, 0.01), tighten_only=True),
        Param('angle_tolerance_rad', 0.0087, 'answers further than this outside the joint ranges '
              'are rejected [rad] (0.5 deg); safety limit', (0.0, 0.1), tighten_only=True),
        Param('onnx_threads', 1, 'onnxruntime intra-op threads (1 = no thread pool, lowest '
              'latency)', (1, 8), read_only=True),
    ]


class FkSolver:
    """One pose per sample from ``network`` (a callable (2,) lengths -> (2,) angles),
    refined by ``params['refinement_steps']`` exact Newton steps on ``geometry``."""

    def __init__(self, geometry: kinematics.Geometry, network, params: dict):
        self.geometry = geometry
        self.network = network
        self.params = params  # read on every sample: run-time changes apply at once
        reach = kinematics.check_workspace(geometry)
        # the hot path compares plain floats (numpy on two scalars costs microseconds)
        (self._lmin1, self._lmin2), (self._lmax1, self._lmax2) = (
            [float(v) for v in reach['length_min']], [float(v) for v in reach['length_max']])
        (self._th_lo, self._th_hi), (self._ph_lo, self._ph_hi) = (geometry.theta_limits,
                                                                  geometry.phi_limits)
        self._input = np.zeros(2)  # one pose, shape (2,): the network's bound-buffer path

    def solve(self, l1: float, l2: float) -> tuple[float, float, str | None]:
        """(theta, phi, None), or (nan, nan, reason) with reason one of non_finite,
        outside_workspace, unreachable_answer."""
        if not (math.isfinite(l1) and math.isfinite(l2)):
            return math.nan, math.nan, 'non_finite'
        params = self.params
        tol = params['workspace_tolerance_m']
        if (l1 < self._lmin1 - tol or l2 < self._lmin2 - tol
                or l1 > self._lmax1 + tol or l2 > self._lmax2 + tol):
            return math.nan, math.nan, 'outside_workspace'
        lengths = self._input
        lengths[0], lengths[1] = l1, l2
        angles = self.network(lengths)
        for _ in range(params['refinement_steps']):  # one pose: newton_step's scalar path
            angles = kinematics.newton_step(self.geometry, lengths, angles)
        theta, phi = float(angles[0]), float(angles[1])
        tol = params['angle_tolerance_rad']
        if not (math.isfinite(theta) and math.isfinite(phi)
                and self._th_lo - tol <= theta <= self._th_hi + tol
                and self._ph_lo - tol <= phi <= self._ph_hi + tol):
            return math.nan, math.nan, 'unreachable_answer'
        return theta, phi, None
