"""plant_sim_node in-process on simulated time (elbow_driver.testing): the simulator's own
parameters and ~/true_angles; the driver contract itself is DriverNode's
(elbow_driver/test/test_driver_node.py)."""

from __future__ import annotations

import numpy as np
import pytest
from elbow_msgs.msg import ElbowAngles

from elbow_common.params import ConfigError, defaults
from elbow_common.testing import InProcess
from elbow_driver.driver_node import driver_params
from elbow_driver.testing import DRIVER_TEST_ARGS, DriverProbe, stamp_of, values_of
from elbow_fk.kinematics import Geometry, inverse_kinematics
from elbow_plant_sim.hydraulics import MODEL_PARAMS, PlantParams
from elbow_plant_sim.plant_sim_node import RUNTIME_SETTABLE, PlantSimNode, sim_params


def start(ros):
    node = ros.add(PlantSimNode(context=ros.context))
    return node, DriverProbe(ros, node)


def flex(probe, samples=40, duty=(-0.6, -0.6)):
    """Answer ``samples`` samples with ``duty`` (both rods retract: the arm flexes)."""
    for _ in range(samples):
        probe.send(*duty, stamp=stamp_of(probe.step()))


def test_the_node_declares_the_model_and_its_own_parameters():
    node_params = {p.name for p in sim_params()}
    model = {p.name for p in MODEL_PARAMS}
    assert node_params - model == {'random_seed', 'truth_rate_hz', 'geometry_file'}
    everything = defaults(sim_params() + driver_params())
    own = set(everything) - model
    assert PlantParams.from_ros_params(everything, ignore=own) == PlantParams.defaults()
    assert everything['sensor_rate_hz'] == 1000.0 and everything['command_timeout_s'] == 0.05
    assert everything['geometry_file'] == '' and isinstance(everything['random_seed'], int)
    assert RUNTIME_SETTABLE == ('payload_mass_kg', 'payload_distance_m')


def test_payload_is_settable_at_run_time_and_the_state_is_kept():
    with InProcess(DRIVER_TEST_ARGS) as ros:
        node, probe = start(ros)
        flex(probe)
        plant = node.arm.plant
        pose, lengths, velocities = plant.pose, plant.lengths, plant.velocities
        assert pose[1] > 0.01 and np.all(velocities < 0.0)  # flexing, moving
        [mass, distance] = probe.set_parameters(payload_mass_kg=2.5, payload_distance_m=0.3)
        assert mass.successful and distance.successful
        assert node.arm.model.payload_mass_kg == 2.5 and node.arm.model.payload_distance_m == 0.3
        assert node.arm.plant is plant and plant.params.payload_mass_kg == 2.5
        assert np.array_equal(plant.pose, pose) and np.array_equal(plant.lengths, lengths)
        assert np.array_equal(plant.velocities, velocities)  # not stopped by the change
        [bad] = probe.set_parameters(payload_mass_kg=-1.0)
        assert not bad.successful and node.arm.model.payload_mass_kg == 2.5
        status = probe.report(lambda s: values_of(s)['parameter_changes'] == '2')
        assert values_of(status)['at_end_stop'] == '[False, False]'


def test_true_angles_at_its_rate_with_the_samples_stamp():
    """At truth_rate_hz the first sample of each 1/rate interval of stamps goes out."""
    with InProcess(DRIVER_TEST_ARGS + ['-p', 'truth_rate_hz:=333.333333333']) as ros:
        node, probe = start(ros)
        truth = []
        probe.probe.create_subscription(ElbowAngles, '/plant_sim_node/true_angles', truth.append, 10)
        ros.spin_until(lambda: probe.probe.count_publishers('/plant_sim_node/true_angles') >= 1,
                       'true_angles discovered')
        samples = []
        for _ in range(9):
            sample = probe.step()
            samples.append(sample)
            probe.send(-0.6, -0.5, stamp=stamp_of(sample))
        period_ns = 3_000_000
        buckets = [(s[0] * 10**9 + s[1]) // period_ns for s in map(stamp_of, samples)]
        picked = [i for i, b in enumerate(buckets) if i == 0 or b != buckets[i - 1]]
        assert 3 <= len(picked) <= 4  # 9 samples 1 ms apart: one in each 3 ms interval
        ros.spin_until(lambda: len(truth) >= len(picked), 'the true poses')
        ros.spin_for(5)
        assert [stamp_of(t) for t in truth] == [stamp_of(samples[i]) for i in picked]
        geometry = Geometry.from_yaml()
        for t, i in zip(truth, picked):
            assert t.header.frame_id == 'elbow_base'
            # the true pose of that sample: the sample is its lengths plus sensor noise
            true_lengths = inverse_kinematics(geometry, t.theta, t.phi)
            assert np.allclose(true_lengths, [samples[i].l1, samples[i].l2], atol=3e-5)
        assert truth[-1].phi > truth[0].phi  # moving: three different poses


def test_a_read_only_physical_parameter_is_refused_at_run_time():
    with InProcess(DRIVER_TEST_ARGS) as ros:
        node, probe = start(ros)
        [result] = probe.set_parameters(supply_pressure_pa=6.0e6)
        assert not result.successful
        assert node.params['supply_pressure_pa'] == 7.0e6 and node.arm.model.supply_pressure_pa == 7.0e6
        assert node.params.changes == 0


def test_an_unknown_start_up_override_is_refused_with_a_close_match():
    with InProcess(DRIVER_TEST_ARGS + ['-p', 'payload_mas_kg:=1.0']) as ros:
        with pytest.raises(ConfigError, match=r'-p payload_mas_kg:=1.0: plant_sim_node has no '
                                              r'parameter payload_mas_kg \(did you mean payload_mass_kg\?\)'):
            PlantSimNode(context=ros.context)
