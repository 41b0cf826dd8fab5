"""Kinematics of the elbow's 2-DOF parallel mechanism (paper Eq. 1-3).

Angles are (theta, phi): theta is pronation/supination, phi is flexion, both in
radians. Elongations (l1, l2) are in metres. Everything is vectorised over
leading array dimensions. No ROS import: every package and node imports this
module, so the mechanism is described in exactly one place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

DEFAULT_GEOMETRY_FILE = Path(__file__).resolve().parent / 'data' / 'geometry.yaml'


class GeometryError(ValueError):
    """The geometry file is malformed, or the mechanism it describes is unusable."""


class UnreachableLengthsError(ValueError):
    """Piston elongations that no pose in the workspace produces."""


@dataclass(frozen=True)
class Geometry:
    """Attachment points of the two pistons and the workspace they serve."""

    platform_points: np.ndarray  # (2, 3) P_i in the forearm frame [m]
    base_points: np.ndarray  # (2, 3) B_i in the humerus frame [m]
    rest_length: float  # c [m]: l_i = |R P_i - B_i| - c
    theta_limits: tuple[float, float] = (np.radians(-70.0), np.radians(70.0))
    phi_limits: tuple[float, float] = (0.0, np.radians(90.0))
    source: str = field(default='<inline>', compare=False)

    def __post_init__(self):
        object.__setattr__(self, 'platform_points', _points(self.platform_points, 'platform_points'))
        object.__setattr__(self, 'base_points', _points(self.base_points, 'base_points'))
        for name in ('theta_limits', 'phi_limits'):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise GeometryError(f'{name} must be two finite numbers, low < high; got {lo}, {hi}')
            object.__setattr__(self, name, (lo, hi))
        if not np.isfinite(self.rest_length):
            raise GeometryError(f'rest_length must be finite; got {self.rest_length}')
        object.__setattr__(self, 'rest_length', float(self.rest_length))

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> Geometry:
        path = Path(path) if path else DEFAULT_GEOMETRY_FILE
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise GeometryError(f'{path}: cannot read geometry file ({exc.strerror})') from None
        except yaml.YAMLError as exc:
            raise GeometryError(f'{path}: not valid YAML ({exc})') from None
        if not isinstance(data, dict):
            raise GeometryError(f'{path}: expected a mapping of geometry fields')
        keys = ('platform_points', 'base_points', 'rest_length')
        missing = [k for k in keys if k not in data]
        if missing:
            raise GeometryError(f'{path}: missing {", ".join(missing)}')
        unknown = set(data) - set(keys) - {'theta_limits', 'phi_limits'}
        if unknown:
            raise GeometryError(f'{path}: unknown keys {sorted(unknown)}')
        try:
            return cls(source=str(path), **data)
        except (TypeError, ValueError) as exc:
            raise GeometryError(f'{path}: {exc}') from None

    def to_dict(self) -> dict:
        """Plain, YAML/JSON-friendly form; also what a trained model records."""
        return {
            'platform_points': self.platform_points.tolist(),
            'base_points': self.base_points.tolist(),
            'rest_length': self.rest_length,
            'theta_limits': list(self.theta_limits),
            'phi_limits': list(self.phi_limits),
        }

    def matches(self, other: dict | Geometry, tol: float = 1e-9) -> bool:
        """True if ``other`` describes the same mechanism (to ``tol`` metres/radians)."""
        mine = self.to_dict()
        theirs = other.to_dict() if isinstance(other, Geometry) else other
        try:
            return all(np.allclose(np.asarray(mine[k], float), np.asarray(theirs[k], float),
                                   rtol=0.0, atol=tol) for k in mine)
        except (KeyError, ValueError, TypeError):
            return False

    @property
    def workspace_centre(self) -> np.ndarray:
        return np.array([np.mean(self.theta_limits), np.mean(self.phi_limits)])

    def in_workspace(self, theta, phi, tol: float = 0.0) -> np.ndarray:
        theta, phi = np.asarray(theta), np.asarray(phi)
        return ((theta >= self.theta_limits[0] - tol) & (theta <= self.theta_limits[1] + tol)
                & (phi >= self.phi_limits[0] - tol) & (phi <= self.phi_limits[1] + tol))


def _points(value, name) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (2, 3) or not np.all(np.isfinite(arr)):
        raise GeometryError(f'{name} must be two finite 3-D points [[x, y, z], [x, y, z]] in metres')
    arr.setflags(write=False)
    return arr


def rotation(theta, phi) -> np.ndarray:
    """R(phi, theta) = Rx(phi) Rz(theta) (paper Eq. 1), shape (..., 3, 3)."""
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    zero, one = np.zeros_like(ct), np.ones_like(ct)
    return np.stack([
        np.stack([ct, -st, zero], -1),
        np.stack([st * cp, ct * cp, -sp * one], -1),
        np.stack([st * sp, ct * sp, cp * one], -1),
    ], -2)


def _rotation_derivatives(theta, phi):
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(phi), np.sin(phi)
    zero = np.zeros_like(ct * cp)
    d_theta = np.stack([
        np.stack([-st + zero, -ct + zero, zero], -1),
        np.stack([ct * cp, -st * cp, zero], -1),
        np.stack([ct * sp, -st * sp, zero], -1),
    ], -2)
    d_phi = np.stack([
        np.stack([zero, zero, zero], -1),
        np.stack([-st * sp, -ct * sp, -cp + zero], -1),
        np.stack([st * cp, ct * cp, -sp + zero], -1),
    ], -2)
    return d_theta, d_phi


def _links(geom: Geometry, theta, phi):
    """Link vectors a_i = R P_i - B_i (Eq. 3), shape (..., 2, 3), and R."""
    rot = rotation(np.asarray(theta, float), np.asarray(phi, float))
    links = np.einsum('...jk,ik->...ij', rot, geom.platform_points) - geom.base_points
    return links, rot


def inverse_kinematics(geom: Geometry, theta, phi) -> np.ndarray:
    """Piston elongations (l1, l2) [m] for pose(s) (theta, phi) [rad]; shape (..., 2)."""
    links, _ = _links(geom, theta, phi)
    return np.linalg.norm(links, axis=-1) - geom.rest_length


def jacobian(geom: Geometry, theta, phi) -> np.ndarray:
    """d(l1, l2)/d(theta, phi), shape (..., 2, 2): rows pistons, columns angles."""
    theta, phi = np.asarray(theta, float), np.asarray(phi, float)
    links, _ = _links(geom, theta, phi)
    norms = np.linalg.norm(links, axis=-1)
    d_theta, d_phi = _rotation_derivatives(theta, phi)
    cols = []
    for d_rot in (d_theta, d_phi):
        d_links = np.einsum('...jk,ik->...ij', d_rot, geom.platform_points)
        cols.append(np.sum(links * d_links, axis=-1) / norms)
    return np.stack(cols, -1)


def newton_step(geom: Geometry, lengths, angles) -> np.ndarray:
    """One Newton update of pose(s) ``angles`` (..., 2) towards elongations ``lengths``."""
    lengths, angles = np.asarray(lengths, float), np.asarray(angles, float)
    theta, phi = angles[..., 0], angles[..., 1]
    residual = inverse_kinematics(geom, theta, phi) - lengths
    return angles - np.linalg.solve(jacobian(geom, theta, phi), residual[..., None])[..., 0]


def forward_kinematics(geom: Geometry, lengths, *, tol: float = 1e-12, max_iter: int = 20,
                       workspace_tol: float = np.radians(0.5), initial=None) -> np.ndarray:
    """Exact forward kinematics: (theta, phi) [rad] for elongations (..., 2) [m].

    Newton's method with the analytic Jacobian from the workspace centre (or
    ``initial``). Raises UnreachableLengthsError naming the first offending sample
    if the lengths are not finite, Newton does not converge, or the solution
    lies outside the workspace by more than ``workspace_tol``.
    """
    lengths = np.asarray(lengths, float)
    if lengths.shape[-1:] != (2,):
        raise ValueError(f'lengths must have shape (..., 2); got {lengths.shape}')
    bad = ~np.all(np.isfinite(lengths), axis=-1)
    if np.any(bad):
        raise UnreachableLengthsError(f'non-finite elongations {lengths[bad][0].tolist()}')
    angles = np.broadcast_to(geom.workspace_centre if initial is None else initial,
                             lengths.shape).copy()
    with np.errstate(all='ignore'):
        for _ in range(max_iter):
            try:
                angles = newton_step(geom, lengths, angles)
            except np.linalg.LinAlgError:
                break
            residual = inverse_kinematics(geom, angles[..., 0], angles[..., 1]) - lengths
            if np.all(np.abs(residual) < tol * 10 + 1e-15) and np.all(np.isfinite(angles)):
                break
        residual = inverse_kinematics(geom, angles[..., 0], angles[..., 1]) - lengths
    ok = (np.all(np.abs(residual) < 1e-9, axis=-1)
          & geom.in_workspace(angles[..., 0], angles[..., 1], workspace_tol))
    if not np.all(ok):
        first = lengths[~ok][0]
        raise UnreachableLengthsError(
            f'elongations ({first[0] * 1e3:.3f}, {first[1] * 1e3:.3f}) mm are not reached by any '
            f'pose in the workspace')
    return angles


def workspace_grid(geom: Geometry, step: float = np.radians(1.0)) -> np.ndarray:
    """Poses (theta, phi) on a regular grid over the workspace, shape (N, 2).

    With the default 1 degree step this is the paper's data set: 141 x 91 = 12,831 poses.
    """
    n_theta = int(round((geom.theta_limits[1] - geom.theta_limits[0]) / step)) + 1
    n_phi = int(round((geom.phi_limits[1] - geom.phi_limits[0]) / step)) + 1
    theta, phi = np.meshgrid(np.linspace(*geom.theta_limits, n_theta),
                             np.linspace(*geom.phi_limits, n_phi), indexing='ij')
    return np.stack([theta.ravel(), phi.ravel()], -1)


def check_workspace(geom: Geometry, step: float = np.radians(1.0)) -> dict:
    """Validate that IK is finite and one-to-one over the workspace.

    The Jacobian determinant must keep one sign over a grid finer than the data
    set; otherwise two poses could share elongations and neither the exact solver
    nor a network could tell them apart. Returns the elongation range on success.
    """
    poses = workspace_grid(geom, step / 2)
    lengths = inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    if not np.all(np.isfinite(lengths)):
        raise GeometryError(f'{geom.source}: inverse kinematics is not finite over the workspace')
    det = np.linalg.det(jacobian(geom, poses[:, 0], poses[:, 1]))
    if not (np.all(det > 0) or np.all(det < 0)):
        worst = poses[np.argmin(np.abs(det))]
        raise GeometryError(
            f'{geom.source}: the mechanism is not one-to-one over the workspace (Jacobian '
            f'singular near theta={np.degrees(worst[0]):.1f} deg, phi={np.degrees(worst[1]):.1f} deg)')
    return {'length_min': lengths.min(axis=0), 'length_max': lengths.max(axis=0),
            'jacobian_det_sign': int(np.sign(det[0]))}
