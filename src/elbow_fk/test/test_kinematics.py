"""Kinematics of the elbow mechanism: paper Table 4, workspace, Jacobian, exact FK, the
plain-float paths fk_node runs (ScalarKinematics)."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from elbow_fk import kinematics as kin
from elbow_fk.kinematics import Geometry, GeometryError, UnreachableLengthsError

DEG = np.pi / 180.0

# Paper Table 4: (theta, phi) deg -> (L1, L2) mm, printed to 0.01 mm.
TABLE_4 = [
    ((45.0, 60.0), (34.97, 15.63)),
    ((13.0, 82.0), (17.03, 11.81)),
    ((-43.0, 25.0), (40.14, 56.76)),
    ((1.0, 50.0), (34.09, 33.63)),
    ((50.0, 1.0), (69.03, 54.16)),
]


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


@pytest.fixture(scope='module')
def grid(geom):
    poses = kin.workspace_grid(geom)
    return poses, kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


# --- inverse kinematics --------------------------------------------------------------

@pytest.mark.parametrize('pose_deg, lengths_mm', TABLE_4)
def test_table_4_elongations(geom, pose_deg, lengths_mm):
    lengths = kin.inverse_kinematics(geom, *np.radians(pose_deg))
    np.testing.assert_allclose(lengths * 1e3, lengths_mm, atol=0.01)


def test_expanded_ik_matches_rotation_matrix_form(geom):
    rng = np.random.default_rng(1)
    poses = rng.uniform(-3.0, 3.0, (500, 2))
    links, rot = kin.link_vectors(geom, poses[:, 0], poses[:, 1])
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape),
                               atol=1e-14)
    reference = np.linalg.norm(links, axis=-1) - geom.rest_length
    np.testing.assert_allclose(kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1]), reference,
                               rtol=0, atol=1e-15)


def test_elongation_range_over_workspace(geom, grid):
    _, lengths = grid
    assert lengths.shape == (141 * 91, 2)
    np.testing.assert_allclose([lengths.min() * 1e3, lengths.max() * 1e3], [-5.84, 69.97], atol=0.01)
    info = kin.check_workspace(geom)
    np.testing.assert_allclose(info['length_min'] * 1e3, [-5.84, -5.84], atol=0.01)
    np.testing.assert_allclose(info['length_max'] * 1e3, [69.97, 69.97], atol=0.01)


def test_jacobian_matches_finite_differences(geom):
    rng = np.random.default_rng(2)
    poses = rng.uniform([-70 * DEG, 0.0], [70 * DEG, 90 * DEG], (200, 2))
    h = 1e-6
    jac = kin.jacobian(geom, poses[:, 0], poses[:, 1])
    assert jac.shape == (200, 2, 2)
    for k in range(2):
        dp = np.zeros(2)
        dp[k] = h
        up = kin.inverse_kinematics(geom, *(poses + dp).T)
        down = kin.inverse_kinematics(geom, *(poses - dp).T)
        np.testing.assert_allclose(jac[:, :, k], (up - down) / (2 * h), rtol=0, atol=1e-9)


def test_one_to_one_over_workspace(geom, grid):
    poses, _ = grid
    fine = kin.workspace_grid(geom, 0.25 * DEG)
    det = np.linalg.det(kin.jacobian(geom, fine[:, 0], fine[:, 1]))
    assert np.all(det < 0) or np.all(det > 0)
    assert np.min(np.abs(det)) > 1e-3 * np.max(np.abs(det))   # far from singular
    assert kin.check_workspace(geom)['jacobian_det_sign'] == int(np.sign(det[0]))
    # mirror symmetry: l1(theta, phi) = l2(-theta, phi)
    ik = kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    mirrored = kin.inverse_kinematics(geom, -poses[:, 0], poses[:, 1])
    np.testing.assert_allclose(ik, mirrored[:, ::-1], rtol=0, atol=1e-15)


# --- exact forward kinematics ---------------------------------------------------------

def test_newton_converges_from_centre_on_grid(geom, grid):
    poses, lengths = grid
    result = kin.newton_solve(geom, lengths)            # default start: workspace centre
    assert np.all(result.converged)
    assert result.iterations.max() <= 8
    assert result.residual.max() < 1e-15
    np.testing.assert_allclose(result.angles, poses, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.forward_kinematics(geom, lengths), poses, rtol=0, atol=1e-12)


def test_closed_form_equals_newton_on_grid(geom, grid):
    poses, lengths = grid
    closed = kin.forward_kinematics_closed_form(geom, lengths)
    newton = kin.forward_kinematics(geom, lengths)
    np.testing.assert_allclose(closed, newton, rtol=0, atol=1e-9)
    np.testing.assert_allclose(closed, poses, rtol=0, atol=1e-11)
    raw = kin.forward_kinematics_closed_form(geom, lengths, polish=False)
    np.testing.assert_allclose(raw, poses, rtol=0, atol=1e-9)


def test_closed_form_polynomial_has_degree_8_and_one_root_in_workspace(geom, grid):
    poses, lengths = grid
    coeffs = kin.closed_form_polynomial(geom, lengths[::50])
    assert coeffs.shape == (len(lengths[::50]), 9)
    assert np.all(np.abs(coeffs[:, 0]) > 1e-6 * np.max(np.abs(coeffs), axis=-1))
    t_true = np.tan(poses[::50, 1] / 2)                   # in [0, 1]: the true pose is a root
    value = np.array([np.polyval(c, t) for c, t in zip(coeffs, t_true)])
    assert np.all(np.abs(value) < 1e-12 * np.max(np.abs(coeffs), axis=-1))
    # every real root is a genuine pose (a theta reproduces both elongations) unless Dc or
    # Ds vanishes there (cos or sin of theta is 0/0: theta = 0 has a spurious double root
    # at Ds = 0, phi ~ 125 deg); exactly one lies in the workspace. Dc, Ds from the
    # geometry as in the derivation (kinematics.py): w = by cos(phi) + bz sin(phi),
    # Dc = q p + py w, Ds = p w - q py, with P1 = (p, py, pz), B1 = (q, by, bz).
    (p, py, _), (q, by, bz) = _GEOM.platform_points[0], _GEOM.base_points[0]
    in_workspace = []
    thetas = np.linspace(-np.pi, np.pi, 3601)
    for c, l in zip(coeffs, lengths[::50]):
        roots = np.roots(c)
        count = 0
        for t in roots[np.abs(roots.imag) < 1e-9].real:
            phi = 2 * np.arctan(t)
            w = by * np.cos(phi) + bz * np.sin(phi)
            if min(abs(q * p + py * w), abs(p * w - q * py)) < 1e-8:
                assert not _GEOM.in_workspace(0.0, phi, 1 * DEG)
                continue
            res = np.abs(kin.inverse_kinematics(_GEOM, thetas, np.full_like(thetas, phi)) - l).max(-1)
            fine = thetas[np.argmin(res)] + np.linspace(-0.2, 0.2, 4001) * DEG
            res = np.abs(kin.inverse_kinematics(_GEOM, fine, np.full_like(fine, phi)) - l).max(-1)
            theta = fine[np.argmin(res)]
            assert res.min() < 1e-6                        # a genuine pose (to the scan step)
            count += bool(_GEOM.in_workspace(theta, phi, 0.2 * DEG))
        in_workspace.append(count)
    assert set(in_workspace) == {1}


def test_closed_form_derivation_symbolic():
    sp = pytest.importorskip('sympy')
    th, ph, t = sp.symbols('theta phi t', real=True)
    p, py, pz, q, by, bz, s, d = sp.symbols('p p_y p_z q b_y b_z S D', real=True)
    rot = sp.Matrix([[sp.cos(th), -sp.sin(th), 0],
                     [sp.sin(th) * sp.cos(ph), sp.cos(th) * sp.cos(ph), -sp.sin(ph)],
                     [sp.sin(th) * sp.sin(ph), sp.cos(th) * sp.sin(ph), sp.cos(ph)]])
    k1 = (sp.Matrix([[q, by, bz]]) * rot * sp.Matrix([p, py, pz]))[0]
    k2 = (sp.Matrix([[-q, by, bz]]) * rot * sp.Matrix([-p, py, pz]))[0]
    w = by * sp.cos(ph) + bz * sp.sin(ph)
    dc, ds, n0 = q * p + py * w, p * w - q * py, pz * (bz * sp.cos(ph) - by * sp.sin(ph))
    assert sp.simplify((k1 + k2) / 2 - (sp.cos(th) * dc + n0)) == 0
    assert sp.simplify((k1 - k2) / 2 - sp.sin(th) * ds) == 0
    f = (s - n0) ** 2 * ds ** 2 + d ** 2 * dc ** 2 - dc ** 2 * ds ** 2
    f = f.subs({sp.cos(ph): (1 - t ** 2) / (1 + t ** 2), sp.sin(ph): 2 * t / (1 + t ** 2)})
    num = sp.expand(sp.cancel(f * (1 + t ** 2) ** 4))
    assert sp.Poly(num, t).degree() == 8


def test_single_pose_paths_match_batch(geom):
    rng = np.random.default_rng(3)
    poses = rng.uniform([-70 * DEG, 0.0], [70 * DEG, 90 * DEG], (50, 2))
    lengths = kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        batch = solver(geom, lengths)
        single = np.array([solver(geom, l) for l in lengths])
        assert single.shape == (50, 2)
        np.testing.assert_allclose(single, batch, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch, poses, rtol=0, atol=1e-11)
    # any leading shape
    shaped = kin.forward_kinematics(geom, lengths.reshape(5, 10, 2))
    np.testing.assert_allclose(shaped.reshape(50, 2), poses, atol=1e-11)


@pytest.mark.parametrize('initial_deg', [(0.0, 0.0), (-60.0, 5.0), (172.0, 0.0), (0.0, 172.0),
                                         (np.nan, 0.0)])
def test_poor_initial_guess_still_finds_the_workspace_pose(geom, initial_deg):
    # from (172, 0) deg Newton converges to another pose with the same elongations
    # (theta ~ 255 deg, phi ~ 164 deg); it must be rejected and the solver retried
    pose = np.radians([60.0, 85.0])
    lengths = kin.inverse_kinematics(geom, *pose)
    initial = np.radians(initial_deg)
    np.testing.assert_allclose(kin.forward_kinematics(geom, lengths, initial=initial), pose, atol=1e-12)
    batch = kin.forward_kinematics(geom, np.array([lengths, lengths]), initial=initial)
    np.testing.assert_allclose(batch, [pose, pose], atol=1e-12)


def test_newton_step_refines_and_isolates_singular_samples(geom):
    pose = np.radians([20.0, 40.0])
    lengths = kin.inverse_kinematics(geom, *pose)
    guess = pose + np.radians([0.3, -0.3])
    one = kin.newton_step(geom, lengths, guess)
    two = kin.newton_step(geom, lengths, one)
    assert np.abs(one - pose).max() < 1e-4 and np.abs(two - pose).max() < 1e-9
    batch = kin.newton_step(geom, lengths, np.array([guess, [np.nan, 0.5]]))
    np.testing.assert_allclose(batch[0], one, atol=1e-15)
    assert np.all(np.isnan(batch[1]))


def test_pose_just_outside_workspace_is_tolerated_farther_is_not(geom):
    near = kin.inverse_kinematics(geom, 70.3 * DEG, -0.3 * DEG)
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        np.testing.assert_allclose(solver(geom, near), [70.3 * DEG, -0.3 * DEG], atol=1e-11)
    far = kin.inverse_kinematics(geom, 0.0, -3.0 * DEG)   # real pose, but not in the workspace
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        with pytest.raises(UnreachableLengthsError):
            solver(geom, far)


@pytest.mark.parametrize('lengths_mm', [
    (100.0, 100.0), (-10.0, -10.0), (70.0, -5.0), (0.0, 70.0), (-60.0, 0.0), (-1000.0, -1000.0),
    (69.97, -5.84),
])
@pytest.mark.parametrize('solver', ['forward_kinematics', 'forward_kinematics_closed_form'])
def test_unreachable_lengths_raise(geom, lengths_mm, solver):
    fk = getattr(kin, solver)
    with pytest.raises(UnreachableLengthsError, match='not reached'):
        fk(geom, np.array(lengths_mm) * 1e-3)
    batch = np.array([[0.03, 0.03], np.array(lengths_mm) * 1e-3])   # one bad sample
    with pytest.raises(UnreachableLengthsError, match='1 of 2'):
        fk(geom, batch)


@pytest.mark.parametrize('bad', [[np.nan, 0.01], [0.01, np.inf], [-np.inf, np.nan]])
@pytest.mark.parametrize('solver', ['forward_kinematics', 'forward_kinematics_closed_form'])
def test_non_finite_lengths_raise(geom, bad, solver):
    with pytest.raises(UnreachableLengthsError, match='non-finite'):
        getattr(kin, solver)(geom, np.array([[0.03, 0.03], bad]))


def test_wrong_length_shape_raises(geom):
    with pytest.raises(ValueError, match='shape'):
        kin.forward_kinematics(geom, [0.01, 0.02, 0.03])


# --- geometry files -------------------------------------------------------------------

def test_default_yaml_round_trip(geom, tmp_path):
    path = _write(tmp_path, 'copy.yaml', geom.to_dict())
    copy = Geometry.from_yaml(path)
    assert copy.matches(geom) and copy.source == str(path)


@pytest.mark.parametrize('name, text', [
    ('not_yaml.yaml', 'platform_points: [[0, 0, 0]\nbase_points: :::\n'),
    ('not_mapping.yaml', '- 1\n- 2\n'),
    ('missing.yaml', 'platform_points: [[0, 0, 0], [1, 1, 1]]\n'),
    ('unknown_key.yaml', None),
    ('wrong_shape.yaml', {'platform_points': [[-0.025, 0.005, -0.08]],
                          'base_points': [[0.025, 0.04, 0.022], [-0.025, 0.04, 0.022]],
                          'rest_length': 0.055}),
    ('four_d.yaml', {'platform_points': [[-0.025, 0.005, -0.08, 0], [0.025, 0.005, -0.08, 0]],
                     'base_points': [[0.025, 0.04, 0.022], [-0.025, 0.04, 0.022]],
                     'rest_length': 0.055}),
    ('text_value.yaml', {'platform_points': [[-0.025, 0.005, -0.08], [0.025, 0.005, -0.08]],
                         'base_points': [[0.025, 0.04, 0.022], [-0.025, 0.04, 'x']],
                         'rest_length': 0.055}),
    ('bad_limits.yaml', {'platform_points': [[-0.025, 0.005, -0.08], [0.025, 0.005, -0.08]],
                         'base_points': [[0.025, 0.04, 0.022], [-0.025, 0.04, 0.022]],
                         'rest_length': 0.055, 'phi_limits': [1.0, 0.0]}),
    ('nan_rest.yaml', {'platform_points': [[-0.025, 0.005, -0.08], [0.025, 0.005, -0.08]],
                       'base_points': [[0.025, 0.04, 0.022], [-0.025, 0.04, 0.022]],
                       'rest_length': '.nan'}),
])
def test_malformed_geometry_yaml_raises_with_file_name(tmp_path, geom, name, text):
    if text is None:
        text = dict(geom.to_dict(), colour='red')
    if name == 'nan_rest.yaml':
        text = yaml.safe_dump(text).replace("'.nan'", '.nan')
    path = _write(tmp_path, name, text)
    with pytest.raises(GeometryError, match=name):
        Geometry.from_yaml(path)


def test_missing_geometry_file_raises(tmp_path):
    with pytest.raises(GeometryError, match='nowhere.yaml'):
        Geometry.from_yaml(tmp_path / 'nowhere.yaml')


@pytest.mark.parametrize('name, change', [
    ('same_point.yaml', lambda d: dict(d, platform_points=[d['platform_points'][1]] * 2,
                                       base_points=[d['base_points'][1]] * 2)),
    ('on_axis.yaml', lambda d: dict(d, platform_points=[[0.0, 0.005, -0.08]] * 2,
                                    base_points=[[0.0, 0.04, 0.022]] * 2)),
    ('singular_inside.yaml', lambda d: dict(d, base_points=[[0.025, 0.040, -0.030],
                                                            [-0.025, 0.040, -0.030]])),
    ('through_base.yaml', lambda d: dict(d, rest_length=0.0,
                                         base_points=[[0.0, 0.0, -0.08], [0.0, 0.0, -0.08]])),
])
def test_non_one_to_one_geometry_rejected_with_file_name(tmp_path, geom, name, change):
    path = _write(tmp_path, name, change(geom.to_dict()))
    loaded = Geometry.from_yaml(path)
    with pytest.raises(GeometryError, match=name):
        kin.check_workspace(loaded)


def _moved(geom, tmp_path, name, **changes):
    data = geom.to_dict()
    data.update(changes)
    return Geometry.from_yaml(_write(tmp_path, name, data))


@pytest.mark.parametrize('name, changes, symmetric', [
    ('c_plus_3mm.yaml', {'rest_length': 0.0552643 + 0.003}, True),
    ('b_wider_3mm.yaml', {'base_points': [[0.028, 0.040, 0.022], [-0.028, 0.040, 0.022]]}, True),
    ('b_lower_4mm.yaml', {'base_points': [[0.025, 0.040, 0.018], [-0.025, 0.040, 0.018]]}, True),
    ('b1_moved_2mm.yaml', {'base_points': [[0.027, 0.041, 0.022], [-0.025, 0.040, 0.022]]}, False),
])
def test_user_changed_geometry_round_trip(geom, tmp_path, name, changes, symmetric):
    moved = _moved(geom, tmp_path, name, **changes)
    assert not moved.matches(geom)
    info = kin.check_workspace(moved)
    poses = kin.workspace_grid(moved, 2.0 * DEG)
    lengths = kin.inverse_kinematics(moved, poses[:, 0], poses[:, 1])
    assert lengths.min() >= info['length_min'].min() - 1e-12
    assert np.abs(lengths - kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1])).max() > 1e-3
    result = kin.newton_solve(moved, lengths)
    assert np.all(result.converged) and result.iterations.max() <= 8
    np.testing.assert_allclose(kin.forward_kinematics(moved, lengths), poses, rtol=0, atol=1e-11)
    assert kin.is_mirror_symmetric(moved) == symmetric
    if symmetric:
        np.testing.assert_allclose(kin.forward_kinematics_closed_form(moved, lengths), poses,
                                   rtol=0, atol=1e-11)
    else:
        with pytest.raises(ValueError, match='mirror-symmetric') as err:
            kin.forward_kinematics_closed_form(moved, lengths)
        assert name in str(err.value) and 'Newton' in str(err.value)


# --- fuzz -----------------------------------------------------------------------------

_GEOM = Geometry.from_yaml()
poses_in_workspace = st.tuples(
    st.floats(*_GEOM.theta_limits, allow_nan=False),
    st.floats(*_GEOM.phi_limits, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(poses_in_workspace)
def test_ik_fk_round_trip_fuzz(pose):
    lengths = kin.inverse_kinematics(_GEOM, *pose)
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        np.testing.assert_allclose(solver(_GEOM, lengths), pose, rtol=0, atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(st.lists(poses_in_workspace, min_size=1, max_size=20))
def test_ik_fk_round_trip_fuzz_batch(poses):
    poses = np.array(poses)
    lengths = kin.inverse_kinematics(_GEOM, poses[:, 0], poses[:, 1])
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        np.testing.assert_allclose(solver(_GEOM, lengths), poses, rtol=0, atol=1e-8)


def test_single_pose_inverse_kinematics_is_the_array_one():
    geom = Geometry.from_yaml()
    rng = np.random.default_rng(7)
    for theta, phi in zip(rng.uniform(-1.2, 1.2, 200), rng.uniform(0.0, 1.57, 200)):
        single = kin.inverse_kinematics_single(geom, float(theta), float(phi))
        assert isinstance(single, tuple) and all(isinstance(v, float) for v in single)
        np.testing.assert_allclose(single, kin.inverse_kinematics(geom, theta, phi), rtol=0, atol=1e-15)


# --- plain-float paths (fk_node's 1 kHz calls) -------------------------------------------

def test_scalar_kinematics_is_the_array_one(geom):
    scalar = kin.ScalarKinematics(geom)
    rng = np.random.default_rng(8)
    poses = rng.uniform([-1.3, -0.1], [1.3, 1.7], (200, 2))
    lengths, jac = kin.inverse_kinematics(geom, poses[:, 0], poses[:, 1]), kin.jacobian(
        geom, poses[:, 0], poses[:, 1])
    for (theta, phi), l, j in zip(poses.tolist(), lengths, jac):
        np.testing.assert_allclose(scalar.lengths(theta, phi), l, rtol=0, atol=1e-15)
        f1, f2, a, b, c, d = scalar.lengths_and_jacobian(theta, phi)
        np.testing.assert_allclose([f1, f2], l, rtol=0, atol=1e-15)
        np.testing.assert_allclose([[a, b], [c, d]], j, rtol=0, atol=1e-14)


BOX = (_GEOM.theta_limits[0], _GEOM.theta_limits[1], _GEOM.phi_limits[0], _GEOM.phi_limits[1])


@pytest.mark.parametrize('steps', [1, 2, 3])
def test_refine_converges_like_newton_from_a_near_guess(geom, steps):
    scalar = kin.ScalarKinematics(geom)
    rng = np.random.default_rng(steps)
    poses = rng.uniform([-1.2, 0.0], [1.2, 1.57], (100, 2))
    for theta, phi in poses.tolist():
        l1, l2 = scalar.lengths(theta, phi)
        guess = (theta + 0.3 * DEG, phi - 0.3 * DEG)
        t, p, residual = scalar.refine(l1, l2, *guess, steps, BOX)
        plain = np.array(guess)
        inside = bool(BOX[0] <= plain[0] <= BOX[1] and BOX[2] <= plain[1] <= BOX[3])
        for _ in range(steps):
            plain = kin.newton_step(geom, np.array([l1, l2]), plain)
            inside &= bool(BOX[0] <= plain[0] <= BOX[1] and BOX[2] <= plain[1] <= BOX[3])
        if inside:  # neither the guess nor an iterate had to be kept in the box: plain Newton
            np.testing.assert_allclose([t, p], plain, rtol=0, atol=1e-12)
        assert residual == max(abs(a - b) for a, b in zip(scalar.lengths(t, p), (l1, l2)))
        assert residual < (3e-6, 2e-10, 1e-15)[steps - 1]  # quadratic convergence


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.02, 0.09), st.floats(-0.02, 0.09), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.integers(0, 3))
def test_refine_never_leaves_the_box_nor_raises_the_residual(l1, l2, theta, phi, steps):
    scalar = kin.ScalarKinematics(_GEOM)
    start_t = min(max(theta, BOX[0]), BOX[1])
    start_p = min(max(phi, BOX[2]), BOX[3])
    s1, s2 = scalar.lengths(start_t, start_p)
    start = max(abs(s1 - l1), abs(s2 - l2))
    t, p, residual = scalar.refine(l1, l2, theta, phi, steps, BOX)
    assert BOX[0] <= t <= BOX[1] and BOX[2] <= p <= BOX[3]
    assert residual <= start
    f1, f2 = scalar.lengths(t, p)
    assert residual == max(abs(f1 - l1), abs(f2 - l2))


def test_refine_of_a_nan_guess_gives_a_nan_residual(geom):
    scalar = kin.ScalarKinematics(geom)
    for steps in range(4):
        _, _, residual = scalar.refine(0.03, 0.03, math.nan, 0.5, steps, BOX)
        assert not residual <= 1.0
