"""The serialized form of the three 1 kHz messages, encoded and decoded without rclpy.

PistonLengths, ElbowAngles and DutyCycles are all ``std_msgs/Header header`` followed by
two ``float64``. Taking them as raw CDR bytes and writing them back the same way skips
rclpy's conversion to and from Python message objects, which costs more than the control
work itself at 1 kHz (docs/performance.md, "Budget per hop"). The layout is the ROS 2
(XCDR1, little endian) one rmw_fastrtps uses; the tests check every byte against
``rclpy.serialization``, on Kilted and on Jazzy.

    offset (after the 4-byte encapsulation header)
    0   int32   header.stamp.sec
    4   uint32  header.stamp.nanosec
    8   uint32  length of header.frame_id, NUL included
    12  bytes   frame_id, NUL
    ..  padding to a multiple of 8
    a   float64 first value (l1, theta or f1)
    a+8 float64 second value (l2, phi or f2)
"""

from __future__ import annotations

import struct
from typing import NamedTuple

CDR_LE = b'\x00\x01\x00\x00'  # encapsulation: plain CDR, little endian, no options
_HEAD = struct.Struct('<iII')   # sec, nanosec, frame_id length
_PAIR = struct.Struct('<dd')


class MalformedMessage(ValueError):
    """Bytes that are not a Header + two float64 message in the expected encoding."""


class StampedPair(NamedTuple):
    sec: int
    nanosec: int
    frame_id: str
    first: float
    second: float


def _value_offset(frame_id_length: int) -> int:
    end = 12 + frame_id_length
    return end + (-end % 8)


def decode(data: bytes) -> StampedPair:
    """The header and the two values of a serialized PistonLengths / ElbowAngles /
    DutyCycles; MalformedMessage if the bytes are anything else."""
    if len(data) < 4 + 12 or data[:2] != CDR_LE[:2]:
        raise MalformedMessage(f'not a little-endian CDR message ({len(data)} bytes, '
                               f'encapsulation {data[:4].hex()})')
    sec, nanosec, length = _HEAD.unpack_from(data, 4)
    offset = _value_offset(length)
    if length < 1 or len(data) < 4 + offset + 16 or data[4 + 12 + length - 1] != 0:
        raise MalformedMessage(f'truncated or malformed message ({len(data)} bytes, '
                               f'frame_id length {length})')
    frame = data[16:16 + length - 1]
    try:
        frame_id = frame.decode('utf-8')
    except UnicodeDecodeError:
        raise MalformedMessage('frame_id is not UTF-8') from None
    first, second = _PAIR.unpack_from(data, 4 + offset)
    return StampedPair(sec, nanosec, frame_id, first, second)


class Encoder:
    """Writes messages with one fixed frame_id into a reused buffer: ``encode(sec, nanosec,
    a, b)`` returns the bytes ``publisher.publish`` sends as they are."""

    def __init__(self, frame_id: str):
        name = frame_id.encode('utf-8') + b'\x00'
        self.frame_id = frame_id
        self._offset = 4 + _value_offset(len(name))
        self._buf = bytearray(self._offset + 16)
        self._buf[:4] = CDR_LE
        struct.pack_into('<I', self._buf, 12, len(name))
        self._buf[16:16 + len(name)] = name
        self._stamp = struct.Struct('<iI')

    def encode(self, sec: int, nanosec: int, first: float, second: float) -> bytes:
        self._stamp.pack_into(self._buf, 4, sec, nanosec)
        _PAIR.pack_into(self._buf, self._offset, first, second)
        return bytes(self._buf)
