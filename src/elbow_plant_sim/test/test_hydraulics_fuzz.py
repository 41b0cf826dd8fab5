"""The plant under hypothesis (ported from the old tests/test_hydraulics.py and the plant
part of tests/test_fuzz.py):

* random valid duty sequences: the state stays finite and inside the stroke and hinge
  limits, a closed valve holds exactly, a rod never moves against its duty, and never
  faster than the driver's hazard figure (``MAX_ROD_SPEED_M_S``);
* random sequences mixing valid and invalid duties/periods: every invalid one raises and
  leaves the state exactly as it was.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_common.hazards import MAX_ROD_SPEED_M_S
from elbow_fk.kinematics import Geometry
from elbow_plant_sim.hydraulics import HydraulicPlant, PlantParams

MID = (0.0, math.radians(45.0))
HINGE_TOL = 1e-3  # rad: hinges act on the tracked pose; the exact FK may lead it by ~3e-4
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                      HealthCheck.function_scoped_fixture])


@pytest.fixture(scope='module')
def geom():
    return Geometry.from_yaml()


@pytest.fixture(scope='module')
def params():
    return PlantParams.defaults()


duty_value = st.one_of(st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]),
                       st.floats(-1.0, 1.0, allow_nan=False))
segment = st.tuples(duty_value, duty_value, st.integers(1, 60),
                    st.sampled_from([1e-3, 1e-3, 0.35e-3, 2.5e-3]))


@settings(max_examples=30, **SETTINGS)
@given(segments=st.lists(segment, min_size=1, max_size=8),
       tight=st.booleans(), payload=st.sampled_from([0.0, 0.5, 4.0]),
       start=st.tuples(st.floats(-1.2, 1.2), st.floats(0.0, 1.57)))
def test_fuzz_state_stays_finite_and_inside_the_limits(params, geom, segments, tight, payload,
                                                       start):
    if tight:
        params = params.replace(stroke_min_m=(0.0, 0.005), stroke_max_m=(0.060, 0.065),
                                initial_theta_rad=MID[0], initial_phi_rad=MID[1])
    plant = HydraulicPlant(params.replace(payload_mass_kg=payload), geom)
    try:
        plant.reset(start)
    except ValueError:  # a start outside the tight strokes
        plant.reset(MID)
    (tmin, tmax), (pmin, pmax) = plant.hinge_limits
    lo, hi = np.array(params.stroke_min_m), np.array(params.stroke_max_m)
    for f1, f2, steps, dt in segments:
        for _ in range(steps):
            held = plant.lengths
            plant.step((f1, f2), dt)
            lengths = plant.lengths
            assert np.all(np.isfinite(lengths)) and np.all(np.isfinite(plant.velocities))
            assert np.all(np.isfinite(plant.pressures))
            assert np.all(lengths >= lo) and np.all(lengths <= hi)
            assert np.all(np.abs(plant.velocities) <= MAX_ROD_SPEED_M_S)
            for i, f in enumerate((f1, f2)):
                if f == 0.0:
                    assert lengths[i] == held[i]  # a closed valve holds exactly
                else:  # never moves against its duty
                    assert (lengths[i] - held[i]) * f >= 0.0
        theta, phi = plant.pose
        assert tmin - HINGE_TOL <= theta <= tmax + HINGE_TOL
        assert pmin - HINGE_TOL <= phi <= pmax + HINGE_TOL


junk_duty = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 1.0000001, -1.5, 7.0]),
                      st.floats(1.0, 1e300, exclude_min=True))
step_in = st.one_of(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.sampled_from([1e-3, 5e-4, 2e-3])),
    st.tuples(junk_duty, st.floats(-1.0, 1.0), st.just(1e-3)),
    st.tuples(st.floats(-1.0, 1.0), junk_duty, st.just(1e-3)),
    st.tuples(st.just(0.5), st.just(0.5), st.sampled_from([0.0, -1e-3, math.nan, math.inf])))  # 0 is valid


@settings(max_examples=60, **SETTINGS)
@given(st.lists(step_in, min_size=1, max_size=60))
def test_plant_refuses_invalid_input_and_stays_finite(params, geom, seq):
    plant = HydraulicPlant(params, geom)
    for f1, f2, dt in seq:
        valid = all(math.isfinite(v) and abs(v) <= 1.0 for v in (f1, f2)) and math.isfinite(dt) and dt >= 0
        state = (plant.lengths.copy(), plant.velocities.copy(), plant.time)
        if valid:
            plant.step((f1, f2), dt)
        else:
            with pytest.raises(ValueError):
                plant.step((f1, f2), dt)
            assert np.array_equal(plant.lengths, state[0]) and np.array_equal(plant.velocities, state[1])
            assert plant.time == state[2]
        assert np.all(np.isfinite(plant.lengths)) and np.all(np.isfinite(plant.velocities))
        assert np.all(plant.lengths >= np.array(params.stroke_min_m))
        assert np.all(plant.lengths <= np.array(params.stroke_max_m))
