"""The gentle return on the shipped plant: the controller's supervisor (elbow_control) and
the hydraulic model (elbow_plant_sim) in one closed loop on a FakeClock, no ROS.

The arm holds the trapezoids' start pose A; the measurements stop for 2 s (fk_node gone)
while the reference moves on to the plateau B; the supervisor closes the valves (its
watchdog's zeros) and the arm holds at A. When the measurements come back, the tracked
reference starts at A and joins B at resume_max_rate_rad_s per joint: the rods move at no
more than that rate through the worst Jacobian of the workspace, the valves stay far from
saturation. At the parameter's maximum (3 rad/s) the same return is a full-duty lurch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from elbow_common.clock import FakeClock
from elbow_common.params import defaults
from elbow_common.sources import Publisher
from elbow_common.stamps import split_ns
from elbow_control.references import PAPER_TRAPEZOID
from elbow_control.supervisor import RUNNING, TIMEOUT, ControllerSupervisor, controller_params
from elbow_fk import kinematics
from elbow_plant_sim.hydraulics import HydraulicPlant, PlantParams

GEOM = kinematics.Geometry.from_yaml()
A, B = PAPER_TRAPEZOID['start'], PAPER_TRAPEZOID['plateau']
PERIOD = 0.001
FK, REFERENCE = b'\x01' * 16, b'\x03' * 16


def worst_rod_speed(rate_rad_s: float) -> float:
    """max over the workspace (0.25 deg grid) of |dl_i/dtheta| + |dl_i/dphi|, x the rate [m/s]."""
    theta, phi = np.meshgrid(np.radians(np.arange(-70.0, 70.001, 0.25)),
                             np.radians(np.arange(0.0, 90.001, 0.25)))
    jac = kinematics.jacobian(GEOM, theta.ravel(), phi.ravel())
    return float(np.max(np.abs(jac).sum(axis=-1))) * rate_rad_s


def outage(resume_rate: float) -> dict:
    params = {**defaults(controller_params()), 'resume_max_rate_rad_s': resume_rate}
    clock = FakeClock()
    graph = {'elbow_angles': [Publisher(FK, '/fk_node')],
             'reference_angles': [Publisher(REFERENCE, '/reference_node')]}
    sup = ControllerSupervisor(params, GEOM, clock, lambda topic: graph[topic])
    plant = HydraulicPlant(PlantParams.defaults(), GEOM)
    plant.reset(A)
    duty = (0.0, 0.0)
    out = {'duty': [], 'rod_speed': [], 'tracked': [], 'pose': []}

    def stamp():
        return split_ns(round(clock.stamp_now() * 1e9))

    for k in range(round(7.0 / PERIOD)):
        t = k * PERIOD
        clock.advance(PERIOD)
        if k % 10 == 0:  # the 100 Hz reference: A, then (during the outage) on to B
            ramp = min(max((t - 1.2) / 1.5, 0.0), 1.0)
            sup.on_reference(REFERENCE, *stamp(), *(a + (b - a) * ramp for a, b in zip(A, B)))
        if 1.0 <= t < 3.0:  # no measurement: the watchdog closes the valves
            if k % 10 == 0:
                held = sup.watchdog()
                if held is not None:
                    duty = held.duty
        else:
            cycle = sup.on_measurement(FK, *stamp(), *plant.pose)
            duty = cycle.duty
            if t >= 3.0:
                out['duty'].append(duty)
                out['tracked'].append(cycle.reference)
                out['rod_speed'].append(plant.velocities)
                out['pose'].append(plant.pose)
        if k == round(2.9 / PERIOD):
            assert sup.mode == TIMEOUT and duty == (0.0, 0.0)
            out['held_at'] = plant.pose
        plant.step(duty, PERIOD)
    assert sup.mode == RUNNING
    return {key: np.array(value) for key, value in out.items()}


def test_after_a_two_second_outage_the_arm_returns_gently():
    rate = defaults(controller_params())['resume_max_rate_rad_s']
    run = outage(rate)
    np.testing.assert_allclose(run['held_at'], A, atol=1e-3)  # closed valves held the arm
    np.testing.assert_allclose(run['tracked'][0], run['held_at'], atol=rate * PERIOD + 1e-9)
    bound = worst_rod_speed(rate)
    rod = np.max(np.abs(run['rod_speed']))
    duty = np.max(np.abs(run['duty']))
    assert rod <= 1.1 * bound  # the rods follow the gentle reference (+ 10 % for the loop)
    assert duty < 0.6  # far from saturation
    np.testing.assert_allclose(run['pose'][-1], B, atol=math.radians(0.1))  # and it arrives
    print(f'\nshipped plant, gentle return at {rate} rad/s: rods max {rod * 1e3:.1f} mm/s '
          f'(bound {bound * 1e3:.1f} mm/s), |duty| max {duty:.3f}')


def test_the_same_outage_without_a_gentle_return_is_a_lurch():
    run = outage(3.0)
    rod = np.max(np.abs(run['rod_speed']))
    assert np.max(np.abs(run['duty'])) == 1.0 and rod > 0.05
    print(f'\nshipped plant, return at 3 rad/s: rods max {rod * 1e3:.1f} mm/s, duty saturated')


@pytest.mark.parametrize('rate', [0.1, 0.2])
def test_a_lower_resume_rate_is_slower_still(rate):
    run = outage(rate)
    assert np.max(np.abs(run['rod_speed'])) <= 1.1 * worst_rod_speed(rate)
