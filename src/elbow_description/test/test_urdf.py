"""The URDF: generated from the geometry, committed and installed unchanged, its limits the
geometry's and the plant's, and its forward chain the kinematics' (composed from the XML)."""

from pathlib import Path

import numpy as np
import pytest

from elbow_common.names import BASE_FRAME, PHI_JOINT, THETA_JOINT
from elbow_description import urdf
from elbow_fk import kinematics
from elbow_fk.joint_state import JOINT_STATE_NAMES, PISTON_JOINTS, JointPositions
from elbow_plant_sim.hydraulics import PlantParams
from urdf_chain import Urdf, numbers

COMMITTED = Path(__file__).resolve().parents[1] / 'urdf' / 'elbow.urdf'
SHIPPED = kinematics.Geometry.from_yaml()
# not mirror-symmetric, other rest length: nothing may depend on the shipped numbers
SKEWED = kinematics.Geometry(platform_points=[[-0.027, 0.004, -0.078], [0.024, 0.007, -0.083]],
                             base_points=[[0.026, 0.042, 0.021], [-0.023, 0.038, 0.024]],
                             rest_length=0.056, source='skewed.yaml')


def random_poses(geometry, n=50, seed=14):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(*geometry.theta_limits, n), rng.uniform(*geometry.phi_limits, n)])


def test_the_committed_urdf_is_the_one_generated_from_the_shipped_geometry():
    assert COMMITTED.read_text() == urdf.urdf_xml(), \
        'regenerate it: elbow_urdf --output src/elbow_description/urdf/elbow.urdf'


def test_the_installed_urdf_is_the_committed_one():
    assert urdf.installed_urdf().read_text() == COMMITTED.read_text()


def test_the_urdf_is_one_tree_rooted_at_the_base_frame_with_a_joint_state_for_every_joint():
    model = Urdf(COMMITTED.read_text())
    assert model.root.tag == 'robot'
    roots = set(model.links) - set(model.joint_of_child)
    assert roots == {BASE_FRAME}
    assert len(model.joint_of_child) == len(model.joints)  # no link with two parents
    for joint in model.joints.values():
        assert joint.find('parent').get('link') in model.links
        assert joint.find('child').get('link') in model.links
    # robot_state_publisher publishes a link only if joint_states names every movable joint
    assert model.movable() == set(JOINT_STATE_NAMES)
    materials = {m.get('name') for m in model.root.findall('material')}
    assert {v.find('material').get('name') for link in model.links.values()
            for v in link.findall('visual')} <= materials


def test_the_pose_joints_have_the_geometry_s_limits_and_axes():
    model = Urdf(COMMITTED.read_text())
    for joint, limits, axis in ((THETA_JOINT, SHIPPED.theta_limits, (0, 0, 1)),
                                (PHI_JOINT, SHIPPED.phi_limits, (1, 0, 0))):
        assert model.joints[joint].get('type') == 'revolute'
        limit = model.limit(joint)
        assert (limit['lower'], limit['upper']) == limits  # exactly: the text round-trips
        assert tuple(model.axis(joint)) == axis
    assert (np.degrees(model.limit(THETA_JOINT)['lower']), np.degrees(model.limit(PHI_JOINT)['upper'])) \
        == pytest.approx((-70.0, 90.0))  # the paper's ranges


def test_the_pistons_have_the_plant_s_stroke_and_it_covers_the_workspace():
    model = Urdf(COMMITTED.read_text())
    plant = PlantParams.defaults()
    lengths = kinematics.inverse_kinematics(SHIPPED, *kinematics.workspace_grid(SHIPPED).T)
    for i, joint in enumerate(PISTON_JOINTS):
        assert model.joints[joint].get('type') == 'prismatic'
        limit = model.limit(joint)
        assert (limit['lower'], limit['upper']) == (plant.stroke_min_m[i], plant.stroke_max_m[i])
        assert limit['lower'] < lengths[:, i].min() and lengths[:, i].max() < limit['upper']


@pytest.mark.parametrize('geometry', [SHIPPED, SKEWED], ids=['shipped', 'skewed'])
def test_the_chain_puts_the_platform_and_the_rod_tips_where_the_kinematics_puts_them(geometry):
    model = Urdf(urdf.urdf_xml(geometry))
    positions_of = JointPositions(geometry)
    for theta, phi in random_poses(geometry):
        positions = dict(zip(JOINT_STATE_NAMES, positions_of(theta, phi)))
        rotation = kinematics.rotation(theta, phi)
        forearm = model.link_pose(urdf.FOREARM_LINK, positions)
        np.testing.assert_allclose(forearm[:3, :3], rotation, atol=1e-12)
        np.testing.assert_allclose(forearm[:3, 3], 0.0, atol=1e-15)
        lengths = kinematics.inverse_kinematics(geometry, theta, phi)
        for n in (1, 2):
            p, b = geometry.platform_points[n - 1], geometry.base_points[n - 1]
            target = rotation @ p                                       # R P_i
            np.testing.assert_allclose((forearm @ np.append(p, 1.0))[:3], target, atol=1e-12)
            _, cylinder_link, rod_link = urdf.piston_links(n)
            cylinder, rod = model.link_pose(cylinder_link, positions), model.link_pose(rod_link, positions)
            np.testing.assert_allclose(cylinder[:3, 3], b, atol=1e-15)  # pivot at B_i
            np.testing.assert_allclose(rod[:3, 3], target, atol=1e-10)  # rod tip at R P_i
            link = target - b
            np.testing.assert_allclose(cylinder[:3, 2], link / np.linalg.norm(link), atol=1e-10)
            assert np.linalg.norm(rod[:3, 3] - b) == pytest.approx(lengths[n - 1] + geometry.rest_length,
                                                                    abs=1e-10)


def test_the_mount_angles_are_zero_at_the_workspace_centre():
    positions = JointPositions(SHIPPED)(*SHIPPED.workspace_centre)
    np.testing.assert_allclose(positions[4:], 0.0, atol=1e-12)


def test_the_pose_joints_velocity_and_effort_are_guaranteed_over_the_workspace():
    """Moving one joint alone at its URDF velocity never needs a rod faster than its no-load
    speed, nor holding its URDF effort a rod force beyond the pull force; and the figures are
    not loose: somewhere on the grid they need (almost) all of it."""
    model = Urdf(COMMITTED.read_text())
    plant = PlantParams.defaults()
    speed, (push, pull) = min(plant.no_load_speeds()), urdf.rod_forces(plant)
    poses = kinematics.workspace_grid(SHIPPED)
    jac = kinematics.jacobian(SHIPPED, poses[:, 0], poses[:, 1])
    for column, joint in enumerate((THETA_JOINT, PHI_JOINT)):
        limit = model.limit(joint)
        rod_speeds = np.abs(jac[:, :, column]) * limit['velocity']     # v = J e_j w
        unit_torque = np.tile(np.eye(2)[column], (len(poses), 1))[..., None]
        forces = np.abs(np.linalg.solve(np.swapaxes(jac, 1, 2), unit_torque)[..., 0]) \
            * limit['effort']                                           # J^T F = tau e_j
        assert rod_speeds.max() <= speed and rod_speeds.max() > 0.999 * speed
        assert forces.max() <= pull and forces.max() > 0.999 * pull
    assert model.limit(PISTON_JOINTS[0])['effort'] == pytest.approx(push)
    assert push == pytest.approx(plant.supply_pressure_pa * np.pi / 4 * plant.bore_diameter_m ** 2
                                 - plant.tank_pressure_pa * plant.area_inf)


def test_the_visuals_are_the_plant_s_sizes():
    model = Urdf(COMMITTED.read_text())
    plant = PlantParams.defaults()
    radii = {v.find('geometry')[0].get('radius') for v in model.links['piston1_cylinder_link'].findall('visual')}
    assert radii == {repr(plant.bore_diameter_m / 2 + 0.0015)}
    forearm = [g for _, g in model.visuals(urdf.FOREARM_LINK, dict.fromkeys(JOINT_STATE_NAMES, 0.0))
               if g.tag == 'cylinder'][0]
    end = SHIPPED.platform_points[:, 2].mean() - float(forearm.get('length'))
    assert end == pytest.approx(-2 * plant.forearm_com_distance_m)  # the forearm ends where it does


def test_elbow_urdf_prints_writes_and_refuses_a_bad_geometry(tmp_path, capsys):
    assert urdf.main([]) == 0
    assert capsys.readouterr().out == COMMITTED.read_text()
    geometry_file = tmp_path / 'skewed.yaml'
    geometry_file.write_text(
        'platform_points: [[-0.027, 0.004, -0.078], [0.024, 0.007, -0.083]]\n'
        'base_points: [[0.026, 0.042, 0.021], [-0.023, 0.038, 0.024]]\nrest_length: 0.056\n')
    out = tmp_path / 'out.urdf'
    assert urdf.main(['--geometry', str(geometry_file), '--output', str(out)]) == 0
    text = out.read_text()
    assert text == urdf.urdf_xml(kinematics.Geometry.from_yaml(geometry_file))
    assert numbers(Urdf(text).joints[PISTON_JOINTS[0]].find('origin').get('xyz'))[2] == 0.056
    bad = tmp_path / 'bad.yaml'
    bad.write_text('platform_points: [[0, 0, 0]]\n')
    assert urdf.main(['--geometry', str(bad)]) == 2
    assert 'elbow_urdf: error:' in capsys.readouterr().err
