"""Kinematics of the elbow's 2-DOF parallel mechanism (paper Eq. 1-3).

Angles are (theta, phi): theta is pronation/supination, phi is flexion, both in
radians. Elongations (l1, l2) are in metres. Everything is vectorised over
leading array dimensions. No ROS import: every package and node imports this
module, so the mechanism is described in exactly one place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
        from elbow_common.parameter_files import read_yaml_mapping
        path = Path(path) if path else DEFAULT_GEOMETRY_FILE
        data = read_yaml_mapping(path, 'geometry file', GeometryError)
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


def link_vectors(geom: Geometry, theta, phi):
    """Link vectors a_i = R P_i - B_i (Eq. 3), shape (..., 2, 3), and R: the reference form
    of the IK (|a_i| - c), which the expanded one below must equal."""
    rot = rotation(np.asarray(theta, float), np.asarray(phi, float))
    links = np.einsum('...jk,ik->...ij', rot, geom.platform_points) - geom.base_points
    return links, rot


def _lengths_and_jacobian(geom: Geometry, theta, phi, with_jacobian: bool = True):
    """Elongations (..., 2) and, optionally, d(l1, l2)/d(theta, phi) (..., 2, 2).

    Written out component by component (R P_i expanded by hand) rather than as 3x3
    products: this is the inner loop of every exact solver, and the expanded form is
    several times faster for a single pose. ``rotation``/``link_vectors`` remain the
    reference form of Eq. 1-3; the tests check the two agree.
    """
    theta = np.asarray(theta, float)[..., None]
    phi = np.asarray(phi, float)[..., None]
    (px, py, pz), (bx, by, bz) = geom.platform_points.T, geom.base_points.T
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    x = ct * px - st * py          # (Rz P)_x; d/dtheta of (Rz P)_y
    u = st * px + ct * py          # (Rz P)_y
    ax = x - bx
    ay = cp * u - sp * pz - by
    az = sp * u + cp * pz - bz
    norm = np.sqrt(ax * ax + ay * ay + az * az)
    lengths = norm - geom.rest_length
    if not with_jacobian:
        return lengths, None
    # d a / d theta = (-u, cp x, sp x);  d a / d phi = (0, -(az + bz), ay + by)
    d_theta = (-ax * u + (ay * cp + az * sp) * x) / norm
    d_phi = (az * by - ay * bz) / norm
    return lengths, np.stack([d_theta, d_phi], -1)


def inverse_kinematics(geom: Geometry, theta, phi) -> np.ndarray:
    """Piston elongations (l1, l2) [m] for pose(s) (theta, phi) [rad]; shape (..., 2)."""
    return _lengths_and_jacobian(geom, theta, phi, with_jacobian=False)[0]


def inverse_kinematics_single(geom: Geometry, theta: float, phi: float) -> tuple[float, float]:
    """``inverse_kinematics`` of one pose in plain floats: (l1, l2) [m]. The same Eq. 1-3,
    several times cheaper than numpy on one pose (the controller needs two per 1 ms cycle)."""
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    out = []
    for (px, py, pz), (bx, by, bz) in zip(geom.platform_points.tolist(), geom.base_points.tolist()):
        x, u = ct * px - st * py, st * px + ct * py
        ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
        out.append(math.sqrt(ax * ax + ay * ay + az * az) - geom.rest_length)
    return out[0], out[1]


def jacobian(geom: Geometry, theta, phi) -> np.ndarray:
    """d(l1, l2)/d(theta, phi), shape (..., 2, 2): rows pistons, columns angles."""
    if isinstance(theta, float) and isinstance(phi, float):  # one pose: plain floats, same formula
        try:
            return np.array(_jacobian_scalar(geom, theta, phi))
        except (ZeroDivisionError, ValueError, OverflowError):
            pass  # degenerate or non-finite input: numpy's nan/inf, as for arrays
    return _lengths_and_jacobian(geom, theta, phi)[1]


def _jacobian_scalar(geom: Geometry, theta: float, phi: float):
    """``_lengths_and_jacobian``'s Jacobian for one pose in plain floats (the plant simulator
    needs one per 1 ms step; numpy on a single pose costs ~20 us, this ~2 us)."""
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    rows = []
    for (px, py, pz), (bx, by, bz) in zip(geom.platform_points.tolist(), geom.base_points.tolist()):
        x = ct * px - st * py
        u = st * px + ct * py
        ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        rows.append(((-ax * u + (ay * cp + az * sp) * x) / norm, (az * by - ay * bz) / norm))
    return rows


def _newton_update(geom: Geometry, lengths, angles):
    """(new angles, residual before the step) for (..., 2) arrays; 2x2 solve by Cramer's rule.

    A sample whose Jacobian is singular (or not finite) comes back as NaN, so one bad
    sample never poisons a batch.
    """
    current, jac = _lengths_and_jacobian(geom, angles[..., 0], angles[..., 1])
    residual = current - lengths
    a, b, c, d = jac[..., 0, 0], jac[..., 0, 1], jac[..., 1, 0], jac[..., 1, 1]
    det = a * d - b * c
    with np.errstate(divide='ignore', invalid='ignore'):
        inv_det = np.where(det != 0.0, 1.0 / det, np.nan)
        step = np.stack([(d * residual[..., 0] - b * residual[..., 1]) * inv_det,
                         (a * residual[..., 1] - c * residual[..., 0]) * inv_det], -1)
    return angles - step, residual


def newton_step(geom: Geometry, lengths, angles) -> np.ndarray:
    """One Newton update of pose(s) ``angles`` (..., 2) towards elongations ``lengths``.

    Samples where the Jacobian is singular come back as NaN (the others are unaffected).
    """
    lengths, angles = np.asarray(lengths, float), np.asarray(angles, float)
    if lengths.shape == angles.shape == (2,):       # one pose: plain floats, same step
        (theta, phi), _, _ = _newton_scalar(geom, float(lengths[0]), float(lengths[1]),
                                            float(angles[0]), float(angles[1]), 0.0, 1,
                                            need_residual=False)
        return np.array([theta, phi])
    lengths, angles = np.broadcast_arrays(lengths, angles)
    return _newton_update(geom, lengths, angles)[0]


@dataclass(frozen=True)
class NewtonResult:
    """Outcome of ``newton_solve`` for a batch (leading shape of ``lengths``)."""

    angles: np.ndarray      # (..., 2) [rad], last iterate (NaN where it diverged)
    iterations: np.ndarray  # (...) Newton steps taken (including the final, tiny one)
    converged: np.ndarray   # (...) the step fell below ``tol`` within ``max_iter``
    residual: np.ndarray    # (...) max |IK(angles) - lengths| [m]


def newton_solve(geom: Geometry, lengths, initial=None, *, tol: float = 1e-12,
                 max_iter: int = 20) -> NewtonResult:
    """Newton's method on IK(angles) = lengths, per sample, without any acceptance test.

    Starts at ``initial`` (broadcast against ``lengths``; default the workspace
    centre). A sample stops as soon as its step is below ``tol`` radians (Newton
    converges quadratically, so its error is then far below ``tol``), or when its
    iterate stops being finite. Nothing is raised: ``forward_kinematics`` is the
    checked interface; this one exists for diagnostics, tests and benchmarks.
    """
    lengths = np.asarray(lengths, float)
    shape = lengths.shape[:-1]
    flat_lengths = lengths.reshape(-1, 2)
    start = geom.workspace_centre if initial is None else np.asarray(initial, float)
    angles = np.array(np.broadcast_to(start, lengths.shape), dtype=float).reshape(-1, 2)
    iterations = np.zeros(len(angles), dtype=int)
    converged = np.zeros(len(angles), dtype=bool)
    active = np.flatnonzero(np.all(np.isfinite(angles), axis=-1)
                            & np.all(np.isfinite(flat_lengths), axis=-1))
    with np.errstate(all='ignore'):
        for _ in range(max_iter):
            if active.size == 0:
                break
            if active.size == len(angles):   # common case: no fancy indexing
                new, _ = _newton_update(geom, flat_lengths, angles)
            else:
                new, _ = _newton_update(geom, flat_lengths[active], angles[active])
            step = np.max(np.abs(new - angles[active]), axis=-1)
            angles[active] = new
            iterations[active] += 1
            done = step < tol
            converged[active[done]] = True
            active = active[~done & np.isfinite(step)]
        residual = np.max(np.abs(inverse_kinematics(geom, angles[:, 0], angles[:, 1])
                                 - flat_lengths), axis=-1)
    residual = np.where(np.isfinite(residual), residual, np.inf)
    return NewtonResult(angles.reshape(lengths.shape), iterations.reshape(shape),
                        converged.reshape(shape), residual.reshape(shape))


def _newton_scalar(geom: Geometry, l1: float, l2: float, theta: float, phi: float,
                   tol: float, max_iter: int, need_residual: bool = True):
    """``newton_solve`` for one pose in plain floats (the same iteration, ~10x less overhead).

    Returns ((theta, phi), iterations, residual [m]); NaN angles and an infinite
    residual on failure (singular Jacobian).
    """
    (p1, p2), (b1, b2) = geom.platform_points.tolist(), geom.base_points.tolist()
    c = geom.rest_length
    iterations = 0

    def evaluate(theta, phi):
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        out = []
        for (px, py, pz), (bx, by, bz) in ((p1, b1), (p2, b2)):
            x = ct * px - st * py
            u = st * px + ct * py
            ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
            n = math.sqrt(ax * ax + ay * ay + az * az)
            out.append((n - c, (-ax * u + (ay * cp + az * sp) * x) / n, (az * by - ay * bz) / n))
        return out

    try:
        for _ in range(max_iter):
            (f1, a, b), (f2, cc, d) = evaluate(theta, phi)
            r1, r2 = f1 - l1, f2 - l2
            det = a * d - b * cc
            d_theta = (d * r1 - b * r2) / det
            d_phi = (a * r2 - cc * r1) / det
            theta, phi = theta - d_theta, phi - d_phi
            iterations += 1
            if not (math.isfinite(theta) and math.isfinite(phi)):
                raise ValueError('diverged')
            if abs(d_theta) < tol and abs(d_phi) < tol:
                break
        if not need_residual:
            return (theta, phi), iterations, math.nan
        (f1, _, _), (f2, _, _) = evaluate(theta, phi)
        residual = max(abs(f1 - l1), abs(f2 - l2))
        if not (math.isfinite(f1) and math.isfinite(f2)):
            raise ValueError('not finite')
    except (ZeroDivisionError, ValueError, OverflowError):
        return (math.nan, math.nan), iterations, math.inf
    return (theta, phi), iterations, residual


class ScalarKinematics:
    """IK, Jacobian and a guarded Newton refinement for one pose in plain floats: the 1 kHz
    paths (fk_node), where numpy on two scalars would cost more than the arithmetic. The
    same Eq. 1-3 as ``inverse_kinematics`` (the tests check they agree)."""

    #: a Newton step that does not lower the residual is halved this many times, then dropped
    MAX_HALVINGS = 4

    def __init__(self, geom: Geometry):
        (p1, p2), (b1, b2) = geom.platform_points.tolist(), geom.base_points.tolist()
        self._pistons = (tuple(p1) + tuple(b1), tuple(p2) + tuple(b2))
        self._c = geom.rest_length

    def lengths(self, theta: float, phi: float) -> tuple[float, float]:
        """(l1, l2) [m] of pose (theta, phi) [rad]."""
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        (px, py, pz, bx, by, bz), (qx, qy, qz, dx, dy, dz) = self._pistons
        x, u = ct * px - st * py, st * px + ct * py
        ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
        x2, u2 = ct * qx - st * qy, st * qx + ct * qy
        ex, ey, ez = x2 - dx, cp * u2 - sp * qz - dy, sp * u2 + cp * qz - dz
        return (math.sqrt(ax * ax + ay * ay + az * az) - self._c,
                math.sqrt(ex * ex + ey * ey + ez * ez) - self._c)

    def lengths_and_jacobian(self, theta: float, phi: float):
        """(l1, l2, dl1/dtheta, dl1/dphi, dl2/dtheta, dl2/dphi) of one pose."""
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        out = []
        for px, py, pz, bx, by, bz in self._pistons:
            x, u = ct * px - st * py, st * px + ct * py
            ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
            n = math.sqrt(ax * ax + ay * ay + az * az)
            out.append((n - self._c, (-ax * u + (ay * cp + az * sp) * x) / n, (az * by - ay * bz) / n))
        (f1, a, b), (f2, c, d) = out
        return f1, f2, a, b, c, d

    def refine(self, l1: float, l2: float, theta: float, phi: float, steps: int,
               box: tuple[float, float, float, float]) -> tuple[float, float, float]:
        """Up to ``steps`` Newton steps from (theta, phi) towards lengths (l1, l2), kept in
        ``box`` = (theta_lo, theta_hi, phi_lo, phi_hi). The start is moved into the box; a
        step's end is too, and it is taken only if it lowers the residual max|IK - l|
        (else halved, at most MAX_HALVINGS times; then the refinement stops where it is).
        So no step leaves the box, and the residual never grows. Returns (theta, phi,
        residual [m]); a non-finite start gives a non-finite residual."""
        t_lo, t_hi, p_lo, p_hi = box
        theta = t_lo if theta < t_lo else t_hi if theta > t_hi else theta
        phi = p_lo if phi < p_lo else p_hi if phi > p_hi else phi
        if steps <= 0:
            f1, f2 = self.lengths(theta, phi)
            return theta, phi, max(abs(f1 - l1), abs(f2 - l2))
        f1, f2, a, b, c, d = self.lengths_and_jacobian(theta, phi)
        residual = max(abs(f1 - l1), abs(f2 - l2))
        for step in range(steps):
            r1, r2 = f1 - l1, f2 - l2
            det = a * d - b * c
            if not det:  # singular: no direction to go (cannot happen inside a checked workspace)
                break
            d_theta, d_phi = (d * r1 - b * r2) / det, (a * r2 - c * r1) / det
            last = step == steps - 1
            for _ in range(self.MAX_HALVINGS + 1):
                t = theta - d_theta
                p = phi - d_phi
                t = t_lo if t < t_lo else t_hi if t > t_hi else t
                p = p_lo if p < p_lo else p_hi if p > p_hi else p
                if last:
                    g1, g2 = self.lengths(t, p)
                else:
                    g1, g2, ga, gb, gc, gd = self.lengths_and_jacobian(t, p)
                trial = max(abs(g1 - l1), abs(g2 - l2))
                if trial < residual:
                    break
                d_theta, d_phi = 0.5 * d_theta, 0.5 * d_phi
            else:
                return theta, phi, residual  # no step lowers the residual: stay
            theta, phi, residual, f1, f2 = t, p, trial, g1, g2
            if not last:
                a, b, c, d = ga, gb, gc, gd
        return theta, phi, residual


# A solution is accepted only if it reproduces the elongations to this many metres
# (1 nm; Newton's converged residual is ~1e-17 m, so this only rejects failures).
_RESIDUAL_ACCEPT = 1e-9


def _wrap_into_workspace(geom: Geometry, angles: np.ndarray, tol: float) -> np.ndarray:
    """Shift each angle by a multiple of 2 pi into [low - tol, low - tol + 2 pi)."""
    out = angles.copy()
    for k, (lo, _) in enumerate((geom.theta_limits, geom.phi_limits)):
        base = lo - tol
        out[..., k] = base + np.mod(out[..., k] - base, 2 * np.pi)
    return out


def _check_lengths(lengths) -> np.ndarray:
    lengths = np.asarray(lengths, float)
    if lengths.ndim == 0 or lengths.shape[-1:] != (2,):
        raise ValueError(f'lengths must have shape (..., 2); got {lengths.shape}')
    if lengths.shape == (2,) and math.isfinite(lengths[0]) and math.isfinite(lengths[1]):
        return lengths
    bad = ~np.all(np.isfinite(lengths), axis=-1)
    if np.any(bad):
        raise UnreachableLengthsError(f'non-finite elongations {lengths[bad][0].tolist()}')
    return lengths


def _unreachable(lengths: np.ndarray, ok: np.ndarray, how: str) -> UnreachableLengthsError:
    first = lengths[~ok][0]
    count = int(np.count_nonzero(~ok))
    more = f' ({count} of {ok.size} samples)' if ok.size > 1 else ''
    return UnreachableLengthsError(
        f'elongations ({first[0] * 1e3:.4f}, {first[1] * 1e3:.4f}) mm are not reached by any '
        f'pose in the workspace{more} [{how}]')


def forward_kinematics(geom: Geometry, lengths, *, tol: float = 1e-12, max_iter: int = 20,
                       workspace_tol: float = np.radians(0.5), initial=None) -> np.ndarray:
    """Exact forward kinematics: (theta, phi) [rad] for elongations (..., 2) [m].

    Newton's method with the analytic Jacobian from the workspace centre (or
    ``initial``), per sample, until the step is below ``tol`` rad. Samples that do
    not converge to a pose in the workspace are retried from the nearest pose of a
    coarse (5 degree) IK table, so a poor start never turns a reachable pose into an
    error. A result is returned only if it reproduces the elongations to 1 nm and lies
    in the workspace (within ``workspace_tol``; angles are taken modulo 2 pi);
    otherwise UnreachableLengthsError names the first offending sample (also for
    non-finite input). Works for any geometry that passes ``check_workspace``.
    """
    lengths = _check_lengths(lengths)
    if lengths.shape == (2,) and (initial is None or np.shape(initial) == (2,)):
        (t_lo, t_hi), (p_lo, p_hi) = geom.theta_limits, geom.phi_limits
        if initial is None:
            start = (0.5 * (t_lo + t_hi), 0.5 * (p_lo + p_hi))
        else:
            start = (float(initial[0]), float(initial[1]))
        (theta, phi), _, residual = _newton_scalar(geom, float(lengths[0]), float(lengths[1]),
                                                   start[0], start[1], tol, max_iter)
        if residual < _RESIDUAL_ACCEPT:
            theta = t_lo - workspace_tol + (theta - t_lo + workspace_tol) % (2 * math.pi)
            phi = p_lo - workspace_tol + (phi - p_lo + workspace_tol) % (2 * math.pi)
            if theta <= t_hi + workspace_tol and phi <= p_hi + workspace_tol:
                return np.array([theta, phi])
        # fall through: the batch path retries from the coarse table (and raises)
    flat = lengths.reshape(-1, 2)
    start = None if initial is None else np.broadcast_to(
        np.asarray(initial, float), lengths.shape).reshape(-1, 2)
    result = newton_solve(geom, flat, start, tol=tol, max_iter=max_iter)
    angles = _wrap_into_workspace(geom, result.angles, workspace_tol)
    ok = (result.residual < _RESIDUAL_ACCEPT) & geom.in_workspace(
        angles[:, 0], angles[:, 1], workspace_tol)
    if not np.all(ok):
        retry = np.flatnonzero(~ok)
        seeds = workspace_grid(geom, np.radians(5.0))
        seed_lengths = inverse_kinematics(geom, seeds[:, 0], seeds[:, 1])
        nearest = np.argmin(np.sum((flat[retry, None, :] - seed_lengths[None]) ** 2, -1), -1)
        again = newton_solve(geom, flat[retry], seeds[nearest], tol=tol, max_iter=max_iter)
        redo = _wrap_into_workspace(geom, again.angles, workspace_tol)
        good = (again.residual < _RESIDUAL_ACCEPT) & geom.in_workspace(
            redo[:, 0], redo[:, 1], workspace_tol)
        angles[retry[good]] = redo[good]
        ok[retry[good]] = True
        if not np.all(ok):
            raise _unreachable(flat, ok, 'Newton')
    return angles.reshape(lengths.shape)


# --------------------------------------------------------------------------------------
# Closed form for the mirror-symmetric mechanism.
#
# Write P1 = (p, py, pz), P2 = (-p, py, pz), B1 = (q, by, bz), B2 = (-q, by, bz) (mirror
# in the x = 0 plane; the default geometry has p = -25 mm, q = 25 mm). Since
# |R P - B|^2 = |P|^2 + |B|^2 - 2 B.R P, Eq. 3 gives, with K_i = (|P|^2 + |B|^2 - (l_i + c)^2) / 2,
#     K_i = B_i . R P_i                                  (linear in the entries of R)
# and, with w = by cos(phi) + bz sin(phi), half the sum and half the difference are
#     S = (K1 + K2) / 2 = cos(theta) (q p + py w) + pz (bz cos(phi) - by sin(phi))
#     D = (K1 - K2) / 2 = sin(theta) (p w - q py).
# So cos(theta) = (S - N0) / Dc and sin(theta) = D / Ds with Dc = q p + py w,
# Ds = p w - q py, N0 = pz (bz cos(phi) - by sin(phi)). cos^2 + sin^2 = 1 eliminates theta:
#     (S - N0)^2 Ds^2 + D^2 Dc^2 - Dc^2 Ds^2 = 0,
# a quartic form in (cos(phi), sin(phi)). With t = tan(phi / 2), cos = (1 - t^2) / U,
# sin = 2 t / U, U = 1 + t^2, and multiplying by U^4:
#     F(t) = S^2 [U^2 Ds^2] + S [-2 U N0 Ds^2] + [N0^2 Ds^2 - Dc^2 Ds^2] + D^2 [U^2 Dc^2],
# every bracket a fixed degree-8 polynomial of the geometry (Dc, Ds, N0 now meaning the
# U-scaled quadratics in t): F has degree 8 and only 9 coefficients change per sample.
# (tests/test_kinematics.py re-derives it with sympy.) A real root t where Dc and Ds do
# not vanish is a genuine solution of both equations, with
# theta = atan2(D U Dc, (S U - N0) Ds) (signs fixed by sign(Dc Ds)). Where one vanishes,
# cos or sin of theta is 0/0 and the root can be spurious (e.g. theta = 0 gives D = 0 and
# a double root at Ds = 0, phi ~ 125 deg for the default geometry), so every candidate
# is checked against the IK. For a one-to-one workspace exactly one lies in the workspace.
# --------------------------------------------------------------------------------------

_MIRROR = np.array([-1.0, 1.0, 1.0])
_SYMMETRY_TOL = 1e-12   # metres
_closed_form_cache: dict = {}


def is_mirror_symmetric(geom: Geometry, tol: float = _SYMMETRY_TOL) -> bool:
    """True if P2 and B2 are the mirror images (x -> -x) of P1 and B1."""
    p, b = geom.platform_points, geom.base_points
    return bool(np.allclose(p[1], _MIRROR * p[0], rtol=0.0, atol=tol)
                and np.allclose(b[1], _MIRROR * b[0], rtol=0.0, atol=tol))


def _closed_form_terms(geom: Geometry):
    key = (geom.platform_points.tobytes(), geom.base_points.tobytes(), geom.rest_length)
    terms = _closed_form_cache.get(key)
    if terms is not None:
        return terms
    if not is_mirror_symmetric(geom):
        raise ValueError(
            f'forward_kinematics_closed_form needs the mirror-symmetric geometry (P2 and B2 '
            f'the x -> -x mirror images of P1 and B1); {geom.source} is not symmetric. '
            f'Use forward_kinematics (Newton), which works for any geometry.')
    P = np.polynomial.polynomial
    (p, py, pz), (q, by, bz) = geom.platform_points[0], geom.base_points[0]
    one, cos_u, sin_u = np.array([1.0, 0.0, 1.0]), np.array([1.0, 0.0, -1.0]), np.array([0.0, 2.0])
    w = P.polyadd(by * cos_u, bz * sin_u)                 # U * w
    dc = P.polyadd(q * p * one, py * w)                   # U * Dc
    ds = P.polysub(p * w, q * py * one)                   # U * Ds
    n0 = pz * P.polysub(bz * cos_u, by * sin_u)           # U * N0
    if np.max(np.abs(dc)) < 1e-15 or np.max(np.abs(ds)) < 1e-15:
        raise GeometryError(f'{geom.source}: theta does not affect the elongations; the '
                            f'mechanism is not one-to-one')
    ds2, dc2, u2 = P.polymul(ds, ds), P.polymul(dc, dc), P.polymul(one, one)

    def deg8(c):
        return np.pad(c, (0, 9 - len(c)))

    c_s2 = deg8(P.polymul(u2, ds2))
    c_s1 = deg8(-2.0 * P.polymul(P.polymul(one, n0), ds2))
    c_0 = deg8(P.polysub(P.polymul(P.polymul(n0, n0), ds2), P.polymul(dc2, ds2)))
    c_d2 = deg8(P.polymul(u2, dc2))
    # descending order (numpy.roots convention), one row per term
    terms = {'basis': np.stack([c_s2, c_s1, c_0, c_d2])[:, ::-1].copy(),
             'dc': dc, 'ds': ds, 'n0': n0,
             'dc_ds_n0': tuple(tuple(np.pad(v, (0, 3 - len(v))).tolist()) for v in (dc, ds, n0)),
             'k0': float(np.sum(geom.platform_points[0] ** 2) + np.sum(geom.base_points[0] ** 2))}
    terms['basis_t'] = terms['basis'].T.copy()
    if len(_closed_form_cache) > 32:
        _closed_form_cache.clear()
    _closed_form_cache[key] = terms
    return terms


def closed_form_polynomial(geom: Geometry, lengths) -> np.ndarray:
    """Coefficients (..., 9), highest power first, of the degree-8 polynomial in
    t = tan(phi / 2) whose real roots are the flexions reached with elongations ``lengths``."""
    terms = _closed_form_terms(geom)
    lengths = np.asarray(lengths, float)
    r1, r2 = (lengths[..., 0] + geom.rest_length) ** 2, (lengths[..., 1] + geom.rest_length) ** 2
    s = 0.5 * terms['k0'] - 0.25 * (r1 + r2)
    d = 0.25 * (r2 - r1)
    weights = np.stack([s * s, s, np.ones_like(s), d * d], -1)
    return weights @ terms['basis']


def _polynomial_roots(coeffs: np.ndarray) -> np.ndarray:
    """All roots (N, 8) of degree-8 polynomials (N, 9) via batched companion matrices."""
    n = len(coeffs)
    scale = np.max(np.abs(coeffs), axis=-1, keepdims=True)
    coeffs = coeffs / np.where(scale > 0, scale, 1.0)
    lead = coeffs[:, 0]
    roots = np.full((n, 8), np.nan + 0j)
    regular = np.abs(lead) > 1e-13
    if np.any(regular):
        c = coeffs[regular]
        comp = np.zeros((len(c), 8, 8))
        comp[:, 0, :] = -c[:, 1:] / c[:, :1]
        comp[:, np.arange(1, 8), np.arange(7)] = 1.0
        roots[regular] = np.linalg.eigvals(comp)
    for i in np.flatnonzero(~regular):      # degree drop (a root at phi = 180 deg)
        r = np.roots(np.trim_zeros(coeffs[i], 'f')) if np.any(coeffs[i]) else np.array([])
        roots[i, :len(r)] = r
    return roots


def _closed_form_scalar(geom: Geometry, terms: dict, l1: float, l2: float,
                        workspace_tol: float, polish: bool):
    """One sample of the closed form in plain floats; None unless exactly one root is valid."""
    c = geom.rest_length
    r1, r2 = (l1 + c) ** 2, (l2 + c) ** 2
    s = 0.5 * terms['k0'] - 0.25 * (r1 + r2)
    d = 0.25 * (r2 - r1)
    coeffs = terms['basis_t'] @ (s * s, s, 1.0, d * d)      # (9,), highest power first
    if not abs(coeffs[0]) > 1e-13 * np.max(np.abs(coeffs)):
        return None
    deriv = coeffs[:-1] * _DEGREES
    (dc0, dc1, dc2), (ds0, ds1, ds2), (n00, n01, n02) = terms['dc_ds_n0']
    (th_lo, th_hi), (ph_lo, ph_hi) = geom.theta_limits, geom.phi_limits
    found = None
    for root in np.roots(coeffs).tolist():
        if abs(root.imag) > 1e-6 * (1.0 + abs(root)):
            continue
        t = root.real
        if polish:
            f = df = 0.0
            for k in range(9):
                f = f * t + coeffs[k]
                if k < 8:
                    df = df * t + deriv[k]
            if df != 0.0 and abs(f / df) < 1e-6 * (1.0 + abs(t)):
                t -= f / df
        u = 1.0 + t * t
        dc, ds, n0 = dc0 + t * (dc1 + t * dc2), ds0 + t * (ds1 + t * ds2), n00 + t * (n01 + t * n02)
        sign = -1.0 if dc * ds < 0 else 1.0
        theta = math.atan2(sign * d * u * dc, sign * (s * u - n0) * ds)
        phi = 2.0 * math.atan(t)
        theta = th_lo - workspace_tol + (theta - th_lo + workspace_tol) % (2 * math.pi)
        phi = ph_lo - workspace_tol + (phi - ph_lo + workspace_tol) % (2 * math.pi)
        if not (th_lo - workspace_tol <= theta <= th_hi + workspace_tol
                and ph_lo - workspace_tol <= phi <= ph_hi + workspace_tol):
            continue
        f1, f2 = inverse_kinematics_single(geom, theta, phi)
        if max(abs(f1 - l1), abs(f2 - l2)) < _RESIDUAL_ACCEPT:
            if found is not None and max(abs(found[0] - theta), abs(found[1] - phi)) > 1e-6:
                return None
            found = (theta, phi)
    return None if found is None else np.array(found)


_DEGREES = np.arange(8, 0, -1, dtype=float)


def forward_kinematics_closed_form(geom: Geometry, lengths, *,
                                   workspace_tol: float = np.radians(0.5),
                                   polish: bool = True) -> np.ndarray:
    """Exact forward kinematics by the closed form: (theta, phi) [rad] for (..., 2) [m].

    Needs the mirror-symmetric geometry (else ValueError; ``forward_kinematics`` works
    for any geometry). Per sample it builds the degree-8 polynomial in t = tan(phi/2)
    (see the derivation above), takes all its roots (companion-matrix eigenvalues),
    recovers theta from each real one, and keeps the root that reproduces the
    elongations (to 1 nm) inside the workspace (within ``workspace_tol``).
    ``polish`` (default) adds one Newton step on the polynomial to each root: the
    eigenvalues alone are accurate to ~4e-12 rad, polished to ~3e-14 rad. Raises UnreachableLengthsError
    when no root qualifies, GeometryError if two distinct ones do (not one-to-one).
    """
    terms = _closed_form_terms(geom)
    lengths = _check_lengths(lengths)
    if lengths.shape == (2,):
        angles = _closed_form_scalar(geom, terms, float(lengths[0]), float(lengths[1]),
                                     workspace_tol, polish)
        if angles is not None:
            return angles
        # fall through: the batch path gives the same answer with the full diagnosis
    flat = lengths.reshape(-1, 2)
    coeffs = closed_form_polynomial(geom, flat)
    roots = _polynomial_roots(coeffs)                                    # (N, 8)
    t = roots.real
    real = np.isfinite(roots) & (np.abs(roots.imag) <= 1e-6 * (1.0 + np.abs(roots)))
    t = np.where(real, t, 0.0)
    if polish:
        deriv = coeffs[:, :-1] * np.arange(8, 0, -1)
        f = np.zeros_like(t)
        df = np.zeros_like(t)
        for k in range(9):
            f = f * t + coeffs[:, k:k + 1]
            if k < 8:
                df = df * t + deriv[:, k:k + 1]
        with np.errstate(divide='ignore', invalid='ignore'):
            step = np.where(df != 0, f / df, 0.0)
        t = t - np.where(np.abs(step) < 1e-6 * (1 + np.abs(t)), step, 0.0)
    P = np.polynomial.polynomial
    r1, r2 = (flat[:, :1] + geom.rest_length) ** 2, (flat[:, 1:] + geom.rest_length) ** 2
    s = 0.5 * terms['k0'] - 0.25 * (r1 + r2)
    d = 0.25 * (r2 - r1)
    u = 1.0 + t * t
    dc, ds, n0 = P.polyval(t, terms['dc']), P.polyval(t, terms['ds']), P.polyval(t, terms['n0'])
    sign = np.where(dc * ds < 0, -1.0, 1.0)
    theta = np.arctan2(sign * d * u * dc, sign * (s * u - n0) * ds)
    phi = 2.0 * np.arctan(t)
    cand = _wrap_into_workspace(geom, np.stack([theta, phi], -1), workspace_tol)
    with np.errstate(invalid='ignore'):
        residual = np.max(np.abs(inverse_kinematics(geom, cand[..., 0], cand[..., 1])
                                 - flat[:, None, :]), axis=-1)
    valid = (real & (residual < _RESIDUAL_ACCEPT)
             & geom.in_workspace(cand[..., 0], cand[..., 1], workspace_tol))
    residual = np.where(valid, residual, np.inf)
    best = np.argmin(residual, axis=-1)
    rows = np.arange(len(flat))
    ok = valid[rows, best]
    if not np.all(ok):
        raise _unreachable(flat, ok, 'closed form')
    angles = cand[rows, best]
    # a second valid root far from the chosen one means two poses give these lengths
    spread = np.max(np.where(valid[..., None], np.abs(cand - angles[:, None, :]), 0.0), axis=(1, 2))
    if np.any(spread > 1e-6):
        i = int(np.argmax(spread))
        raise GeometryError(
            f'{geom.source}: elongations ({flat[i, 0] * 1e3:.4f}, {flat[i, 1] * 1e3:.4f}) mm are '
            f'reached by two poses in the workspace; the mechanism is not one-to-one there')
    return angles.reshape(lengths.shape)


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
    set (half ``step``); otherwise two poses could share elongations and neither the
    exact solver nor a network could tell them apart. The exact FK must also invert
    that grid. Raises GeometryError naming ``geom.source``; returns the elongation
    range on success.
    """
    poses = workspace_grid(geom, step / 2)
    with np.errstate(all='ignore'):
        lengths, jac = _lengths_and_jacobian(geom, poses[:, 0], poses[:, 1])
    if not (np.all(np.isfinite(lengths)) and np.all(np.isfinite(jac))):
        raise GeometryError(f'{geom.source}: inverse kinematics is not finite over the workspace')
    det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
    # one strict sign, and no singular pose: |det| below 1e-9 of (largest Jacobian entry)^2
    # is rounding noise (e.g. both pistons on the same points give det = 0 everywhere)
    floor = 1e-9 * np.max(np.abs(jac)) ** 2
    singular = np.abs(det) <= floor
    if np.all(singular):
        raise GeometryError(
            f'{geom.source}: the mechanism is not one-to-one over the workspace (Jacobian '
            f'singular everywhere: the two elongations do not determine both angles)')
    if np.any(singular) or not (np.all(det > 0) or np.all(det < 0)):
        worst = poses[np.argmin(np.abs(det))]
        raise GeometryError(
            f'{geom.source}: the mechanism is not one-to-one over the workspace (Jacobian '
            f'singular near theta={np.degrees(worst[0]):.1f} deg, phi={np.degrees(worst[1]):.1f} deg)')
    # A constant Jacobian sign is a local property; also solve the exact FK on the grid:
    # it must succeed and land back on the same pose (a different pose with the same
    # elongations would prove two poses indistinguishable).
    try:
        back = forward_kinematics(geom, lengths)
    except UnreachableLengthsError as exc:
        raise GeometryError(f'{geom.source}: the exact forward kinematics fails inside the '
                            f'workspace ({exc})') from None
    mismatch = np.max(np.abs(back - poses), axis=-1)
    if np.max(mismatch) > 1e-6:
        i = int(np.argmax(mismatch))
        raise GeometryError(
            f'{geom.source}: the mechanism is not one-to-one over the workspace: poses '
            f'({np.degrees(poses[i, 0]):.1f}, {np.degrees(poses[i, 1]):.1f}) deg and '
            f'({np.degrees(back[i, 0]):.1f}, {np.degrees(back[i, 1]):.1f}) deg give the same '
            f'elongations')
    return {'length_min': lengths.min(axis=0), 'length_max': lengths.max(axis=0),
            'jacobian_det_sign': int(np.sign(det[0]))}
