"""Joint trajectories for reference_node (trajectory_msgs/JointTrajectory), without ROS:
validation, and the reference they give between their points.

reference_node hands ``plan`` the message as plain data (joint names, ``TrajectoryPoint``s,
the header stamp) with the time now and the reference it would publish at any time
(``reference_at``); it gets back a ``Trajectory`` (a ``references.Profile``: ``traj(t)``
for t since its start) or a ``TrajectoryRefused`` with a reason key (counted in
diagnostics as ``rejected_<reason>``) and one line saying what is wrong. A refused
trajectory changes nothing: the reference goes on as before.

Time. ``time_from_start`` of each point counts from ``header.stamp``; a zero stamp means
"start on receipt" (as joint_trajectory_controller reads it). A nonzero stamp in the future
is followed: the current reference goes on until then. A nonzero stamp in the past is
refused (starting late would jump into the middle of the trajectory; send 0 instead).

Path. The trajectory begins where the reference is at its start (the join): from there
to the first point over that point's time_from_start. A first point at time 0 must lie
within one publish period at the speed limit of that reference. Between points: cubic
Hermite when every point gives velocities (positions and velocities met exactly; the
join starts at velocity 0), linear when none does. Accelerations and efforts are checked
(sizes, finite) but not used. After the last point its positions are held.

Validation, each a reason:

* trajectory_unknown_joint: a name that is not a joint of the arm (JOINT_NAMES, as in
  the URDF); trajectory_joint_names: a joint missing or given twice;
* trajectory_empty: no points; trajectory_malformed: sizes that do not match the joint
  names, velocities on some points only, a Duration/Time with nanosec >= 1e9, more than
  MAX_POINTS points;
* trajectory_non_finite: a NaN or infinite value anywhere;
* trajectory_time_not_increasing: time_from_start negative or not strictly increasing;
* trajectory_start_in_past: a nonzero header.stamp before now;
* trajectory_out_of_range: a position outside the joint range, at a point or (Hermite
  overshoot) between points;
* trajectory_too_fast: a point velocity, a segment or the join faster than
  ``trajectory_max_joint_speed_rad_s`` on a joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from elbow_common.names import JOINT_NAMES
from elbow_common.params import Param, close_match
from elbow_common.stamps import NS_PER_S, stamp_seconds
from elbow_control.references import DEFAULT_LIMITS, RANGE_TOL, JointLimits, Profile

#: more points than this is not a reference for a 2-joint arm but a mistake (or an attack)
MAX_POINTS = 10000
SPEED_TOL = 1e-9  # relative: rounding only

#: The shipped arm at its worst pose moves a rod 54.1 mm per rad of each joint moving
#: together (max over the workspace of |dl_i/dtheta| + |dl_i/dphi|, elbow_fk.kinematics).
WORST_ROD_PER_JOINT_M_RAD = 0.0541


def trajectory_params() -> list[Param]:
    return [
        Param('trajectory_max_joint_speed_rad_s', 0.7, 'trajectories (~/joint_trajectory) faster '
              'than this on a joint, at a point, between points or joining the current reference, '
              'are refused [rad/s]; safety limit. 0.7 rad/s (40 deg/s) needs at most '
              f'{WORST_ROD_PER_JOINT_M_RAD * 0.7 * 1e3:.0f} mm/s of rod speed at the worst pose, '
              '63 % of the 60 mm/s of a fully open valve, leaving the feedback its headroom; '
              "the paper's trapezoids ramp at 0.47 and 0.70 rad/s", (0.01, 1.0), tighten_only=True),
    ]


class TrajectoryRefused(ValueError):
    """A trajectory that may not be followed; ``reason`` is the diagnostics key."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class TrajectoryPoint:
    """One trajectory_msgs/JointTrajectoryPoint as plain data (values in the order of the
    trajectory's joint names; time_from_start as builtin_interfaces/Duration)."""

    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    effort: Sequence[float] = ()
    time_from_start: tuple[int, int] = (0, 0)  # (sec, nanosec)


class Trajectory(Profile):
    """The reference of an accepted trajectory: ``traj(t)`` for t [s] since ``start_s``.
    Knot 0 is the join (the reference at the start, or the first point if it is at 0)."""

    name = 'trajectory'

    def __init__(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray | None,
                 start_s: float, points: int, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        self.times, self.positions, self.velocities = times, positions, velocities
        self.start_s = start_s  # stamp [s] of t = 0
        self.points = points  # as given (the join not counted)
        for array in (times, positions, velocities):
            if array is not None:
                array.setflags(write=False)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def interpolation(self) -> str:
        return 'linear' if self.velocities is None else 'cubic Hermite'

    def _eval(self, t):
        times, q = self.times, self.positions
        if len(times) == 1:
            return np.full_like(t, q[0, 0]), np.full_like(t, q[0, 1])
        tc = np.clip(t, times[0], times[-1])
        k = np.clip(np.searchsorted(times, tc, side='right') - 1, 0, len(times) - 2)
        h = times[k + 1] - times[k]
        s = (tc - times[k]) / h
        out = []
        for j in range(2):
            p0, p1 = q[k, j], q[k + 1, j]
            if self.velocities is None:
                out.append(p0 + (p1 - p0) * s)
            else:
                c0, c1, c2, c3 = _hermite(p0, p1, self.velocities[k, j] * h,
                                          self.velocities[k + 1, j] * h)
                out.append(((c3 * s + c2) * s + c1) * s + c0)
        return out[0], out[1]


def _hermite(p0, p1, m0, m1):
    """Coefficients c0..c3 of p(s) = c3 s^3 + c2 s^2 + c1 s + c0 on s in [0, 1], with
    p(0) = p0, p(1) = p1, p'(0) = m0, p'(1) = m1 (m: velocity x segment duration)."""
    return p0, m0, 3 * (p1 - p0) - 2 * m0 - m1, 2 * (p0 - p1) + m0 + m1


def _duration_s(owner: str, value: tuple[int, int]) -> float:
    sec, nanosec = value
    if not 0 <= nanosec < NS_PER_S:
        raise TrajectoryRefused('trajectory_malformed', f'{owner}: nanosec {nanosec} is not in '
                                '[0, 1e9)')
    return stamp_seconds(sec, nanosec)


def _joint_order(joint_names: Sequence[str]) -> list[int]:
    """Index in the message of each of JOINT_NAMES (theta, phi)."""
    for name in joint_names:
        if name not in JOINT_NAMES:
            raise TrajectoryRefused('trajectory_unknown_joint', f'unknown joint {name!r}'
                                    f'{close_match(name, JOINT_NAMES)}; the arm\'s joints are '
                                    f'{", ".join(JOINT_NAMES)}')
    for name in JOINT_NAMES:
        count = list(joint_names).count(name)
        if count != 1:
            raise TrajectoryRefused('trajectory_joint_names', f'joint {name} is '
                                    f'{"missing" if count == 0 else "given twice"}: a trajectory '
                                    f'names both joints once ({", ".join(JOINT_NAMES)})')
    return [list(joint_names).index(name) for name in JOINT_NAMES]


def _deg(x: float) -> str:
    return f'{math.degrees(x):.2f} deg'


def plan(joint_names: Sequence[str], points: Sequence[TrajectoryPoint], stamp: tuple[int, int],
         now_s: float, reference_at: Callable[[float], tuple[float, float]], *,
         max_speed_rad_s: float, sample_period_s: float,
         limits: JointLimits = DEFAULT_LIMITS) -> Trajectory:
    """The trajectory to follow, or TrajectoryRefused (see the module docstring).
    ``reference_at(stamp_s)``: the reference published at that time without this one."""
    limits = JointLimits(*limits)
    order = _joint_order(joint_names)
    n = len(joint_names)
    if not points:
        raise TrajectoryRefused('trajectory_empty', 'a trajectory with no points')
    if len(points) > MAX_POINTS:
        raise TrajectoryRefused('trajectory_malformed', f'{len(points)} points: more than '
                                f'{MAX_POINTS}')
    sec, nanosec = stamp
    if not 0 <= nanosec < NS_PER_S or sec < 0:
        raise TrajectoryRefused('trajectory_malformed', f'header.stamp ({sec}, {nanosec}) is '
                                'not a valid time')
    with_velocities = bool(points[0].velocities)
    times, positions, velocities = [], [], []
    for k, point in enumerate(points):
        where = f'point {k}'
        for field in ('positions', 'velocities', 'accelerations', 'effort'):
            values = getattr(point, field)
            if len(values) not in ((n,) if field == 'positions' else (0, n)):
                raise TrajectoryRefused('trajectory_malformed', f'{where}: {len(values)} {field} '
                                        f'for {n} joints')
        if bool(point.velocities) != with_velocities:
            raise TrajectoryRefused('trajectory_malformed', f'{where}: velocities on some points '
                                    'only (give them on every point, or on none)')
        for field in ('positions', 'velocities', 'accelerations', 'effort'):
            values = getattr(point, field)
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
                raise TrajectoryRefused('trajectory_non_finite', f'{where}: {field} '
                                        f'{list(values)!r} must be finite numbers')
        t = _duration_s(f'{where}: time_from_start', point.time_from_start)
        if t < 0.0 or (times and not t > times[-1]):
            raise TrajectoryRefused('trajectory_time_not_increasing', f'{where}: time_from_start '
                                    f'{t:g} s must be >= 0 and after the previous point\'s'
                                    + (f' ({times[-1]:g} s)' if times else ''))
        times.append(t)
        positions.append([float(point.positions[i]) for i in order])
        velocities.append([float(point.velocities[i]) for i in order] if with_velocities else None)

    start_s = now_s if (sec, nanosec) == (0, 0) else stamp_seconds(sec, nanosec)
    if start_s < now_s:
        raise TrajectoryRefused('trajectory_start_in_past', f'header.stamp is '
                                f'{(now_s - start_s) * 1e3:.1f} ms in the past (0 starts on '
                                'receipt)')
    for k, q in enumerate(positions):
        _check_range(limits, q, f'point {k} (t = {times[k]:g} s)')
        if with_velocities:
            for j, v in enumerate(velocities[k]):
                if abs(v) > max_speed_rad_s * (1 + SPEED_TOL):
                    raise TrajectoryRefused('trajectory_too_fast', f'point {k}: {JOINT_NAMES[j]} '
                                            f'velocity {v:g} rad/s is beyond the limit '
                                            f'{max_speed_rad_s:g} rad/s')
    joined = [float(v) for v in reference_at(start_s)]
    has_join = times[0] > 0.0
    if has_join:  # from where the reference is at the start to the first point
        times.insert(0, 0.0)
        positions.insert(0, joined)
        velocities.insert(0, [0.0, 0.0] if with_velocities else None)
    else:  # no join segment: the first point must be where the reference is
        for j in range(2):
            jump = abs(positions[0][j] - joined[j])
            if jump > max_speed_rad_s * sample_period_s * (1 + SPEED_TOL):
                raise TrajectoryRefused('trajectory_too_fast', f'point 0 at t = 0 puts '
                                        f'{JOINT_NAMES[j]} {_deg(jump)} away from the current '
                                        'reference: a jump (give it a time_from_start, or start '
                                        'from where the reference is)')
    t = np.array(times)
    q = np.array(positions)
    v = np.array(velocities) if with_velocities else None
    for k in range(len(t) - 1):
        first = k - 1 if has_join else k
        what = ('the join from the current reference to point 0' if has_join and k == 0
                else f'between points {first} and {first + 1}')
        _check_segment(limits, t[k + 1] - t[k], q[k], q[k + 1],
                       None if v is None else (v[k], v[k + 1]), max_speed_rad_s,
                       f'{what} (t = {t[k]:g} .. {t[k + 1]:g} s)')
    return Trajectory(t, q, v, start_s, len(points), limits)


def _check_range(limits: JointLimits, q, where: str) -> None:
    for j, (lo, hi) in enumerate(limits):
        if not lo - RANGE_TOL <= q[j] <= hi + RANGE_TOL:
            raise TrajectoryRefused('trajectory_out_of_range', f'{where}: {JOINT_NAMES[j]} '
                                    f'{_deg(q[j])} is outside the joint range [{_deg(lo)}, '
                                    f'{_deg(hi)}]')


def _check_segment(limits: JointLimits, h: float, q0, q1, v, max_speed: float, where: str) -> None:
    """Speed and range over one segment of duration ``h``: linear (v None) or cubic
    Hermite with end velocities v = (v0, v1). The Hermite's position extremes are at its
    ends (checked as points) or where p'(s) = 3 c3 s^2 + 2 c2 s + c1 vanishes; its speed
    |p'(s)| / h is largest at an end or at the vertex of that quadratic."""
    for j in range(2):
        if v is None:
            speed = abs(q1[j] - q0[j]) / h
        else:
            c0, c1, c2, c3 = _hermite(q0[j], q1[j], v[0][j] * h, v[1][j] * h)
            candidates = [0.0, 1.0]
            if c3 != 0.0 and 0.0 < -c2 / (3 * c3) < 1.0:
                candidates.append(-c2 / (3 * c3))
            speed = max(abs((3 * c3 * s + 2 * c2) * s + c1) for s in candidates) / h
            roots = np.roots([3 * c3, 2 * c2, c1]) if (c3, c2) != (0.0, 0.0) else []
            lo, hi = limits[j]
            for s in (r.real for r in roots if abs(r.imag) < 1e-12 and 0.0 < r.real < 1.0):
                value = ((c3 * s + c2) * s + c1) * s + c0
                if not lo - RANGE_TOL <= value <= hi + RANGE_TOL:
                    raise TrajectoryRefused('trajectory_out_of_range', f'{where}: the cubic '
                                            f'takes {JOINT_NAMES[j]} to {_deg(value)}, outside '
                                            f'the joint range [{_deg(lo)}, {_deg(hi)}] (slow '
                                            'the points down)')
        if speed > max_speed * (1 + SPEED_TOL):
            raise TrajectoryRefused('trajectory_too_fast', f'{where}: {JOINT_NAMES[j]} moves at '
                                    f'{speed:.3g} rad/s, beyond the limit {max_speed:g} rad/s')
