"""The raw CDR of the three 1 kHz messages is byte for byte what rclpy serialises."""

import struct

import pytest
from elbow_msgs.msg import DutyCycles, ElbowAngles, PistonLengths
from rclpy.serialization import deserialize_message, serialize_message

from elbow_common.wire import Encoder, MalformedMessage, decode

CASES = [('elbow_base', 1_800_000_000, 123_456_789, 0.0123, -0.0045),
         ('', 1, 0, 0.0, 0.0), ('a', 7, 999_999_999, 1e-300, -1e300),
         ('frame_with_seven', 2 ** 31 - 1, 5, float('inf'), float('nan')),
         ('ünïcode', 42, 42, 1.5, 2.5)]


def without_padding(data: bytes, frame: str) -> bytes:
    """The bytes less the alignment padding after frame_id (rclpy leaves it uninitialised)."""
    end = 4 + 12 + len(frame.encode()) + 1
    start_of_values = 4 + 8 * -(-(end - 4) // 8)
    return data[:end] + data[start_of_values:]


TYPES = [(PistonLengths, 'l1', 'l2'), (ElbowAngles, 'theta', 'phi'), (DutyCycles, 'f1', 'f2')]


@pytest.mark.parametrize('msg_type, first, second', TYPES)
@pytest.mark.parametrize('frame, sec, nanosec, a, b', CASES)
def test_encode_equals_rclpy(msg_type, first, second, frame, sec, nanosec, a, b):
    msg = msg_type()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    setattr(msg, first, a)
    setattr(msg, second, b)
    raw = serialize_message(msg)
    ours = Encoder(frame).encode(sec, nanosec, a, b)
    assert without_padding(ours, frame) == without_padding(raw, frame)
    out = decode(raw)
    assert (out.sec, out.nanosec, out.frame_id) == (sec, nanosec, frame)
    assert struct.pack('<dd', out.first, out.second) == struct.pack('<dd', a, b)
    back = deserialize_message(Encoder(frame).encode(sec, nanosec, a, b), msg_type)
    assert back.header.frame_id == frame and back.header.stamp.nanosec == nanosec


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00', b'\x00\x00\x00\x00' + bytes(40),
                                  Encoder('elbow_base').encode(1, 2, 3.0, 4.0)[:-1],
                                  b'\x00\x01\x00\x00' + struct.pack('<iiI', 1, 2, 10 ** 6) + bytes(16)])
def test_anything_else_is_malformed(data):
    with pytest.raises(MalformedMessage):
        decode(data)
