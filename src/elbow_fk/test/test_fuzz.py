"""Property-based fuzzing of the forward kinematics (from the old tests/test_fuzz.py):

* exact FK on *arbitrary* elongations (not only IK images): a workspace pose (within its
  documented 0.5 deg slack) that reproduces them to 1 nm, or a clear
  UnreachableLengthsError -- never a wrong or NaN pose;
* the shipped neural FK (onnxruntime, as fk_node runs it) on random workspace poses: finite
  and within the self-test's limit, within 0.05 deg after one Newton step, and finite for
  any finite input (fk_node's checks then see numbers, never NaN).

(IK -> exact FK round trips are in test_kinematics; every pose FkSolver publishes passing
the IK check is in test_fk_solver.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_common.params import defaults
from elbow_fk import kinematics as kin
from elbow_fk import network
from elbow_fk.fk_solver import fk_params

GEOM = kin.Geometry.from_yaml()
REACH = kin.check_workspace(GEOM)
LMIN, LMAX = float(np.min(REACH['length_min'])), float(np.max(REACH['length_max']))
FK_TOL = defaults(fk_params())['self_test_max_error_rad']  # what fk_node's self-test demands
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                      HealthCheck.function_scoped_fixture])

theta = st.floats(*GEOM.theta_limits, allow_nan=False)
phi = st.floats(*GEOM.phi_limits, allow_nan=False)


@settings(max_examples=300, **SETTINGS)
@given(st.floats(LMIN - 0.005, LMAX + 0.005), st.floats(LMIN - 0.005, LMAX + 0.005))
def test_exact_fk_on_arbitrary_lengths_is_right_or_refuses(l1, l2):
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        try:
            pose = np.asarray(solver(GEOM, np.array([l1, l2])))
        except kin.UnreachableLengthsError:
            continue
        assert np.all(np.isfinite(pose))
        assert GEOM.in_workspace(pose[0], pose[1], math.radians(0.5) + 1e-9)  # its documented slack
        np.testing.assert_allclose(kin.inverse_kinematics(GEOM, pose[0], pose[1]), [l1, l2],
                                   rtol=0, atol=1e-9)


@pytest.fixture(scope='module')
def onnx_fk():
    return network.OnnxForwardKinematics(network.DEFAULT_MODEL)


@settings(max_examples=200, **SETTINGS)
@given(theta, phi)
def test_neural_fk_is_finite_and_accurate_on_random_poses(onnx_fk, t, p):
    lengths = kin.inverse_kinematics(GEOM, t, p)
    angles = np.asarray(onnx_fk(np.asarray(lengths, dtype=float)))
    assert np.all(np.isfinite(angles))
    assert abs(angles[0] - t) < FK_TOL and abs(angles[1] - p) < FK_TOL
    refined = kin.newton_step(GEOM, np.asarray(lengths, dtype=float), angles)  # fk_node's default
    assert abs(refined[0] - t) < math.radians(0.05) and abs(refined[1] - p) < math.radians(0.05)


@settings(max_examples=200, **SETTINGS)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_neural_fk_output_is_finite_for_any_finite_input(onnx_fk, l1, l2):
    """Even 1 m rods (a mm/m mix-up): numbers come out, which fk_node's checks then refuse."""
    assert np.all(np.isfinite(onnx_fk(np.array([l1, l2]))))
    assert all(math.isfinite(v) for v in onnx_fk.pose(l1, l2))
