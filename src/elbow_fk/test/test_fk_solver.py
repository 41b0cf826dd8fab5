"""FkSolver, the core of fk_node: every published pose passes the exact IK check; unreachable
lengths are never published (under every refinement_steps); reachable poses at the edges
and corners always are; the start-up self-test refuses bad models (issue 11)."""

import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_common.params import defaults
from elbow_fk import kinematics as kin
from elbow_fk import network
from elbow_fk.fk_solver import FkSolver, fk_params, self_test_poses

from model_files import write_model
from reach_oracle import DEG, ReachOracle

GEOM = kin.Geometry.from_yaml()
SHIPPED = defaults(fk_params())
TOL = SHIPPED['ik_tolerance_m']
WIDEN = SHIPPED['angle_tolerance_rad']
#: refinement_steps 0 needs a looser IK tolerance to start: the network alone reproduces the
#: widened corners' lengths only to 52 um (the self-test refuses it at 20 um)
STEPS0_TOL = 5.5e-5
SETTINGS = {0: {'refinement_steps': 0, 'ik_tolerance_m': STEPS0_TOL}, 1: {},
            2: {'refinement_steps': 2}, 3: {'refinement_steps': 3}}


@pytest.fixture(scope='module')
def net():
    return network.OnnxForwardKinematics(geometry=GEOM)


@pytest.fixture(scope='module')
def solvers(net):
    return {steps: FkSolver(GEOM, net, {**SHIPPED, **extra}) for steps, extra in SETTINGS.items()}


@pytest.fixture(scope='module')
def oracle():
    return ReachOracle(GEOM, WIDEN)


def published(solver, lengths):
    out = np.array([solver.solve(l1, l2) for l1, l2 in np.asarray(lengths).tolist()], dtype=object)
    ok = np.array([r is None for r in out[:, 2]])
    return ok, out[:, :2].astype(float), list(out[:, 2])


# --------------------------------------------------------------------- the shipped defaults

def test_shipped_defaults():
    assert SHIPPED['refinement_steps'] == 1
    assert TOL == 2.0e-5 and WIDEN == 0.0087
    assert SHIPPED['self_test_max_error_rad'] == 0.0044
    spec = {p.name: p for p in fk_params()}
    for safety in ('ik_tolerance_m', 'angle_tolerance_rad'):
        assert spec[safety].tighten_only
    for start_up in ('refinement_steps', 'self_test_max_error_rad', 'model_path'):
        assert spec[start_up].read_only


def test_the_self_test_limit_follows_from_the_shipped_model():
    grid = network.load_metadata(network.DEFAULT_MODEL)['accuracy_grid']['max_abs_error_deg']
    limit = SHIPPED['self_test_max_error_rad'] / DEG
    assert grid < limit < 1.1 * grid + 0.01 and limit < 0.35  # the paper's worst case


# ------------------------------------------------------------------- unreachable: refused

def test_the_issue_example_is_refused(solvers):
    for steps, solver in solvers.items():
        assert solver.solve(-5.22e-3, 39.87e-3)[2] == 'outside_workspace', steps


@pytest.fixture(scope='module')
def length_grid(oracle):
    l1, l2 = np.meshgrid(np.arange(-0.015, 0.080, 0.0005), np.arange(-0.015, 0.080, 0.0005))
    lengths = np.stack([l1.ravel(), l2.ravel()], -1)
    return lengths, oracle.distance_outside(lengths)


@pytest.mark.parametrize('steps', sorted(SETTINGS))
def test_no_unreachable_pair_of_a_grid_is_published(solvers, length_grid, steps):
    solver = solvers[steps]
    lengths, outside = length_grid
    ok, _, reasons = published(solver, lengths)
    unreachable = outside > solver.tolerance + 2e-6
    assert np.count_nonzero(unreachable) > 20000
    assert not np.any(ok & unreachable)
    assert {reasons[i] for i in np.flatnonzero(unreachable)} <= {'outside_workspace', 'ik_mismatch'}


def _outward(points):
    tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], -1)
    return normal / np.linalg.norm(normal, axis=1, keepdims=True)


@pytest.fixture(scope='module')
def nominal():
    return ReachOracle(GEOM, 0.0)


@functools.lru_cache
def _points_outside(oracle, nominal, offset):
    """Points ``offset`` outside the joint ranges' image along its normals (corners left
    out, where a normal does not give that distance), and their distance to the set the
    solver admits (the widened ranges' image)."""
    b = nominal.boundary[::25]
    normal = _outward(b)
    points = np.concatenate([b + offset * normal, b - offset * normal])  # either orientation
    points = points[nominal.distance_outside(points) >= 0.999 * offset]  # the outer side
    assert len(points) > 0.9 * len(b)
    return points, oracle.distance_outside(points)


@pytest.mark.parametrize('steps', sorted(SETTINGS))
@pytest.mark.parametrize('offset', [0.5e-3, 1e-3, 2e-3, 5e-3])
def test_pairs_just_outside_the_workspace_boundary_are_refused(solvers, oracle, nominal, steps, offset):
    """0.5-5 mm outside the IK image of the joint ranges (not widened), all round it. The
    widened ranges' image reaches at most 0.44 mm beyond it (at 0.5 deg of overtravel), so
    these are unreachable for every tolerance the self-test lets start (<= 56 um here)."""
    points, outside = _points_outside(oracle, nominal, offset)
    assert np.all(outside > solvers[steps].tolerance)
    ok, _, _ = published(solvers[steps], points)
    assert not np.any(ok), (steps, offset)


@pytest.mark.parametrize('steps', sorted(SETTINGS))
def test_pairs_just_beyond_the_reachable_set_are_refused(solvers, oracle, steps):
    """The set the solver admits is the widened ranges' image, within the IK tolerance:
    a few micrometres further is refused, all round it."""
    solver = solvers[steps]
    points, outside = _points_outside(oracle, oracle, solver.tolerance + 3e-6)
    beyond = outside > solver.tolerance + 1e-6
    assert np.count_nonzero(beyond) > 0.9 * len(points)
    ok, _, _ = published(solver, points[beyond])
    assert not np.any(ok), steps


# ------------------------------------------------------------------- reachable: published

def _edge_poses(widen, inset=0.0, step=0.25 * DEG):
    (t0, t1), (p0, p1) = GEOM.theta_limits, GEOM.phi_limits
    t0, t1, p0, p1 = t0 - widen + inset, t1 + widen - inset, p0 - widen + inset, p1 + widen - inset
    t, p = np.arange(t0, t1 + 1e-12, step), np.arange(p0, p1 + 1e-12, step)
    return np.concatenate([np.stack([t, np.full_like(t, p0)], -1), np.stack([t, np.full_like(t, p1)], -1),
                           np.stack([np.full_like(p, t0), p], -1), np.stack([np.full_like(p, t1), p], -1),
                           [[t0, p0], [t0, p1], [t1, p0], [t1, p1]]])


@pytest.mark.parametrize('steps', sorted(SETTINGS))
@pytest.mark.parametrize('where', ['joint ranges', '0.01 deg inside', 'hinge stops (0.2 deg out)',
                                   'widened ranges'])
def test_reachable_poses_at_the_edges_and_corners_are_published(solvers, steps, where):
    widen, inset = {'joint ranges': (0.0, 0.0), '0.01 deg inside': (0.0, 0.01 * DEG),
                    'hinge stops (0.2 deg out)': (0.2 * DEG, 0.0), 'widened ranges': (WIDEN, 0.0)}[where]
    solver = solvers[steps]
    poses = _edge_poses(widen, inset)
    lengths = kin.inverse_kinematics(GEOM, poses[:, 0], poses[:, 1])
    ok, angles, reasons = published(solver, lengths)
    assert np.all(ok), {r for r in reasons if r}
    residual = np.abs(kin.inverse_kinematics(GEOM, angles[:, 0], angles[:, 1]) - lengths).max(-1)
    assert np.all(residual <= solver.tolerance)
    error = np.abs(angles - poses).max()
    bound = {0: 0.32 * DEG, 1: 0.004 * DEG, 2: 1e-6 * DEG, 3: 1e-9 * DEG}[steps]
    assert error <= bound
    t0, t1, p0, p1 = solver.box
    assert np.all((angles[:, 0] >= t0) & (angles[:, 0] <= t1) & (angles[:, 1] >= p0) & (angles[:, 1] <= p1))


@pytest.mark.parametrize('steps', [1, 2, 3])
def test_every_reachable_pair_of_the_grid_is_published(solvers, length_grid, steps):
    """With at least one Newton step nothing reachable is refused (the network alone is
    refused where its own residual exceeds the tolerance: refinement_steps 0)."""
    lengths, outside = length_grid
    inside = outside == 0.0
    ok, angles, _ = published(solvers[steps], lengths[inside])
    assert np.all(ok)
    truth = kin.forward_kinematics(GEOM, lengths[inside], workspace_tol=WIDEN + 1e-9)
    assert np.abs(angles - truth).max() < {1: 0.01, 2: 1e-5, 3: 1e-9}[steps] * DEG


def test_sensor_noise_at_the_hinge_stops_is_published(solvers):
    """The arm resting on a hinge stop (0.2 deg out) with the simulator's noise and quantum."""
    rng = np.random.default_rng(5)
    poses = _edge_poses(0.2 * DEG, step=2 * DEG)
    lengths = kin.inverse_kinematics(GEOM, poses[:, 0], poses[:, 1])
    noisy = np.round((lengths[:, None, :] + rng.normal(0, 5e-6, (len(lengths), 20, 2))) / 2e-6) * 2e-6
    for steps in (1, 2, 3):
        ok, _, _ = published(solvers[steps], noisy.reshape(-1, 2))
        assert np.all(ok), steps


# ----------------------------------------------------------------- every published pose

@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(-0.02, 0.09), st.floats(-0.02, 0.09), st.sampled_from(sorted(SETTINGS)))
def test_every_published_pose_passes_the_exact_ik_check(solvers, l1, l2, steps):
    solver = solvers[steps]
    theta, phi, reason = solver.solve(l1, l2)
    if reason is None:
        f1, f2 = kin.inverse_kinematics(GEOM, theta, phi)
        assert max(abs(f1 - l1), abs(f2 - l2)) <= solver.tolerance
        t0, t1, p0, p1 = solver.box
        assert t0 <= theta <= t1 and p0 <= phi <= p1
    else:
        assert math.isnan(theta) and math.isnan(phi)
        assert reason in ('outside_workspace', 'ik_mismatch')


@pytest.mark.parametrize('bad', [(math.nan, 0.03), (0.03, math.inf), (-math.inf, math.nan)])
def test_non_finite_lengths(solvers, bad):
    for solver in solvers.values():
        theta, phi, reason = solver.solve(*bad)
        assert reason == 'non_finite' and math.isnan(theta) and math.isnan(phi)


def test_a_wrong_guess_is_refused_not_published(net):
    """A network that answers a pose 5 degrees off: one step cannot repair it to 20 um, so
    the sample is refused (ik_mismatch); three steps can."""

    class Off:
        path, metadata = 'off-by-5-degrees', {}

        def __call__(self, lengths):
            return net(lengths)

        def pose(self, l1, l2):
            theta, phi = net.pose(l1, l2)
            return theta + 5 * DEG, phi - 5 * DEG

    solver = FkSolver(GEOM, net, SHIPPED)
    solver.network = Off()  # past the self-test: what a network that went wrong would do
    solver.configure()
    l1, l2 = kin.inverse_kinematics(GEOM, 0.3, 0.8).tolist()
    assert solver.solve(l1, l2)[2] == 'ik_mismatch'
    solver.params = {**SHIPPED, 'refinement_steps': 3}
    solver.configure()
    theta, phi, reason = solver.solve(l1, l2)
    assert reason is None and abs(theta - 0.3) < 1e-9 and abs(phi - 0.8) < 1e-9


# ------------------------------------------------------------------ run-time tightening

def test_tightened_tolerances_apply_at_once(net):
    params = dict(SHIPPED)
    solver = FkSolver(GEOM, net, params)
    corner = kin.inverse_kinematics(GEOM, GEOM.theta_limits[1] + 0.3 * DEG, GEOM.phi_limits[0] - 0.3 * DEG)
    assert solver.solve(*corner.tolist())[2] is None
    params['angle_tolerance_rad'] = 0.2 * DEG  # the pose is now past the joints' travel
    solver.configure()
    theta, phi, reason = solver.solve(*corner.tolist())
    assert reason == 'ik_mismatch'  # admission keeps the start-up set; the IK check refuses it
    ok, angles, _ = published(solver, kin.inverse_kinematics(GEOM, *_edge_poses(0.2 * DEG).T))
    assert np.all(ok)  # the new limits themselves still published
    assert np.all(angles[:, 1] >= GEOM.phi_limits[0] - 0.2 * DEG)
    just_out = kin.inverse_kinematics(GEOM, 0.0, -0.2 * DEG - 0.01 * DEG)  # ~5 um beyond
    assert solver.solve(*just_out.tolist())[2] is None
    params['ik_tolerance_m'] = 1e-6
    solver.configure()
    assert solver.solve(*just_out.tolist())[2] == 'ik_mismatch'
    far_out = kin.inverse_kinematics(GEOM, 0.0, -WIDEN - 0.01 * DEG)  # beyond the start-up set too
    assert solver.solve(*far_out.tolist())[2] == 'outside_workspace'
    for loosened in ({'ik_tolerance_m': 2 * TOL}, {'angle_tolerance_rad': 2 * WIDEN}):
        solver.params = {**params, **loosened}
        with pytest.raises(ValueError, match='tighten-only'):
            solver.configure()


@pytest.mark.parametrize('steps', [0, 1])
def test_tightened_angle_tolerance_refuses_everything_beyond_the_new_ranges(net, oracle, steps):
    params = {**SHIPPED, **SETTINGS[steps]}
    solver = FkSolver(GEOM, net, params)
    params['angle_tolerance_rad'] = 0.2 * DEG
    solver.configure()
    tight = ReachOracle(GEOM, 0.2 * DEG)
    points, outside = _points_outside(tight, tight, solver.tolerance * math.sqrt(2) + 3e-6)
    ok, _, reasons = published(solver, points[outside > solver.tolerance * math.sqrt(2) + 1e-6])
    assert not np.any(ok) and set(reasons) <= {'ik_mismatch', 'outside_workspace'}


# ----------------------------------------------------------------- start-up self-test

def test_self_test_figures_of_the_shipped_model(solvers):
    figures = solvers[1].self_test
    meta = network.load_metadata(network.DEFAULT_MODEL)
    assert figures['grid_max_error_deg'] == pytest.approx(meta['accuracy_grid']['max_abs_error_deg'], abs=1e-9)
    assert figures['offgrid_max_error_deg'] == pytest.approx(meta['accuracy_offgrid']['max_abs_error_deg'], abs=1e-9)
    assert figures['solver_max_error_deg'] < 0.002 and figures['solver_max_residual_m'] < 1e-6
    poses = self_test_poses(GEOM)
    assert len(poses['grid']) == 12831 and len(poses['offgrid']) == 12600


@pytest.mark.parametrize('kind, message', [
    ('nan', 'non-finite pose'),
    ('four_neurons', 'worst error is .* above self_test_max_error_rad'),
    ('lying_metadata', 'metadata claims a worst error of 0.0100 deg'),
])
def test_the_self_test_refuses_a_bad_model(tmp_path, kind, message):
    path = write_model(tmp_path, kind)
    net = network.OnnxForwardKinematics(path, geometry=GEOM)
    with pytest.raises(network.ModelError, match=message) as info:
        FkSolver(GEOM, net, SHIPPED)
    assert str(path) in str(info.value) and '\n' not in str(info.value)


def test_the_self_test_limit_is_a_parameter(net):
    with pytest.raises(network.ModelError, match='above self_test_max_error_rad 0.002'):
        FkSolver(GEOM, net, {**SHIPPED, 'self_test_max_error_rad': 0.002})
    accurate = network.OnnxForwardKinematics(network.ACCURATE_MODEL, geometry=GEOM)
    assert FkSolver(GEOM, accurate, {**SHIPPED, 'self_test_max_error_rad': 0.002}).self_test[
        'network_max_error_deg'] < 0.1


def test_refinement_steps_0_needs_a_looser_ik_tolerance(net):
    with pytest.raises(network.ModelError, match=r'refinement_steps 0 and ik_tolerance_m 2e-05 the '
                                                 r'solver refuses .* residual 52\.0 um'):
        FkSolver(GEOM, net, {**SHIPPED, 'refinement_steps': 0})


def test_from_the_network_the_guarded_step_is_the_plain_newton_step(solvers, net):
    poses = kin.workspace_grid(GEOM)
    lengths = kin.inverse_kinematics(GEOM, poses[:, 0], poses[:, 1])
    plain = kin.newton_step(GEOM, lengths, net(lengths))
    t0, t1, p0, p1 = solvers[1].box
    inside = (plain[:, 0] >= t0) & (plain[:, 0] <= t1) & (plain[:, 1] >= p0) & (plain[:, 1] <= p1)
    assert np.count_nonzero(inside) > 0.99 * len(poses)
    ok, angles, _ = published(solvers[1], lengths[inside])
    assert np.all(ok)
    np.testing.assert_allclose(angles, plain[inside], rtol=0, atol=1e-13)
