"""Hydraulic plant model (paper Eq. 6-10): elbow_plant_sim.hydraulics.

Ported from the old tests/test_hydraulics.py. The shipped values are now the declared
parameters (``MODEL_PARAMS``), not a plant.yaml: ``PlantParams.defaults()``; parameter
files and mappings only override them (``from_yaml``, ``from_ros_params``).
"""

import math
from dataclasses import fields

import numpy as np
import pytest
import yaml

from elbow_common.params import defaults
from elbow_common.hazards import MAX_ROD_SPEED_M_S
from elbow_fk.kinematics import Geometry, forward_kinematics, inverse_kinematics, newton_step
from elbow_plant_sim.hydraulics import MODEL_PARAMS, HydraulicPlant, PlantParams

MID = (0.0, math.radians(45.0))
DT = 1e-3
HINGE_TOL = 1e-3  # rad: hinges act on the tracked pose; the exact FK may lead it by ~3e-4


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


@pytest.fixture(scope='module')
def params():
    return PlantParams.defaults()


def run(plant, duty, seconds, dt=DT):
    for _ in range(int(round(seconds / dt))):
        plant.step(duty, dt)
    return plant


def no_load(params, **extra):
    return params.replace(gravity_m_s2=0.0, payload_mass_kg=0.0, **extra)


# -- shipped values and validation -------------------------------------------------------

def test_the_shipped_plant_is_the_declared_parameters(params):
    declared = {p.name: p for p in MODEL_PARAMS}
    assert set(declared) == {f.name for f in fields(PlantParams)}  # every field, nothing else
    assert params.to_ros_params() == defaults(MODEL_PARAMS)
    for name, p in declared.items():  # every number a float (no '1e-4' strings), described
        values = p.default if isinstance(p.default, list) else [p.default]
        assert all(type(v) is float for v in values), name
        assert p.description, name
    assert PlantParams.from_ros_params(params.to_ros_params()) == params
    assert PlantParams.from_ros_params({}) == params
    # only the payload may change while running (picking up an object is safe)
    assert sorted(p.name for p in MODEL_PARAMS if not p.read_only) == ['payload_distance_m',
                                                                      'payload_mass_kg']


def test_shipped_values_are_prosthesis_sized(params, geom):
    assert 5e6 <= params.supply_pressure_pa <= 10e6
    assert 0.010 <= params.bore_diameter_m <= 0.012 and 0.004 <= params.rod_diameter_m <= 0.006
    ext, ret = params.no_load_speeds()
    assert 0.050 <= ext <= 0.100 and 0.050 <= ret <= 0.100
    assert params.integration_step_s <= 2e-4  # 10 substeps or more in the ~2 ms acceleration
    # strokes a bit beyond the workspace's IK range, on both sides
    poses = np.radians([[t, p] for t in range(-70, 71, 5) for p in range(0, 91, 5)])
    lengths = inverse_kinematics(geom, poses[:, 0], poses[:, 1])
    for i in range(2):
        assert params.stroke_min_m[i] < lengths[:, i].min() < params.stroke_min_m[i] + 2e-3
        assert params.stroke_max_m[i] - 2e-3 < lengths[:, i].max() < params.stroke_max_m[i]


def test_the_guard_hazard_figure_is_the_shipped_plant_top_speed(params):
    """The driver's safety figure (rods travel up to MAX_ROD_SPEED_M_S x a timeout) is the
    fastest a rod of this plant can go: full valve flow into the annulus (retracting)."""
    full_flow = params.valve_flow_coefficient * math.sqrt(params.supply_pressure_pa
                                                         - params.tank_pressure_pa)
    top = max(full_flow / params.area_sup, full_flow / params.area_inf)
    assert top <= MAX_ROD_SPEED_M_S < top + 1e-4
    assert max(params.no_load_speeds()) < top  # the no-load speed is not the bound


BAD_PARAMS = [
    ('supply_pressure_pa', 1e4, 'supply_pressure_pa'),            # below tank pressure
    ('supply_pressure_pa', float('nan'), 'supply_pressure_pa'),
    ('tank_pressure_pa', -1.0, 'tank_pressure_pa'),
    ('rod_diameter_m', 0.010, 'rod_diameter_m'),                   # no annulus
    ('bore_diameter_m', 0.0, 'bore_diameter_m'),
    ('valve_flow_coefficient', -1e-9, 'valve_flow_coefficient'),
    ('viscous_friction_ns_per_m', float('inf'), 'viscous_friction_ns_per_m'),
    ('forearm_mass_kg', 0.0, 'forearm_mass_kg'),
    ('forearm_inertia_axial_kgm2', 0.0, 'forearm_inertia_axial_kgm2'),
    ('payload_mass_kg', -0.5, 'payload_mass_kg'),
    ('gravity_m_s2', -9.81, 'gravity_m_s2'),
    ('stroke_min_m', [0.08, 0.0], 'stroke_min_m[0]'),               # min above max
    ('stroke_max_m', [0.07, 0.07, 0.07], 'stroke_max_m'),
    ('stroke_min_m', -0.007, 'stroke_min_m'),                      # the node declares a list
    ('sensor_noise_std_m', -1e-6, 'sensor_noise_std_m'),
    ('integration_step_s', 0.0, 'integration_step_s'),
    ('integration_step_s', 5e-3, 'integration_step_s'),           # not below the 1 ms period
    ('hinge_stop_margin_rad', 0.02, 'hinge_stop_margin_rad'),     # beyond the FK's tolerance
    ('initial_phi_rad', float('nan'), 'initial_phi_rad'),
    ('integration_step_s', '1e-4', 'integration_step_s'),         # YAML 1.1 reads this as text
    ('forearm_mass_kg', True, 'forearm_mass_kg'),
]


@pytest.mark.parametrize('key, value, named', BAD_PARAMS)
def test_params_validation_names_the_parameter(params, key, value, named):
    mapping = params.to_ros_params()
    mapping[key] = value
    with pytest.raises(ValueError) as info:
        PlantParams.from_ros_params(mapping)
    assert named in str(info.value)


def test_physical_consistency_is_checked_beyond_each_range(params):
    """Each value in its range, together inconsistent: refused too."""
    with pytest.raises(ValueError, match='tank_pressure_pa'):
        PlantParams.from_ros_params({'supply_pressure_pa': 2.0e5, 'tank_pressure_pa': 5.0e5})
    with pytest.raises(ValueError, match='no annulus'):
        PlantParams.from_ros_params({'bore_diameter_m': 0.01, 'rod_diameter_m': 0.012})


def test_params_missing_unknown_and_ignored_keys(params):
    mapping = params.to_ros_params()
    del mapping['bore_diameter_m']  # a file overrides only what it names
    assert PlantParams.from_ros_params(mapping).bore_diameter_m == params.bore_diameter_m
    assert PlantParams.from_ros_params({'payload_mass_kg': 2}).payload_mass_kg == 2.0  # int taken
    with pytest.raises(ValueError, match='unknown parameter supply_presure_pa .did you mean '
                                         'supply_pressure_pa'):
        PlantParams.from_ros_params(params.to_ros_params() | {'supply_presure_pa': 7e6})
    node_keys = {'sensor_rate_hz': 500.0, 'random_seed': 1}
    with pytest.raises(ValueError, match='unknown parameter'):
        PlantParams.from_ros_params(params.to_ros_params() | node_keys)  # not the plant's
    ok = params.to_ros_params() | node_keys | {'use_sim_time': True}
    assert PlantParams.from_ros_params(ok, ignore=node_keys) == params
    with pytest.raises(ValueError, match='mapping'):
        PlantParams.from_ros_params([1, 2])


def test_params_from_yaml_errors(tmp_path, params):
    with pytest.raises(ValueError, match='cannot read'):
        PlantParams.from_yaml(tmp_path / 'absent.yaml')
    wrong = tmp_path / 'wrong.yaml'
    wrong.write_text(yaml.safe_dump({'controller_node': {'ros__parameters': {}}}))
    with pytest.raises(ValueError, match='plant_sim_node'):
        PlantParams.from_yaml(wrong)
    wildcard = tmp_path / 'wild.yaml'
    wildcard.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'payload_mass_kg': 1.5}}}))
    assert PlantParams.from_yaml(wildcard) == params.replace(payload_mass_kg=1.5)
    typo = tmp_path / 'typo.yaml'
    typo.write_text(yaml.safe_dump({'plant_sim_node': {'ros__parameters': {'payload_mas_kg': 1.0}}}))
    with pytest.raises(ValueError, match=f'{typo}.*payload_mas_kg .did you mean payload_mass_kg'):
        PlantParams.from_yaml(typo)
    node = tmp_path / 'node.yaml'  # a whole node section: the node's own keys ignored
    node.write_text(yaml.safe_dump({'plant_sim_node': {'ros__parameters': {
        'sensor_rate_hz': 500.0, 'stroke_min_m': [-0.006, -0.005]}}}))
    assert PlantParams.from_yaml(node, ignore=('sensor_rate_hz',)).stroke_min_m == (-0.006, -0.005)


def test_a_scalar_stroke_still_means_both_pistons_in_code(params):
    """PlantParams itself takes one value for both pistons (the node declares a list)."""
    assert params.replace(stroke_min_m=-0.007).stroke_min_m == (-0.007, -0.007)


# -- behaviour -----------------------------------------------------------------------------

def test_initial_pose_must_be_reachable(params, geom):
    with pytest.raises(ValueError, match='hinge'):
        HydraulicPlant(params.replace(initial_phi_rad=math.radians(100.0)), geom)
    with pytest.raises(ValueError, match='stroke'):
        HydraulicPlant(params.replace(stroke_max_m=(0.05, 0.05)), geom)  # rest pose is 63.6 mm


# -- behaviour -----------------------------------------------------------------------------

def test_closed_valves_hold_exactly_under_gravity_and_payload(params, geom):
    plant = HydraulicPlant(params.replace(payload_mass_kg=3.0), geom)
    plant.reset((0.3, math.radians(80.0)))  # large gravity moment on the rods
    before = plant.lengths
    run(plant, (0.0, 0.0), 1.0)
    assert np.array_equal(plant.lengths, before)
    assert np.array_equal(plant.velocities, [0.0, 0.0])
    # the load is carried by the closed chambers: the annulus holds the forearm up
    assert np.all(plant.pressures[:, 1] > params.tank_pressure_pa + 1e5)
    # stop from full speed, then hold: not a micrometre of creep afterwards
    run(plant, (-1.0, -0.6), 0.05)
    run(plant, (0.0, 0.0), 0.001)
    stopped = plant.lengths
    run(plant, (0.0, 0.0), 0.5)
    assert np.array_equal(plant.lengths, stopped)
    # one valve closed: that rod holds while the other moves
    run(plant, (0.0, 0.7), 0.1)
    assert plant.lengths[0] == stopped[0] and plant.lengths[1] > stopped[1] + 1e-3


@pytest.mark.parametrize('piston', [0, 1])
@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_velocity_sign_follows_duty(params, geom, piston, sign):
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    duty = [0.0, 0.0]
    duty[piston] = 0.6 * sign
    before = plant.lengths
    run(plant, duty, 0.05)
    moved = plant.lengths - before
    assert np.sign(plant.velocities[piston]) == sign and np.sign(moved[piston]) == sign
    assert abs(moved[piston]) > 1e-3
    assert moved[1 - piston] == 0.0 and plant.velocities[1 - piston] == 0.0
    # both valves, both signs at once
    plant.reset(MID)
    run(plant, (sign, -sign), 0.05)
    assert np.array_equal(np.sign(plant.velocities), [sign, -sign])


def test_no_load_speeds_follow_the_area_ratio(params, geom):
    """Eq. 8: the same flow fills A_sup (out) or A_inf (in): speeds differ by A_sup / A_inf."""
    ideal = no_load(params, tank_pressure_pa=0.0, viscous_friction_ns_per_m=0.0,
                    forearm_mass_kg=1e-3, forearm_inertia_transverse_kgm2=0.0,
                    forearm_inertia_axial_kgm2=1e-9)
    plant = HydraulicPlant(ideal, geom)
    speeds = []
    for f in (1.0, -1.0):
        plant.reset(MID)
        run(plant, (f, f), 0.02)
        speeds.append(plant.velocities[0])
    q = ideal.valve_flow_coefficient * math.sqrt(ideal.supply_pressure_pa)
    assert speeds[0] == pytest.approx(q / ideal.area_sup, rel=1e-6)
    assert speeds[1] == pytest.approx(-q / ideal.area_inf, rel=1e-6)
    assert -speeds[1] / speeds[0] == pytest.approx(ideal.area_sup / ideal.area_inf, rel=1e-6)
    # shipped numbers (tank pressure, friction, inertia): the closed-form steady speeds
    plant = HydraulicPlant(no_load(params), geom)
    ext, ret = params.no_load_speeds()
    for f, expected in ((1.0, ext), (-1.0, -ret)):
        plant.reset(MID)
        run(plant, (f, f), 0.05)
        assert plant.velocities == pytest.approx([expected, expected], rel=2e-3)
    # friction and tank back-pressure cost the annulus side a little more: within 2 %
    assert ret / ext == pytest.approx(params.area_sup / params.area_inf, rel=0.02)


def test_acceleration_is_pressure_limited_and_speed_valve_limited(params, geom):
    plant = HydraulicPlant(no_load(params), geom)
    plant.reset(MID)
    ext, _ = params.no_load_speeds()
    plant.step((1.0, 1.0), params.integration_step_s)
    assert 0.0 < plant.velocities[0] < 0.5 * ext  # inertia: not there in one substep
    history = [plant.velocities[0] for _ in range(30) if plant.step((1.0, 1.0), 1e-3) is None]
    assert max(history) <= ext * (1 + 1e-9)  # never faster than the valve flow allows
    assert history[-1] == pytest.approx(ext, rel=2e-3)
    # halving the duty halves the flow at once: never above the new valve limit
    cap = (0.5 * params.valve_flow_coefficient / params.area_sup
           * math.sqrt(params.supply_pressure_pa - params.tank_pressure_pa))
    plant.step((0.5, 0.5), params.integration_step_s)
    assert 0.45 * ext < plant.velocities[0] <= cap * (1 + 1e-12)


def test_heavier_payload_slows_lifting(params, geom):
    """Flexion (phi up) retracts both rods against gravity: more payload, less speed."""
    flexion = []
    for payload in (0.0, 1.5, 3.0):
        plant = HydraulicPlant(params.replace(payload_mass_kg=payload), geom)
        plant.reset((0.0, math.radians(60.0)))
        run(plant, (-1.0, -1.0), 0.1)
        flexion.append(plant.pose[1] - math.radians(60.0))
        assert np.all(plant.velocities < 0.0)
    assert flexion[0] > flexion[1] > flexion[2] > 0.0
    assert flexion[2] < 0.9 * flexion[0]


def test_overload_stalls_and_holds_without_back_driving(params, geom):
    plant = HydraulicPlant(params.replace(payload_mass_kg=30.0), geom)
    plant.reset((0.0, math.radians(80.0)))
    before = plant.lengths
    run(plant, (-1.0, -1.0), 0.2)
    assert np.array_equal(plant.lengths, before)
    assert np.all(plant.stalled)
    assert np.all(plant.pressures[:, 1] > params.supply_pressure_pa)  # held by the check valve


@pytest.mark.parametrize('duty', [(1.0, 1.0), (1.0, 0.0), (0.0, 0.6)])
def test_overrunning_load_runs_at_full_valve_flow(params, geom, duty):
    """Lowering the forearm (rods extend with gravity): filled chamber at tank, meter-in limit."""
    plant = HydraulicPlant(params.replace(payload_mass_kg=3.0), geom)
    plant.reset((0.0, math.radians(80.0)))
    run(plant, duty, 0.05)
    for i, f in enumerate(duty):
        if f == 0.0:
            continue
        limit = (f * params.valve_flow_coefficient / params.area_sup
                 * math.sqrt(params.supply_pressure_pa - params.tank_pressure_pa))
        assert plant.velocities[i] == pytest.approx(limit, rel=1e-6)
        p_sup, p_inf = plant.pressures[i]
        assert p_sup == pytest.approx(params.tank_pressure_pa)
        assert p_inf > params.tank_pressure_pa  # the return side holds the load back


@pytest.mark.parametrize('duty', [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0),
                                  (1.0, 0.0), (0.0, -1.0)])
def test_stroke_end_stops_are_never_crossed(params, geom, duty):
    lo, hi = (0.026, 0.028), (0.046, 0.044)  # tight strokes: they bind before the hinges
    plant = HydraulicPlant(params.replace(stroke_min_m=lo, stroke_max_m=hi,
                                          initial_theta_rad=MID[0], initial_phi_rad=MID[1]), geom)
    for _ in range(1500):
        plant.step(duty, DT)
        lengths = plant.lengths
        assert np.all(lengths >= lo) and np.all(lengths <= hi)
    for i in range(2):
        if duty[i] != 0.0:  # driven for 1.5 s: sitting exactly on its own stop, stopped
            assert plant.lengths[i] == (hi[i] if duty[i] > 0 else lo[i])
            assert plant.at_end_stop[i] and plant.velocities[i] == 0.0
        else:
            assert plant.lengths[i] == pytest.approx(0.0371160, abs=1e-6)  # held at MID
            assert not plant.at_end_stop[i]
    assert not np.any(plant.at_joint_limit)
    # and back out of the stop when the duty reverses
    before = plant.lengths
    run(plant, (-duty[0], -duty[1]), 0.02)
    assert np.all((plant.lengths - before) * np.array(duty) <= 0.0)
    assert not np.any(plant.at_end_stop)


@pytest.mark.parametrize('duty', [(1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0),
                                  (0.3, -1.0), (-1.0, 0.0)])
def test_hinge_and_stroke_limits_hold_under_long_full_duty(params, geom, duty):
    plant = HydraulicPlant(params, geom)
    (tmin, tmax), (pmin, pmax) = plant.hinge_limits
    for start in (MID, (math.radians(-69.0), math.radians(1.0))):
        plant.reset(start)
        for _ in range(2000):
            plant.step(duty, DT)
            theta, phi = plant.pose
            assert tmin - HINGE_TOL <= theta <= tmax + HINGE_TOL
            assert pmin - HINGE_TOL <= phi <= pmax + HINGE_TOL
            assert np.all(plant.lengths >= params.stroke_min_m)
            assert np.all(plant.lengths <= params.stroke_max_m)
        assert np.any(plant.at_joint_limit)
        assert np.all(plant.velocities == 0.0) or np.any(plant.at_joint_limit)


def test_forearm_slides_along_a_hinge_stop(params, geom):
    """At the rest pose (phi = 0, arm straight) a slightly unbalanced pronation command
    pushes phi into its stop: the rod driving it out is slowed, the forearm keeps
    pronating along the stop instead of jamming."""
    plant = HydraulicPlant(params, geom)
    plant.reset((0.0, 0.0))
    (_, _), (phi_min, _) = plant.hinge_limits
    run(plant, (0.5, -0.45), 0.25)
    theta, phi = plant.pose
    assert plant.at_joint_limit[1] and phi == pytest.approx(phi_min, abs=HINGE_TOL)
    assert theta > math.radians(30.0)
    v1, v2 = plant.velocities
    free = HydraulicPlant(params, geom)
    free.reset(MID)
    run(free, (0.5, -0.45), 0.02)
    assert 0.0 < v1 < free.velocities[0]  # slowed by the stop, never reversed
    assert v2 < 0.0
    assert plant.pressures[0, 0] > plant.pressures[1, 1]  # the slowed rod carries the stop


@pytest.mark.parametrize('duty', [(float('nan'), 0.0), (0.0, float('inf')), (-float('inf'), 0.0),
                                  (1.0001, 0.0), (0.0, -1.5), (0.5,), (0.1, 0.2, 0.3), 'ab', None,
                                  np.array([[0.1, 0.2]])])
def test_bad_duty_raises_and_leaves_the_state_alone(params, geom, duty):
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    run(plant, (0.4, -0.4), 0.01)
    before, t = plant.lengths, plant.time
    with pytest.raises(ValueError):
        plant.step(duty, DT)
    assert np.array_equal(plant.lengths, before) and plant.time == t


@pytest.mark.parametrize('dt', [-1e-3, float('nan'), float('inf')])
def test_bad_dt_raises(params, geom, dt):
    plant = HydraulicPlant(params, geom)
    with pytest.raises(ValueError, match='dt'):
        plant.step((0.1, 0.1), dt)


def test_time_is_exact_over_uneven_steps(params, geom):
    plant = HydraulicPlant(params, geom)
    for _ in range(100):
        plant.step((0.2, 0.2), 0.35e-3)  # 3.5 substeps each
    assert plant.time == pytest.approx(35e-3, abs=params.integration_step_s)
    assert 35e-3 - plant.time < params.integration_step_s


def test_pose_is_the_exact_forward_kinematics(params, geom):
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    for duty in ((0.8, -0.3), (-0.5, -1.0), (0.2, 0.9)):
        run(plant, duty, 0.15)
        assert plant.pose == pytest.approx(forward_kinematics(geom, plant.lengths), abs=1e-9)
        np.testing.assert_allclose(inverse_kinematics(geom, *plant.pose), plant.lengths,
                                   rtol=0, atol=1e-12)
    state = plant.state
    assert state.time_s == plant.time and state.pressures.shape == (2, 2)
    assert np.array_equal(state.lengths, plant.lengths)


def test_exact_pose_is_a_converged_newton_solution_in_plain_floats(params, geom):
    """The simulator's 100 Hz true pose: two Python floats, a fixed point of numpy's
    ``newton_step`` (the next step moves it by less than 1e-14 rad), the exact FK of the
    lengths; ``pose`` is the same pair as an array."""
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    for i in range(400):
        plant.step((math.sin(i / 20), math.cos(i / 35)), DT)
        theta, phi = plant.exact_pose()
        assert type(theta) is float and type(phi) is float
        assert plant.pose.tolist() == [theta, phi]
        step = newton_step(geom, plant.lengths, np.array((theta, phi))) - (theta, phi)
        assert np.all(np.abs(step) < 1e-14)
    np.testing.assert_allclose(plant.exact_pose(), forward_kinematics(geom, plant.lengths),
                               rtol=0, atol=1e-12)


def test_measurements_are_deterministic_noisy_and_quantised(params, geom):
    def record(seed):
        plant, rng = HydraulicPlant(params, geom), np.random.default_rng(seed)
        plant.reset(MID)
        out = []
        for i in range(300):
            plant.step((math.sin(i / 30), math.cos(i / 45)), DT)
            out.append(plant.measure(rng))
        return np.array(out), plant.lengths

    a, la = record(7)
    b, lb = record(7)
    c, _ = record(8)
    assert np.array_equal(a, b) and np.array_equal(la, lb)
    assert not np.array_equal(a, c)
    res = params.sensor_resolution_m
    np.testing.assert_allclose(a / res, np.round(a / res), rtol=0, atol=1e-6)
    # noise about the configured size around the truth
    plant, rng = HydraulicPlant(params, geom), np.random.default_rng(0)
    samples = np.array([plant.measure(rng) for _ in range(4000)]) - plant.lengths
    assert np.std(samples) == pytest.approx(
        math.hypot(params.sensor_noise_std_m, res / math.sqrt(12)), rel=0.1)
    exact = HydraulicPlant(params.replace(sensor_noise_std_m=0.0, sensor_resolution_m=0.0), geom)
    assert np.array_equal(exact.measure(rng), exact.lengths)


def test_read_sensors_is_measure_in_plain_floats(params, geom):
    """The simulator's 1 kHz reading: the same numbers from the same generator as
    ``measure``, as two Python floats (no numpy scalar reaches the wire encoder)."""
    readings = []
    for read in (lambda plant, rng: plant.measure(rng).tolist(), HydraulicPlant.read_sensors):
        plant, rng = HydraulicPlant(params, geom), np.random.default_rng(3)
        plant.reset(MID)
        out = []
        for i in range(600):  # past a noise block
            plant.step((math.sin(i / 30), 0.5), DT)
            out.append(tuple(read(plant, rng)))
        readings.append(out)
    assert readings[0] == readings[1]
    assert all(type(v) is float for pair in readings[1] for v in pair)
    exact = HydraulicPlant(params.replace(sensor_noise_std_m=0.0, sensor_resolution_m=0.0), geom)
    l1, l2 = exact.read_sensors(np.random.default_rng(0))
    assert (l1, l2) == tuple(exact.lengths.tolist()) and type(l1) is float


def test_set_payload_keeps_the_state_and_changes_the_load(params, geom):
    plant = HydraulicPlant(params, geom)
    plant.reset((0.0, math.radians(60.0)))
    run(plant, (-0.5, -0.5), 0.05)
    lengths, before = plant.lengths, plant.pressures[:, 1].copy()
    plant.set_payload(3.0)
    assert np.array_equal(plant.lengths, lengths) and plant.params.payload_mass_kg == 3.0
    run(plant, (0.0, 0.0), 0.01)
    assert np.all(plant.pressures[:, 1] > before)  # heavier: more annulus pressure to hold
    with pytest.raises(ValueError, match='payload_mass_kg'):
        plant.set_payload(-1.0)


def test_reset_accepts_its_own_pose_at_a_stop(params, geom):
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    run(plant, (1.0, -1.0), 0.5)  # onto the theta stop
    assert plant.at_joint_limit[0]
    pose = plant.pose
    plant.reset(pose)
    assert plant.pose == pytest.approx(pose, abs=HINGE_TOL)
    with pytest.raises(ValueError, match='hinge'):
        plant.reset((pose[0] + 0.01, pose[1]))


def test_sensor_noise_is_the_generators_normals_in_order(params, geom):
    """Drawn in blocks for speed, the readings are what two normals per call would give
    (a seed reproduces a run), across block boundaries and a change of generator."""
    plant = HydraulicPlant(params, geom)
    plant.reset(MID)
    quantum, std = params.sensor_resolution_m, params.sensor_noise_std_m
    true = np.array(plant.lengths)
    for seed in (1, 2):
        rng, same = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(1100):  # more than two blocks
            expected = np.round((true + same.normal(0.0, std, 2)) / quantum) * quantum
            assert np.array_equal(plant.measure(rng), expected)
