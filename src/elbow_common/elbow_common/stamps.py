"""Header stamps: conversions and the checks every consumer applies. No ROS import.

A stamp is (sec, nanosec) as in builtin_interfaces/Time. Every message derived from a
sensor sample carries that sample's stamp, so the age of an input, and the latency of
the loop, are measured against it.
"""

from __future__ import annotations

import math

from elbow_common.hazards import MAX_ROD_SPEED_M_S, travel_mm
from elbow_common.params import Param

NS_PER_S = 1_000_000_000


def stamp_seconds(sec: int, nanosec: int) -> float:
    return sec + nanosec * 1e-9


def split_ns(nanoseconds: int) -> tuple[int, int]:
    """nanoseconds since the epoch -> (sec, nanosec)."""
    return divmod(int(nanoseconds), NS_PER_S)


def stamp_problem(sec: int, nanosec: int) -> str | None:
    """The reason a stamp is malformed (None if well-formed): builtin_interfaces/Time
    requires 0 <= nanosec < 1e9, and an elbow sample always carries a positive time."""
    if not 0 <= nanosec < NS_PER_S:
        return 'invalid_stamp'
    if sec <= 0:
        return 'unstamped'
    return None


class StampGuard:
    """Rejects samples that are malformed, stamped in the future, too old, or not newer
    than the last accepted one. One guard per source: a sample from another source is
    judged against that source's history, never this one's (``SourceGuard`` keeps one per
    publisher)."""

    def __init__(self, max_age_s: float, max_lead_s: float):
        self.max_age_s = float(max_age_s)
        self.max_lead_s = float(max_lead_s)
        self._last = -math.inf

    def reset(self) -> None:
        self._last = -math.inf

    @property
    def last(self) -> float:
        """Stamp [s] of the last accepted sample (-inf before the first)."""
        return self._last

    def check(self, sec: int, nanosec: int, now_s: float, advance: bool = True) -> str | None:
        """None if the sample is acceptable (and, if ``advance``, remember its stamp), else
        the reason key: invalid_stamp, unstamped, stamp_from_future, stamp_too_old,
        out_of_order."""
        problem = stamp_problem(sec, nanosec)
        if problem:
            return problem
        stamp = stamp_seconds(sec, nanosec)
        if stamp > now_s + self.max_lead_s:
            return 'stamp_from_future'
        if stamp < now_s - self.max_age_s:
            return 'stamp_too_old'
        if stamp <= self._last:
            return 'out_of_order'
        if advance:
            self._last = stamp
        return None


def stamp_params(what: str = 'samples') -> list[Param]:
    """The stamp limits of a consumer of ``what``: both are safety limits (tighten-only).
    A sample is used only if it is at most ``max_stamp_age_s`` old: the rods may have moved
    by up to ``hazards.travel_mm`` of that age since it was taken (docs/safety.md)."""
    return [
        Param('max_stamp_age_s', 0.1, f'{what} whose header stamp is older than this are '
              f'refused [s]; safety limit: the rods move up to {MAX_ROD_SPEED_M_S * 1e3:.0f} mm/s '
              f'x this meanwhile ({travel_mm(0.1):.0f} mm at 0.1 s)', (0.001, 0.2), tighten_only=True),
        Param('max_stamp_lead_s', 0.01, f'{what} stamped further in the future than this are '
              'refused [s]; safety limit', (0.0, 0.1), tighten_only=True),
    ]


class Decimator:
    """Which samples of a stream to republish at ``rate_hz`` (controller_state, the true
    pose, joint_states): the first sample of each 1/rate_hz interval of stamp time. Nodes
    that decimate the same stream at the same rate so pick the same samples, and their
    decimated topics still pair up stamp for stamp. ``rate_hz`` 0: every sample."""

    def __init__(self, rate_hz: float):
        self._bucket: int | None = None
        self.set_rate(rate_hz)

    def set_rate(self, rate_hz: float) -> None:
        self._period_ns = int(round(1e9 / rate_hz)) if rate_hz > 0 else 0

    def due(self, sec: int, nanosec: int) -> bool:
        if not self._period_ns:
            return True
        bucket = (sec * NS_PER_S + nanosec) // self._period_ns
        if bucket == self._bucket:
            return False
        self._bucket = bucket
        return True
