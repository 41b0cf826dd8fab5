"""reference_node: publishes the reference angles (theta*, phi*) at a fixed rate.

The profile (trapezoid as in the paper's Fig. 12, step, sine, CSV waypoints or constant) is
built from parameters by ``elbow_control.references``, which refuses any profile that
leaves the joint ranges: the node then exits with that one line. The profile clock starts
when the first subscriber appears (until then the t = 0 value is published), so a graph
that is still discovering itself does not miss the first ramp; the ~/start service
(std_srvs/Trigger) starts it (again) from t = 0, and with start:=on_request only that
service starts it. Profile parameters may be changed at run time: the new profile is
validated first (refused with the reason otherwise) and then starts from t = 0.

Trajectories. A trajectory_msgs/JointTrajectory on ``~/joint_trajectory`` (the joint names
of the URDF, ``elbow_common.names.JOINT_NAMES``) is validated by
``elbow_control.trajectory`` and, if accepted, published from its start (header.stamp; 0 =
on receipt) instead of the profile, then its last point is held; a newer accepted one
takes over from its own start. A refused one changes nothing and is counted in
/diagnostics (``rejected_trajectory_<reason>``). The profile comes back only with ~/start.
"""

from __future__ import annotations

from elbow_msgs.msg import ElbowAngles, Topics
from rcl_interfaces.msg import SetParametersResult
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from elbow_common.diagnostics import OK, Diagnostics, diagnostics_params
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import ConfigError
from elbow_common.qos import STATE_DEPTH
from elbow_common.stamps import split_ns
from elbow_common.wire import Encoder
from elbow_control import references, trajectory
from elbow_fk import kinematics

#: joint_trajectory_controller's topic name, under this node: /reference_node/joint_trajectory
TRAJECTORY_TOPIC = '~/joint_trajectory'


def start_message(t0_ns: int) -> str:
    return f'profile started: t = 0 at stamp {t0_ns} ns'


def parse_start_message(message: str) -> float:
    """The stamp [s] of t = 0 from the ~/start service's reply."""
    return int(message.rsplit('stamp ', 1)[1].split(' ns')[0]) * 1e-9


def node_params():
    return (references.reference_params() + trajectory.trajectory_params()
            + diagnostics_params())


class ReferenceNode(ElbowNode):
    """``clock``: the clock of the references' stamps and of the profile and trajectory
    times (default: the node's ROS clock; tests pass a FakeClock)."""

    node_name = 'reference_node'

    def __init__(self, *, standalone: bool = True, clock=None, **node_options):
        super().__init__(self.node_name, node_params(), standalone=standalone, **node_options)
        if clock is not None:
            self.clock = clock
        p = self.params
        self.limits = references.JointLimits.from_geometry(
            kinematics.Geometry.from_yaml(p['geometry_file'] or None))
        try:
            self.profile = self._build(p)
        except references.ReferenceError as exc:
            raise ConfigError(f'reference profile refused: {exc}') from None
        self._t0_ns: int | None = None
        self._start = p['start']
        # accepted trajectories by start time; the newest one started is the reference
        self._trajectories: list[trajectory.Trajectory] = []
        self.trajectories_accepted = 0
        self.last_trajectory_refusal = ''
        self._encoder = Encoder(BASE_FRAME)
        self._pub = self.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, STATE_DEPTH)
        self.add_on_set_parameters_callback(self._validate_profile_change)
        p.on_change(self._apply_profile_change)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_subscription(JointTrajectory, TRAJECTORY_TOPIC, self._on_trajectory, STATE_DEPTH)
        self.create_timer(1.0 / p['publish_rate_hz'], self._publish)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(
            profile=lambda: p['profile'], t_s=lambda: self._elapsed(), source=self.source,
            trajectories_accepted=lambda: self.trajectories_accepted,
            last_trajectory_refusal=lambda: self.last_trajectory_refusal)
        self.diagnostics.set(OK, f'publishing {p["profile"]} references '
                                 f'({self.profile.duration:.1f} s)')

    def _now_ns(self) -> int:
        now_ns = getattr(self.clock, 'stamp_now_ns', None)
        return now_ns() if now_ns else round(self.clock.stamp_now() * 1e9)

    # ---------------------------------------------------------------- the profile
    def _build(self, values) -> references.Profile:
        return references.make_profile(values['profile'], values, limits=self.limits)

    def _validate_profile_change(self, changes):
        values = dict(self.params)
        touched = False
        for change in changes:
            if change.name in references.PROFILE_KEYS:
                values[change.name] = change.value
                touched = True
        if touched:
            try:
                self._build(values)
            except references.ReferenceError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_profile_change(self, name, old, new):
        if name in references.PROFILE_KEYS:
            self.profile = self._build(self.params)
            self._t0_ns = None
            following = ' (after the trajectory: call ~/start)' if self._trajectories else ''
            self.diagnostics.set(OK, f'new {self.params["profile"]} profile from t = 0{following}')

    def _on_start(self, request, response):
        self._t0_ns = self._now_ns()
        self._trajectories.clear()
        response.success = True
        response.message = start_message(self._t0_ns)
        self.diagnostics.set(OK, f'{self.params["profile"]} profile started')
        return response

    def _elapsed(self, now_ns: int | None = None) -> float:
        if self._t0_ns is None:
            return 0.0
        now_ns = self._now_ns() if now_ns is None else now_ns
        return (now_ns - self._t0_ns) * 1e-9

    # ---------------------------------------------------------------- trajectories
    def _trajectory_at(self, t: float) -> trajectory.Trajectory | None:
        """The trajectory in force at stamp ``t`` [s] (None: the profile)."""
        current = None
        for traj in self._trajectories:
            if traj.start_s <= t:
                current = traj
        return current

    def reference_at(self, t: float) -> tuple[float, float]:
        """The reference this node publishes for stamp ``t`` [s]."""
        traj = self._trajectory_at(t)
        if traj is not None:
            return traj(t - traj.start_s)
        elapsed = 0.0 if self._t0_ns is None else t - self._t0_ns * 1e-9
        return self.profile(elapsed)

    def source(self) -> str:
        """What the references come from now (for diagnostics)."""
        now = self._now_ns() * 1e-9
        traj = self._trajectory_at(now)
        pending = any(t.start_s > now for t in self._trajectories)
        if traj is None:
            return 'profile' + (' (trajectory pending)' if pending else '')
        if now - traj.start_s >= traj.duration:
            return 'trajectory done: holding its last point' + (' (another pending)' if pending else '')
        return 'trajectory' + (' (another pending)' if pending else '')

    def _on_trajectory(self, msg: JointTrajectory):
        now = self._now_ns() * 1e-9
        points = [trajectory.TrajectoryPoint(
            tuple(p.positions), tuple(p.velocities), tuple(p.accelerations), tuple(p.effort),
            (p.time_from_start.sec, p.time_from_start.nanosec)) for p in msg.points]
        try:
            traj = trajectory.plan(
                list(msg.joint_names), points, (msg.header.stamp.sec, msg.header.stamp.nanosec),
                now, self.reference_at, limits=self.limits,
                max_speed_rad_s=self.params['trajectory_max_joint_speed_rad_s'],
                sample_period_s=1.0 / self.params['publish_rate_hz'])
        except trajectory.TrajectoryRefused as exc:
            self.last_trajectory_refusal = f'{exc.reason}: {exc}'
            self.diagnostics.reject(exc.reason, f'trajectory refused: {exc}')
            return
        # the new one replaces every trajectory that starts at or after its start
        self._trajectories = [t for t in self._trajectories if t.start_s < traj.start_s]
        self._trajectories.append(traj)
        self.trajectories_accepted += 1
        self.diagnostics.set(OK, f'trajectory accepted: {traj.points} points, {traj.interpolation}, '
                                 f'{traj.duration:.2f} s from stamp {traj.start_s:.3f} s')

    # ---------------------------------------------------------------- publishing
    def _publish(self):
        now_ns = self._now_ns()
        if self._t0_ns is None and (self._start == 'immediately' or (
                self._start == 'on_subscriber' and self._pub.get_subscription_count() > 0)):
            self._t0_ns = now_ns
        now = now_ns * 1e-9
        started = [t for t in self._trajectories if t.start_s <= now]
        if len(started) > 1:  # only the newest started one is ever used again
            self._trajectories = self._trajectories[len(started) - 1:]
        # the value at the stamp it carries: the controller extrapolates along the stamps
        theta, phi = self.reference_at(now)
        sec, nanosec = split_ns(now_ns)
        self._pub.publish(self._encoder.encode(sec, nanosec, float(theta), float(phi)))


def main(argv=None):
    raise SystemExit(run(ReferenceNode, argv))


if __name__ == '__main__':
    main()
