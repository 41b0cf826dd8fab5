"""An independent answer to "how far is (l1, l2) from the reachable set?" for the tests:
membership by Newton in pose space (from the nearest pose of a 2-degree table), distance by
a k-d tree of the boundary's IK image sampled every 0.002 degrees. Nothing of
``elbow_fk.reachable`` is used."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from elbow_fk import kinematics as kin

DEG = math.pi / 180.0


class ReachOracle:
    def __init__(self, geom: kin.Geometry, widen_rad: float):
        self.geom = geom
        (t0, t1), (p0, p1) = geom.theta_limits, geom.phi_limits
        self.box = (t0 - widen_rad, t1 + widen_rad, p0 - widen_rad, p1 + widen_rad)
        t0, t1, p0, p1 = self.box
        step = 0.002 * DEG
        t, p = np.arange(t0, t1, step), np.arange(p0, p1, step)
        ring = np.concatenate([np.stack([t, np.full_like(t, p0)], -1),
                               np.stack([np.full_like(p, t1), p], -1),
                               np.stack([t[::-1] + step, np.full_like(t, p1)], -1),
                               np.stack([np.full_like(p, t0), p[::-1] + step], -1)])
        self.boundary = kin.inverse_kinematics(geom, ring[:, 0], ring[:, 1])
        self._tree = cKDTree(self.boundary)
        seeds = np.stack(np.meshgrid(np.linspace(t0, t1, 72), np.linspace(p0, p1, 47),
                                     indexing='ij'), -1).reshape(-1, 2)
        self._seeds = seeds
        self._seed_tree = cKDTree(kin.inverse_kinematics(geom, seeds[:, 0], seeds[:, 1]))

    def inside(self, lengths: np.ndarray) -> np.ndarray:
        """True where some pose of the (widened) box has exactly these lengths."""
        lengths = np.asarray(lengths, float).reshape(-1, 2)
        nearest = self._seed_tree.query(lengths)[1]
        result = kin.newton_solve(self.geom, lengths, self._seeds[nearest], max_iter=30)
        t0, t1, p0, p1 = self.box
        a = result.angles
        return ((result.residual < 1e-10) & (a[:, 0] >= t0 - 1e-9) & (a[:, 0] <= t1 + 1e-9)
                & (a[:, 1] >= p0 - 1e-9) & (a[:, 1] <= p1 + 1e-9))

    def distance_outside(self, lengths: np.ndarray) -> np.ndarray:
        """0 inside the set, else the Euclidean distance to it [m] (to ~1 um)."""
        lengths = np.asarray(lengths, float).reshape(-1, 2)
        d, _ = self._tree.query(lengths)
        return np.where(self.inside(lengths), 0.0, d)

    def distance_to_boundary(self, lengths: np.ndarray) -> np.ndarray:
        return self._tree.query(np.asarray(lengths, float).reshape(-1, 2))[0]
