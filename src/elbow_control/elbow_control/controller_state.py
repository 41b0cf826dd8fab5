"""elbow_msgs/ControllerState as CDR bytes, written into a reused buffer without rclpy.

controller_node publishes it at ``state_rate_hz`` (100 Hz) and on every mode change. As an
rclpy message it cost ~60 us per publish in the loop (the Python-to-C conversion of 20
fields, from cold caches), in the cycle that also carries the 100 Hz reference and
joint_states: the encoder writes the same bytes in ~10 us. The layout is XCDR1, little
endian, as rmw_fastrtps writes it (a test checks every byte against
``rclpy.serialization.serialize_message``):

    offset (after the 4-byte encapsulation header)
    0    int32 header.stamp.sec, uint32 header.stamp.nanosec
    8    uint32 length of header.frame_id (NUL included), the bytes, NUL
    m    uint8 mode
    ..   padding to a multiple of 8
    v    18 float64: reference_theta, reference_phi, measured_theta, measured_phi, then the
         pairs reference_length, measured_length, error, p_term, i_term, d_term, duty
    v+144  2 bool: saturated
"""

from __future__ import annotations

import struct

from elbow_common.wire import CDR_LE
from elbow_control.supervisor import Cycle

_STAMP = struct.Struct('<iI')
_ZEROS = (0.0,) * 14


class ControllerStateEncoder:
    """``encode(cycle)``: the ControllerState of one controller decision (Cycle), frame
    ``frame_id``, as the bytes ``publisher.publish`` sends. A cycle without the law's output
    (the valves held closed) has zero lengths, terms and duty and nothing saturated."""

    def __init__(self, frame_id: str):
        name = frame_id.encode('utf-8') + b'\x00'
        mode_at = 12 + len(name)
        pad = -(mode_at + 1) % 8
        self._body = struct.Struct(f'<B{pad}x18d2?')
        self._body_at = 4 + mode_at
        self._buf = bytearray(self._body_at + self._body.size)
        self._buf[:4] = CDR_LE
        struct.pack_into('<I', self._buf, 12, len(name))
        self._buf[16:16 + len(name)] = name

    def encode(self, cycle: Cycle) -> bytes:
        _STAMP.pack_into(self._buf, 4, cycle.sec, cycle.nanosec)
        reference = cycle.reference or (0.0, 0.0)
        measured = cycle.measured or (0.0, 0.0)
        out = cycle.law
        if out is None:
            self._body.pack_into(self._buf, self._body_at, cycle.mode, *reference, *measured,
                                 *_ZEROS, False, False)
        else:
            a, b = out.pid
            self._body.pack_into(
                self._buf, self._body_at, cycle.mode, *reference, *measured,
                *out.reference_length, *out.measured_length, *out.error,
                a.p, b.p, a.i, b.i, a.d, b.d, *out.duty, bool(a.saturated), bool(b.saturated))
        return bytes(self._buf)
