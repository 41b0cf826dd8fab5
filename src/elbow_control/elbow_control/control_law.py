"""The paper's control block (Fig. 4b) without ROS: poses -> elongation errors -> two PIDs.

Shared by controller_node and the offline closed loop, so the graph and the
harness run exactly the same law.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from elbow_control.pid import Pid, PidGains, PidOutput, PidState
from elbow_fk import kinematics


class ControlOutput(NamedTuple):
    """One cycle of the law, in plain floats: it runs at 1 kHz, where three numpy arrays a
    cycle would cost more from cold caches than the two PIDs (docs/performance.md)."""
    duty: tuple[float, float]  # valve duty cycles, [-1, 1]
    reference_length: tuple[float, float]  # l_i* [m]
    measured_length: tuple[float, float]  # l_i [m]
    error: tuple[float, float]  # errorl_i = l_i - l_i* (Eq. 5) [m]
    pid: tuple[PidOutput, PidOutput]


class ElbowController:
    """One PID per piston on the elongation error.

    The PIDs act on the tracking error l_i* - l_i (= -errorl_i, so positive gains
    extend a piston that is too short) with the derivative on the measured
    elongation, so a reference step causes no derivative kick. ``update`` checks all its
    inputs before either PID moves: a refused call (ValueError) changes nothing.
    """

    def __init__(self, geometry: kinematics.Geometry, gains: PidGains):
        self.geometry = geometry
        self.kinematics = kinematics.ScalarKinematics(geometry)
        self.pids = (Pid(gains), Pid(gains))

    def reset(self):
        for pid in self.pids:
            pid.reset()

    def set_gains(self, gains: PidGains):
        for pid in self.pids:
            pid.set_gains(gains)

    @property
    def states(self) -> tuple[PidState, PidState]:
        """Snapshots of both PIDs (``Pid.state``)."""
        return self.pids[0].state, self.pids[1].state

    def update(self, reference, measured, dt: float) -> ControlOutput:
        values = (*reference, *measured, dt)
        if not all(math.isfinite(v) for v in values) or not dt > 0.0:
            raise ValueError(f'ElbowController.update: reference {tuple(reference)!r}, measured '
                             f'{tuple(measured)!r} [rad] must be finite and dt {dt!r} > 0 s')
        lengths = self.kinematics.lengths
        r1, r2 = lengths(float(reference[0]), float(reference[1]))
        m1, m2 = lengths(float(measured[0]), float(measured[1]))
        e1, e2 = m1 - r1, m2 - r2
        outs = (self.pids[0].update(-e1, dt, measurement=m1),
                self.pids[1].update(-e2, dt, measurement=m2))
        return ControlOutput((float(outs[0].u), float(outs[1].u)), (r1, r2), (m1, m2), (e1, e2), outs)


class ReferenceExtrapolator:
    """The reference between its samples: a first-order hold.

    reference_node publishes samples (stamp, theta*, phi*) at its own rate, slower than the
    control loop. Holding each sample until the next (zero-order hold) gives the PIDs a
    staircase: every step of a ramp kicks the duty. ``at(t)`` instead continues the slope
    of the last two samples for at most ``max_horizon_s`` after the last one (exact on the
    paper's trapezoids except within one sample period of a corner), then holds.

    A slope steeper than ``max_rate_rad_s`` on either axis is taken as a step (a step
    profile, a profile restarted from t = 0): that sample is held, never extended. An
    extended value outside ``limits`` is not used either: the last sample is returned and
    ``held_outside_limits`` counts it. Either way the answer is a reference the node has
    validated or a point on the segment it came from; nothing is clipped.
    """

    def __init__(self, limits, max_horizon_s: float, max_rate_rad_s: float):
        (self._th_lo, self._th_hi), (self._ph_lo, self._ph_hi) = limits
        self.max_horizon_s = float(max_horizon_s)
        self.max_rate_rad_s = float(max_rate_rad_s)
        self.held_outside_limits = 0
        self.reset()

    def reset(self):
        self._last: tuple[float, float, float] | None = None  # (stamp, theta, phi)
        self._rate = (0.0, 0.0)

    @property
    def last_sample(self) -> tuple[float, float] | None:
        return None if self._last is None else self._last[1:]

    def add(self, stamp: float, theta: float, phi: float) -> None:
        """A validated reference sample stamped ``stamp`` [s]."""
        last, rate = self._last, (0.0, 0.0)
        if last is not None:
            gap = stamp - last[0]
            if 0.0 < gap <= self.max_horizon_s:  # consecutive samples, not a pause
                rate = ((theta - last[1]) / gap, (phi - last[2]) / gap)
                if abs(rate[0]) > self.max_rate_rad_s or abs(rate[1]) > self.max_rate_rad_s:
                    rate = (0.0, 0.0)
        self._last, self._rate = (stamp, theta, phi), rate

    def at(self, t: float) -> tuple[float, float]:
        """The reference at time ``t`` [s] (a measurement's stamp); needs one sample first."""
        stamp, theta, phi = self._last
        ahead = min(max(t - stamp, 0.0), self.max_horizon_s)
        if ahead == 0.0 or self._rate == (0.0, 0.0):
            return theta, phi
        th, ph = theta + self._rate[0] * ahead, phi + self._rate[1] * ahead
        if not (self._th_lo <= th <= self._th_hi and self._ph_lo <= ph <= self._ph_hi):
            self.held_outside_limits += 1
            return theta, phi
        return th, ph


class GentleReturn:
    """The reference the controller tracks right after (re)starting: it begins at the
    measured pose and moves towards the live reference at no more than ``max_rate_rad_s``
    on either joint, until it has caught up; from then on it is the live reference.

    Without it, control resuming after a fault, a timeout or a reset jumps to wherever the
    reference went meanwhile: a full-duty lurch of both rods (measured: 77-83 mm/s of
    piston speed and 103 deg/s of joint speed after a 2 s stall, against 21-36 mm/s on the
    trapezoid's ramps).
    """

    def __init__(self, max_rate_rad_s: float):
        self.max_rate_rad_s = float(max_rate_rad_s)
        self._tracked: tuple[float, float] | None = None  # None: caught up (or never started)

    @property
    def joining(self) -> bool:
        return self._tracked is not None

    def start(self, measured: tuple[float, float]) -> None:
        self._tracked = (float(measured[0]), float(measured[1]))

    def __call__(self, live: tuple[float, float], dt: float) -> tuple[float, float]:
        tracked = self._tracked
        if tracked is None:
            return live
        step = self.max_rate_rad_s * max(dt, 0.0)
        out = []
        caught_up = True
        for current, target in zip(tracked, live):
            delta = target - current
            if abs(delta) > step:
                caught_up = False
                current += step if delta > 0 else -step
            else:
                current = target
            out.append(current)
        if caught_up:
            self._tracked = None
            return live
        self._tracked = (out[0], out[1])
        return self._tracked
