"""The reachable set in (l1, l2) against an independent oracle (reach_oracle)."""

import math

import numpy as np
import pytest

from elbow_fk import kinematics as kin
from elbow_fk.reachable import ReachableSet, boundary_poses

from reach_oracle import DEG, ReachOracle

GEOM = kin.Geometry.from_yaml()
WIDEN = 0.5 * DEG
MARGIN = 2e-5


@pytest.fixture(scope='module')
def reach():
    return ReachableSet(GEOM, WIDEN, MARGIN)


@pytest.fixture(scope='module')
def oracle():
    return ReachOracle(GEOM, WIDEN)


def test_boundary_poses_go_round_the_widened_rectangle():
    poses = boundary_poses(GEOM, WIDEN)
    (t0, t1), (p0, p1) = GEOM.theta_limits, GEOM.phi_limits
    assert np.min(poses[:, 0]) == pytest.approx(t0 - WIDEN) and np.max(poses[:, 0]) == pytest.approx(t1 + WIDEN)
    assert np.min(poses[:, 1]) == pytest.approx(p0 - WIDEN) and np.max(poses[:, 1]) == pytest.approx(p1 + WIDEN)
    lengths = kin.inverse_kinematics(GEOM, poses[:, 0], poses[:, 1])
    gaps = np.linalg.norm(np.diff(np.vstack([lengths, lengths[:1]]), axis=0), axis=1)
    assert gaps.max() <= 2e-4  # edges short enough for the polygon to follow the curve


@pytest.fixture(scope='module')
def grid(oracle):
    l1, l2 = np.meshgrid(np.arange(-0.012, 0.078, 0.0004), np.arange(-0.012, 0.078, 0.0004))
    lengths = np.stack([l1.ravel(), l2.ravel()], -1)
    return lengths, oracle.distance_outside(lengths)


@pytest.mark.parametrize('margin', [MARGIN, 5e-6, 0.0])
def test_grid_against_the_oracle(reach, grid, margin):
    lengths, outside = grid
    ambiguous = np.abs(outside - margin) < 2e-6  # the oracle's own precision
    got = reach.contains_many(lengths, margin)
    want = outside <= margin
    assert np.count_nonzero(want) > 5000 and np.count_nonzero(~want) > 5000
    assert np.array_equal(got[~ambiguous], want[~ambiguous])


def test_near_the_boundary_on_both_sides(reach, oracle):
    # points along the outward normals of the boundary at distances around the margin
    b = oracle.boundary[::40]
    tangent = np.roll(b, -1, axis=0) - np.roll(b, 1, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], -1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    for offset in (-1e-4, -1e-5, -1e-6, 1e-6, 1e-5, 1.8e-5, 2.2e-5, 5e-5, 5e-4, 5e-3):
        for sign in (1.0, -1.0):
            points = b + sign * offset * normal
            outside = oracle.distance_outside(points)
            clear = np.abs(outside - MARGIN) > 1.5e-6
            got = reach.contains_many(points, MARGIN)
            assert np.array_equal(got[clear], (outside <= MARGIN)[clear]), (offset, sign)


def test_smaller_margins_at_run_time_and_non_finite(reach):
    corner = kin.inverse_kinematics(GEOM, GEOM.theta_limits[1] + WIDEN, GEOM.phi_limits[1] + WIDEN)
    beyond = kin.inverse_kinematics(GEOM, GEOM.theta_limits[1] + WIDEN + 0.02 * DEG,
                                    GEOM.phi_limits[1] + WIDEN + 0.02 * DEG)
    gap = float(np.linalg.norm(beyond - corner))
    assert 0.0 < gap < MARGIN
    assert reach.contains(*corner.tolist(), 0.0)  # on the boundary
    assert reach.contains(*beyond.tolist(), MARGIN) and not reach.contains(*beyond.tolist(), 0.5 * gap)
    for bad in ((math.nan, 0.03), (0.03, math.inf), (-math.inf, math.nan), (1e300, 0.03)):
        assert not reach.contains(*bad, MARGIN)


def test_refuses_bad_arguments():
    with pytest.raises(ValueError):
        ReachableSet(GEOM, -0.1, MARGIN)
    with pytest.raises(ValueError):
        ReachableSet(GEOM, WIDEN, -1e-6)
