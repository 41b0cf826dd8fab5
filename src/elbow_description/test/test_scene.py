"""The parts drawn: pistons from B_i to R P_i, the platform and forearm where the URDF puts
them, unit quaternions, colours by duty."""

import math

import numpy as np
import pytest

from elbow_common.names import BASE_FRAME
from elbow_description import shapes, urdf
from elbow_description.scene import (CUBE, CYLINDER, PART_NAMES, ElbowScene, axis_quaternion,
                                     duty_colour, pose_quaternion)
from elbow_fk import kinematics
from elbow_fk.joint_state import JOINT_STATE_NAMES, JointPositions
from urdf_chain import Urdf

GEOMETRY = kinematics.Geometry.from_yaml()
SCENE = ElbowScene(GEOMETRY)


def random_poses(n=100, seed=5):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(*GEOMETRY.theta_limits, n), rng.uniform(*GEOMETRY.phi_limits, n)])


def rotation_of(q):
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def by_name(parts):
    return {p.name: p for p in parts}


def test_every_part_has_its_fixed_id_and_a_unit_quaternion():
    for theta, phi in random_poses(20):
        parts = SCENE.parts(theta, phi, (0.2, -0.3))
        assert [p.name for p in parts] == list(PART_NAMES)
        assert [p.id for p in parts] == list(range(len(PART_NAMES)))
        for part in parts:
            assert part.shape in (CUBE, CYLINDER)
            assert math.isclose(sum(c * c for c in part.orientation), 1.0, abs_tol=1e-12)
            assert all(s > 0 for s in part.scale)


def test_each_piston_spans_its_base_point_to_its_platform_point():
    for theta, phi in random_poses():
        parts = by_name(SCENE.parts(theta, phi))
        rotation = kinematics.rotation(theta, phi)
        lengths = kinematics.inverse_kinematics(GEOMETRY, theta, phi)
        for i in range(2):
            piston = parts[f'piston{i + 1}']
            axis = rotation_of(piston.orientation)[:, 2]
            centre, half = np.array(piston.position), piston.scale[2] / 2 * axis
            ends = sorted([tuple(centre - half), tuple(centre + half)])
            expected = sorted([tuple(GEOMETRY.base_points[i]), tuple(rotation @ GEOMETRY.platform_points[i])])
            np.testing.assert_allclose(ends, expected, atol=1e-12)
            assert piston.scale[2] == pytest.approx(lengths[i] + GEOMETRY.rest_length, abs=1e-12)
            assert piston.scale[0] == piston.scale[1] == 2 * SCENE.shapes.cylinder_radius


def test_the_forearm_parts_are_where_the_urdf_draws_them():
    """Markers and robot model show one arm: each part but the pistons (one cylinder here,
    body and rod there) is the matching URDF visual, placed through the URDF's chain."""
    model = Urdf(urdf.urdf_xml())
    positions_of = JointPositions(GEOMETRY)
    for theta, phi in random_poses(20):
        joints = dict(zip(JOINT_STATE_NAMES, positions_of(theta, phi)))
        parts = by_name(SCENE.parts(theta, phi))
        visuals = [v for link in (BASE_FRAME, urdf.FLEXION_LINK, urdf.FOREARM_LINK)
                   for v in model.visuals(link, joints)]
        for name, tag in (('upper_arm', 'cylinder'), ('base_plate', 'box'), ('elbow_axis', 'cylinder'),
                          ('pronation_shaft', 'cylinder'), ('platform', 'box'), ('forearm', 'cylinder')):
            part = parts[name]
            matches = [(pose, g) for pose, g in visuals
                       if g.tag == tag and np.allclose(pose[:3, 3], part.position, atol=1e-12)]
            assert len(matches) == 1, name
            pose, geometry = matches[0]
            np.testing.assert_allclose(rotation_of(part.orientation), pose[:3, :3], atol=1e-12)
            if tag == 'box':
                np.testing.assert_allclose(part.scale, [float(v) for v in geometry.get('size').split()])
            else:
                assert part.scale == pytest.approx((2 * float(geometry.get('radius')),) * 2
                                                   + (float(geometry.get('length')),))


def test_the_platform_turns_with_the_kinematics_rotation():
    for theta, phi in random_poses(20):
        np.testing.assert_allclose(rotation_of(pose_quaternion(theta, phi)),
                                   kinematics.rotation(theta, phi), atol=1e-12)


@pytest.mark.parametrize('direction', [(0, 0, 1), (0, 0, -1), (1e-9, 0, -1), (0.3, -0.2, -0.9),
                                       (1, 0, 0), (-0.5, 0.5, 0.1)])
def test_the_cylinder_axis_lies_along_the_direction_whichever_way_it_points(direction):
    axis = rotation_of(axis_quaternion(*direction))[:, 2]
    unit = np.array(direction) / np.linalg.norm(direction)
    assert abs(axis @ unit) == pytest.approx(1.0, abs=1e-12)


def test_pistons_are_coloured_by_duty():
    closed, extending, retracting = shapes.PISTON_CLOSED, shapes.PISTON_EXTENDING, shapes.PISTON_RETRACTING
    assert duty_colour(0.0) == closed
    assert duty_colour(1.0) == pytest.approx(extending + (1.0,))
    assert duty_colour(-1.0) == pytest.approx(retracting + (1.0,))
    half = duty_colour(0.5)
    assert half == pytest.approx(tuple((a + b) / 2 for a, b in zip(closed[:3], extending)) + (1.0,))
    reds = [duty_colour(f)[0] for f in (0.0, 0.25, 0.5, 0.75, 1.0)]
    blues = [duty_colour(-f)[2] for f in (0.0, 0.25, 0.5, 0.75, 1.0)]
    assert reds == sorted(reds) and blues == sorted(blues) and reds[0] < reds[-1]
    unknown = duty_colour(None)
    assert unknown[:3] == closed[:3] and unknown[3] < 1.0
    parts = by_name(SCENE.parts(0.1, 0.2, (0.5, -1.0)))
    assert parts['piston1'].colour == duty_colour(0.5) and parts['piston2'].colour == duty_colour(-1.0)
    parts = by_name(SCENE.parts(0.1, 0.2, None))
    assert parts['piston1'].colour == parts['piston2'].colour == unknown


@pytest.mark.parametrize('duty', [1.5, -1.01, math.nan, math.inf])
def test_a_duty_outside_its_range_is_refused_not_clamped(duty):
    with pytest.raises(ValueError, match=r'\[-1, 1\]'):
        duty_colour(duty)
    with pytest.raises(ValueError):
        SCENE.parts(0.0, 0.0, (0.0, duty))


def test_a_platform_outside_the_forearm_is_refused():
    bad = kinematics.Geometry(platform_points=[[-0.025, 0.005, 0.01], [0.025, 0.005, 0.01]],
                              base_points=GEOMETRY.base_points, rest_length=0.0552643)
    with pytest.raises(ValueError, match='platform'):
        ElbowScene(bad)
    with pytest.raises(kinematics.GeometryError, match='platform'):
        urdf.urdf_xml(bad)
