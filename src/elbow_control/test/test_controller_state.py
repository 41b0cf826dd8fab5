"""The raw controller_state is what rclpy would have sent: every field, byte for byte."""

import math

import numpy as np
import pytest
from elbow_msgs.msg import ControllerState
from rclpy.serialization import deserialize_message, serialize_message

from elbow_control.control_law import ControlOutput
from elbow_control.controller_state import ControllerStateEncoder
from elbow_control.pid import PidOutput
from elbow_control.supervisor import Cycle

RUNNING = Cycle(mode=ControllerState.MODE_RUNNING, duty=(0.25, -1.0), sec=1_800_000_000,
                nanosec=123_456_789, measured=(0.1, 0.7), reference=(0.2, 0.8),
                law=ControlOutput(duty=(0.25, -1.0), reference_length=(0.061, 0.062),
                                  measured_length=(0.0605, 0.0631), error=(-0.0005, 0.0011),
                                  pid=(PidOutput(0.25, 0.2, 0.04, 0.01, False),
                                       PidOutput(-1.0, -1.3, -0.1, 1e-300, True))))
HELD = Cycle(mode=ControllerState.MODE_TIMEOUT, duty=(0.0, 0.0), sec=7, nanosec=0,
             measured=(-0.3, 1.5))  # no reference, no law: valves held closed
FAULT = Cycle(mode=ControllerState.MODE_FAULT, duty=(0.0, 0.0), sec=2 ** 31 - 1,
              nanosec=999_999_999, reference=(math.inf, math.nan))


def expected(cycle: Cycle, frame: str) -> ControllerState:
    """The message field by field, as the interface documents it."""
    msg = ControllerState()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = cycle.sec, cycle.nanosec
    msg.mode = cycle.mode
    msg.reference_theta, msg.reference_phi = cycle.reference or (0.0, 0.0)
    msg.measured_theta, msg.measured_phi = cycle.measured or (0.0, 0.0)
    out = cycle.law
    if out is not None:
        a, b = out.pid
        msg.reference_length[:] = out.reference_length
        msg.measured_length[:] = out.measured_length
        msg.error[:] = out.error
        msg.p_term[:], msg.i_term[:], msg.d_term[:] = (a.p, b.p), (a.i, b.i), (a.d, b.d)
        msg.duty[:] = out.duty
        msg.saturated = [a.saturated, b.saturated]
    return msg


def without_padding(data: bytes, frame: str) -> bytes:
    """The bytes less the alignment padding after mode (rclpy leaves it uninitialised)."""
    mode_end = 4 + 12 + len(frame.encode()) + 1 + 1
    values_at = 4 + 8 * -(-(mode_end - 4) // 8)
    return data[:mode_end] + data[values_at:]


@pytest.mark.parametrize('frame', ['elbow_base', '', 'x' * 7, 'ünïcode'])
@pytest.mark.parametrize('cycle', [RUNNING, HELD, FAULT], ids=['running', 'held', 'fault'])
def test_encoded_state_is_what_rclpy_serialises(cycle, frame):
    encoder = ControllerStateEncoder(frame)
    ours = encoder.encode(cycle)
    assert without_padding(ours, frame) == without_padding(serialize_message(expected(cycle, frame)), frame)
    back = deserialize_message(ours, ControllerState)
    want = expected(cycle, frame)
    for field in ControllerState.get_fields_and_field_types():
        got, exp = getattr(back, field), getattr(want, field)
        if field == 'header':
            assert (got.frame_id, got.stamp.sec, got.stamp.nanosec) == (exp.frame_id, exp.stamp.sec, exp.stamp.nanosec)
        else:
            np.testing.assert_array_equal(np.asarray(got), np.asarray(exp), err_msg=field)
    # the buffer is reused: a held cycle after a running one leaves nothing of it behind
    assert encoder.encode(RUNNING) and deserialize_message(encoder.encode(HELD), ControllerState).duty.tolist() == [0.0, 0.0]
