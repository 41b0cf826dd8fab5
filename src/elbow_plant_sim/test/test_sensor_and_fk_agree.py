"""The simulated sensor and fk_node's IK check agree: the check's tolerance is 4 sigma of
the sensor's noise (Gaussian noise plus the quantum's uniform error), so a sample of the
boundary of the workspace is refused by noise alone about 3.5e-5 of the time."""

import math

from elbow_common.params import defaults
from elbow_fk.fk_solver import fk_params
from elbow_plant_sim.hydraulics import MODEL_PARAMS


def test_ik_tolerance_is_four_sigma_of_the_sensor():
    model = defaults(MODEL_PARAMS)
    sigma = math.hypot(model['sensor_noise_std_m'], model['sensor_resolution_m'] / math.sqrt(12))
    tolerance = defaults(fk_params())['ik_tolerance_m']
    assert 3.9 * sigma < tolerance < 4.1 * sigma, (tolerance, sigma)
