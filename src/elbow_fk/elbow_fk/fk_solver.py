"""The forward kinematics fk_node runs on each piston-length sample, without ROS: admission
of the lengths, the network, the guarded Newton refinement and the exact IK check of the
answer; and the start-up self-test of the model.

``FkSolver.solve(l1, l2)`` returns the pose (theta, phi) [rad] it can vouch for, or the
reason it refuses the sample:

* ``non_finite``: l1 or l2 is NaN or infinite;
* ``outside_workspace``: no pose the joints can take (the joint ranges widened by
  ``angle_tolerance_rad``) comes within ``ik_tolerance_m`` of these lengths: the
  reachable set in (l1, l2) (``elbow_fk.reachable``), not a per-piston box;
* ``ik_mismatch``: the answer's exact IK does not reproduce the lengths within
  ``ik_tolerance_m`` (the network and the Newton steps did not get there).

Every published pose lies in the widened joint ranges and reproduces its input within
``ik_tolerance_m``, whatever ``refinement_steps`` is. docs/forward_kinematics.md gives the
reasoning behind each default.
"""

from __future__ import annotations

import json
import math

import numpy as np

from elbow_common.params import Param
from elbow_fk import kinematics
from elbow_fk.network import ModelError
from elbow_fk.reachable import ReachableSet

DEG = math.pi / 180.0


def fk_params() -> list[Param]:
    """fk_node's parameters (besides stamps, QoS and diagnostics)."""
    return [
        Param('model_path', '', 'ONNX forward-kinematics network; empty = the shipped one '
              '(models/fk_cascade30_zscore.onnx, the paper\'s Table 3 network)', read_only=True),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one; the model '
              'must have been trained for it', read_only=True),
        Param('refinement_steps', 1, 'exact Newton steps after the network, each kept only if it '
              'lowers the IK residual: 1 = 0.0017 deg worst; 0 = the network alone (the paper; '
              '0.23 deg), which reproduces the lengths only to 52 um: it needs ik_tolerance_m >= '
              '5.5e-5 to pass the self-test; start-up only: the self-test vouches for it',
              (0, 3), read_only=True),
        Param('ik_tolerance_m', 2.0e-5, 'the published pose\'s IK reproduces the input lengths '
              'within this, per piston [m]; lengths further than this from every reachable pose '
              'are refused before the network runs. 20 um = 4 sigma of the sensors\' 5 um rms '
              'noise; safety limit', (0.0, 1.0e-3), tighten_only=True),
        Param('angle_tolerance_rad', 0.0087, 'the joints travel this far past their ranges '
              '(hinge stops; the simulator\'s are 0.2 deg out): poses out to 0.5 deg are real and '
              'published, none further [rad]; safety limit', (0.0, 0.1), tighten_only=True),
        Param('self_test_max_error_rad', 0.0044, 'start-up self-test: the network\'s worst '
              'error on the 1-degree grid and between its nodes, against the exact IK, must not '
              'exceed this [rad] (0.25 deg; the shipped model: 0.229 deg), or fk_node refuses '
              'to start', (0.0, 0.1), read_only=True),
        Param('onnx_threads', 1, 'onnxruntime intra-op threads (1 = no thread pool, lowest '
              'latency)', (1, 8), read_only=True),
    ]


class FkSolver:
    """One vouched-for pose per sample from ``network`` (an ``elbow_fk.network`` runtime:
    ``network(lengths (N, 2)) -> angles (N, 2)`` and ``network.pose(l1, l2) -> (theta,
    phi)``), refined by ``refinement_steps`` guarded Newton steps on ``geometry``.

    The constructor runs the self-test (``self_test``): ModelError if the network fails
    it. ``configure()`` re-reads ``params`` (a mapping of ``fk_params`` values); call it
    after a run-time change (the node does)."""

    def __init__(self, geometry: kinematics.Geometry, network, params):
        self.geometry = geometry
        self.network = network
        self.params = params
        self.kinematics = kinematics.ScalarKinematics(geometry)
        # built once, for the start-up tolerances: at run time both may only be tightened
        widen, margin = float(params['angle_tolerance_rad']), float(params['ik_tolerance_m'])
        check_geometry(geometry, widen)
        self.reachable = ReachableSet(geometry, widen, margin)
        self.configure()
        self.self_test = self_test(self, params['self_test_max_error_rad'])

    def configure(self) -> None:
        """Take the current ``params``. A tightened ``ik_tolerance_m`` applies to admission
        and the IK check at once; a tightened ``angle_tolerance_rad`` to the box the poses
        are kept in, so the IK check refuses (``ik_mismatch``) what lies between the new
        ranges' image and the start-up one, which admission keeps (rebuilding it would
        stall the node for ~50 ms). Loosening either is refused (ValueError)."""
        params = self.params
        widen = float(params['angle_tolerance_rad'])
        margin = float(params['ik_tolerance_m'])
        if margin > self.reachable.max_margin_m or widen > self.reachable.widen_rad:
            raise ValueError(f'ik_tolerance_m {margin:g} and angle_tolerance_rad {widen:g} may not '
                             f'exceed their start-up values {self.reachable.max_margin_m:g}, '
                             f'{self.reachable.widen_rad:g}: they are tighten-only')
        (t_lo, t_hi), (p_lo, p_hi) = self.geometry.theta_limits, self.geometry.phi_limits
        self.box = (t_lo - widen, t_hi + widen, p_lo - widen, p_hi + widen)
        self.steps = int(params['refinement_steps'])
        self.tolerance = margin
        self._contains = self.reachable.contains
        self._refine = self.kinematics.refine
        self._pose = self.network.pose

    def solve(self, l1: float, l2: float) -> tuple[float, float, str | None]:
        """(theta, phi, None), or (nan, nan, reason): see the module docstring."""
        if not (math.isfinite(l1) and math.isfinite(l2)):
            return math.nan, math.nan, 'non_finite'
        tolerance = self.tolerance
        if not self._contains(l1, l2, tolerance):
            return math.nan, math.nan, 'outside_workspace'
        theta, phi = self._pose(l1, l2)
        theta, phi, residual = self._refine(l1, l2, theta, phi, self.steps, self.box)
        if not residual <= tolerance:  # also refuses a NaN residual
            return math.nan, math.nan, 'ik_mismatch'
        return theta, phi, None

    def residual(self, l1: float, l2: float, theta: float, phi: float) -> float:
        """max |IK(theta, phi) - (l1, l2)| [m]: the check every published pose passed."""
        f1, f2 = self.kinematics.lengths(theta, phi)
        return max(abs(f1 - l1), abs(f2 - l2))


_checked_widening: dict[str, float] = {}  # geometry -> the widest ranges found one-to-one


def check_geometry(geometry: kinematics.Geometry, widen_rad: float) -> None:
    """GeometryError unless the IK is one-to-one over the joint ranges widened by
    ``widen_rad`` (so each length pair of the reachable set has one pose). Remembers what
    it has checked: fk_node calls it before loading the model (a bad geometry is the first
    thing to report), the solver again when it builds its reachable set."""
    key = json.dumps(geometry.to_dict())
    if _checked_widening.get(key, -1.0) >= widen_rad:
        return
    (t_lo, t_hi), (p_lo, p_hi) = geometry.theta_limits, geometry.phi_limits
    kinematics.check_workspace(kinematics.Geometry(
        geometry.platform_points, geometry.base_points, geometry.rest_length,
        (t_lo - widen_rad, t_hi + widen_rad), (p_lo - widen_rad, p_hi + widen_rad),
        source=geometry.source))
    _checked_widening[key] = float(widen_rad)


def self_test_poses(geom: kinematics.Geometry) -> dict[str, np.ndarray]:
    """The self-test's poses: the paper's 1-degree grid (every edge and corner included) and
    the poses half a degree off it in both angles (never seen in training)."""
    grid = kinematics.workspace_grid(geom, DEG)
    step = DEG
    t = np.arange(geom.theta_limits[0] + step / 2, geom.theta_limits[1], step)
    p = np.arange(geom.phi_limits[0] + step / 2, geom.phi_limits[1], step)
    tt, pp = np.meshgrid(t, p, indexing='ij')
    return {'grid': grid, 'offgrid': np.stack([tt.ravel(), pp.ravel()], -1)}


def self_test(solver: FkSolver, max_error_rad: float) -> dict:
    """Run the network on the self-test poses against the exact IK, then the whole solver
    (``_solver_check``). ModelError (one line) if the network gives a non-finite output,
    its worst error exceeds ``max_error_rad``, it is worse than its metadata claims, or the
    solver refuses a reachable pose or misplaces one. Returns the figures (diagnostics)."""
    geom, net = solver.geometry, solver.network
    name = getattr(net, 'path', 'the network')
    worst = {}
    for label, poses in self_test_poses(geom).items():
        lengths = kinematics.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
        with np.errstate(invalid='ignore'):
            err = np.abs(np.asarray(net(lengths), float) - poses)
        bad = ~np.all(np.isfinite(err), axis=-1)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ModelError(
                f'{name}: self-test: the network gives a non-finite pose for {np.count_nonzero(bad)} '
                f'of {len(poses)} workspace poses (first: theta {poses[i, 0] / DEG:.1f}, phi '
                f'{poses[i, 1] / DEG:.1f} deg)')
        i = int(np.argmax(err.max(-1)))
        worst[label] = (float(err.max()), poses[i])
    error, pose = max(worst.values(), key=lambda v: v[0])
    if not error <= max_error_rad:
        raise ModelError(
            f'{name}: self-test: the network\'s worst error is {error / DEG:.3f} deg (at theta '
            f'{pose[0] / DEG:.1f}, phi {pose[1] / DEG:.1f} deg), above self_test_max_error_rad '
            f'{max_error_rad:g} ({max_error_rad / DEG:.3f} deg)')
    metadata = getattr(net, 'metadata', {}) or {}
    for label, key in (('grid', 'accuracy_grid'), ('offgrid', 'accuracy_offgrid')):
        claimed = (metadata.get(key) or {}).get('max_abs_error_deg')
        measured = worst[label][0] / DEG
        # the same poses, model and float64 arithmetic: only rounding may differ
        if claimed is not None and measured > float(claimed) * (1 + 1e-6) + 1e-9:
            raise ModelError(
                f'{name}: self-test: its metadata claims a worst error of {float(claimed):.4f} deg '
                f'on the {label.replace("offgrid", "off-grid")} poses, measured '
                f'{measured:.4f} deg: the metadata does not describe this model')
    pipeline = _solver_check(solver, max_error_rad)
    return {'network_max_error_deg': error / DEG, 'grid_max_error_deg': worst['grid'][0] / DEG,
            'offgrid_max_error_deg': worst['offgrid'][0] / DEG, **pipeline}


def _solver_check(solver: FkSolver, max_error_rad: float) -> dict:
    """``solve`` (the node's path) on a 5-degree grid and the edges and corners of the joint
    ranges (1-degree spacing), and on the edges of the ranges widened by the angle
    tolerance: every pose published; within ``max_error_rad`` inside the joint ranges (the
    network's domain; past them, in the hinge overtravel, the IK check alone vouches)."""
    geom = solver.geometry
    t_lo, t_hi, p_lo, p_hi = solver.box
    (th_lo, th_hi), (ph_lo, ph_hi) = geom.theta_limits, geom.phi_limits

    def edges(a, b, c, d):
        t = np.linspace(a, b, int(round((b - a) / DEG)) + 1)
        p = np.linspace(c, d, int(round((d - c) / DEG)) + 1)
        return np.concatenate([np.stack([t, np.full_like(t, c)], -1), np.stack([t, np.full_like(t, d)], -1),
                               np.stack([np.full_like(p, a), p], -1), np.stack([np.full_like(p, b), p], -1)])

    nominal = np.concatenate([kinematics.workspace_grid(geom, 5 * DEG), edges(th_lo, th_hi, ph_lo, ph_hi)])
    widened = edges(t_lo, t_hi, p_lo, p_hi)
    name = getattr(solver.network, 'path', 'the network')
    worst, worst_residual, refused = {}, 0.0, []
    for label, poses in (('nominal', nominal), ('widened', widened)):
        lengths = kinematics.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
        worst[label] = 0.0
        for (theta, phi), (l1, l2) in zip(poses.tolist(), lengths.tolist()):
            got_theta, got_phi, reason = solver.solve(l1, l2)
            if reason is not None:
                guess = solver.network.pose(l1, l2)
                residual = solver.kinematics.refine(l1, l2, *guess, solver.steps, solver.box)[2]
                refused.append((residual, theta, phi, reason))
                continue
            worst[label] = max(worst[label], abs(got_theta - theta), abs(got_phi - phi))
            worst_residual = max(worst_residual, solver.residual(l1, l2, got_theta, got_phi))
    count = len(nominal) + len(widened)
    if refused:
        residual, theta, phi, reason = max(refused)
        raise ModelError(
            f'{name}: self-test: with refinement_steps {solver.steps} and ik_tolerance_m '
            f'{solver.tolerance:g} the solver refuses {len(refused)} of {count} reachable poses '
            f'({reason}; worst at theta {theta / DEG:.1f}, phi {phi / DEG:.1f} deg, residual '
            f'{residual * 1e6:.1f} um); use more refinement_steps or a larger ik_tolerance_m')
    if worst['nominal'] > max_error_rad:
        raise ModelError(
            f'{name}: self-test: the solver\'s worst error on {len(nominal)} poses of the joint '
            f'ranges is {worst["nominal"] / DEG:.4f} deg, above self_test_max_error_rad '
            f'{max_error_rad:g} ({max_error_rad / DEG:.3f} deg)')
    return {'solver_poses': count, 'solver_max_error_deg': worst['nominal'] / DEG,
            'solver_max_error_overtravel_deg': worst['widened'] / DEG,
            'solver_max_residual_m': worst_residual}
