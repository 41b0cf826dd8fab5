"""What elbow_visualizer draws, and when, without ROS: the pose from a joint state, the
duty cycles from the controller state, one scene per marker interval of pose stamps.

The markers are decimated by stamp (``elbow_common.stamps.Decimator``), not by a timer:
the first pose of each 1/``marker_rate_hz`` interval of stamp time is drawn, stamped with
its own stamp. So markers come only while poses come (a stopped graph's markers fade by
their lifetime), a replayed recording is drawn as it was recorded, and tests need no clock.
"""

from __future__ import annotations

import math
import struct

from elbow_common.names import PHI_JOINT, THETA_JOINT
from elbow_common.stamps import Decimator, stamp_problem, stamp_seconds
from elbow_description.scene import ElbowScene, Part
from elbow_fk.kinematics import Geometry

_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')


def cdr_stamp(data: bytes) -> tuple[int, int] | None:
    """(sec, nanosec) of a serialized message that starts with a std_msgs/Header (CDR, either
    byte order), read without deserializing the rest; None if ``data`` is too short or not
    plain CDR."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    return (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)


class ArmView:
    """The latest duty cycles, and the parts to draw for a pose.

    ``duty`` is (f1, f2) of the latest accepted controller state (None before any); a pose
    stamped within ``duty_max_age_s`` of it colours the pistons by it, any other pose draws
    them as unknown. Rejections are reason keys (strings), for the node's diagnostics.
    """

    def __init__(self, geometry: Geometry, marker_rate_hz: float, duty_max_age_s: float):
        self.scene = ElbowScene(geometry)
        self.duty_max_age_s = float(duty_max_age_s)
        self.duty: tuple[float, float] | None = None
        self.duty_stamp = -math.inf  # [s]
        self._decimator = Decimator(marker_rate_hz)
        self._names: list[str] | None = None
        self._indices: tuple[int, int] | None = None

    def set_rate(self, marker_rate_hz: float) -> None:
        self._decimator.set_rate(marker_rate_hz)

    def on_duty(self, sec: int, nanosec: int, f1: float, f2: float) -> str | None:
        """Take the duty cycles of a controller state; the reason if refused (the previous
        duty stays)."""
        if stamp_problem(sec, nanosec):
            return stamp_problem(sec, nanosec)
        if not (-1.0 <= f1 <= 1.0 and -1.0 <= f2 <= 1.0):  # NaN fails too
            return 'bad_duty'
        self.duty, self.duty_stamp = (f1, f2), stamp_seconds(sec, nanosec)
        return None

    def due(self, sec: int, nanosec: int) -> bool:
        """True for the first pose of each marker interval of stamp time (then ``draw`` it)."""
        return self._decimator.due(sec, nanosec)

    def duty_at(self, stamp_s: float) -> tuple[float, float] | None:
        """The duty to colour a pose stamped ``stamp_s`` with (None: unknown)."""
        if self.duty is not None and abs(stamp_s - self.duty_stamp) <= self.duty_max_age_s:
            return self.duty
        return None

    def draw(self, sec: int, nanosec: int, names, positions) -> tuple[Part, ...] | str:
        """The parts for the pose of a joint state (``names`` and ``positions`` of
        sensor_msgs/JointState: theta and phi are found by their joint names, in any order
        among other joints), or the reason it cannot be drawn."""
        problem = stamp_problem(sec, nanosec)
        if problem:
            return problem
        if names != self._names:
            self._names = list(names)
            try:
                self._indices = (self._names.index(THETA_JOINT), self._names.index(PHI_JOINT))
            except ValueError:
                self._indices = None
        if self._indices is None:
            return 'no_pose_joints'
        if len(positions) != len(names):
            return 'malformed'
        theta, phi = positions[self._indices[0]], positions[self._indices[1]]
        if not (math.isfinite(theta) and math.isfinite(phi)):
            return 'non_finite'
        return self.scene.parts(theta, phi, self.duty_at(stamp_seconds(sec, nanosec)))
