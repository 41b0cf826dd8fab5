"""reference_node: publishes the reference angles (theta*, phi*) at a fixed rate.

The profile (trapezoid as in the paper's Fig. 12, step, sine, CSV waypoints or constant) is
built from parameters by ``elbow_control.references``, which refuses any profile that
leaves the joint ranges: the node then exits with that one line. The profile clock starts
when the first subscriber appears (until then the t = 0 value is published), so a graph
that is still discovering itself does not miss the first ramp; the ~/start service
(std_srvs/Trigger) starts it (again) from t = 0, and with start:=on_request only that
service starts it. Profile parameters may be changed at run time: the new profile is
validated first (refused with the reason otherwise) and then starts from t = 0.
"""

from __future__ import annotations

from elbow_msgs.msg import ElbowAngles, Topics
from rcl_interfaces.msg import SetParametersResult
from std_srvs.srv import Trigger

from elbow_common.diagnostics import OK, Diagnostics, diagnostics_params
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import ConfigError
from elbow_common.qos import STATE_DEPTH
from elbow_common.stamps import split_ns
from elbow_common.wire import Encoder
from elbow_control import references
from elbow_fk import kinematics


def start_message(t0_ns: int) -> str:
    return f'profile started: t = 0 at stamp {t0_ns} ns'


def parse_start_message(message: str) -> float:
    """The stamp [s] of t = 0 from the ~/start service's reply."""
    return int(message.rsplit('stamp ', 1)[1].split(' ns')[0]) * 1e-9


class ReferenceNode(ElbowNode):
    node_name = 'reference_node'

    def __init__(self, *, standalone: bool = True, **node_options):
        super().__init__(self.node_name, references.reference_params() + diagnostics_params(),
                         standalone=standalone, **node_options)
        p = self.params
        self.limits = references.JointLimits.from_geometry(
            kinematics.Geometry.from_yaml(p['geometry_file'] or None))
        try:
            self.profile = self._build(p)
        except references.ReferenceError as exc:
            raise ConfigError(f'reference profile refused: {exc}') from None
        self._t0_ns: int | None = None
        self._start = p['start']
        self._encoder = Encoder(BASE_FRAME)
        self._pub = self.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, STATE_DEPTH)
        self.add_on_set_parameters_callback(self._validate_profile_change)
        p.on_change(self._apply_profile_change)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_timer(1.0 / p['publish_rate_hz'], self._publish)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(profile=lambda: p['profile'], t_s=lambda: self._elapsed(),
                                       parameter_changes=lambda: p.changes,
                                       last_parameter_change=lambda: p.last_change)
        self.diagnostics.set(OK, f'publishing {p["profile"]} references '
                                 f'({self.profile.duration:.1f} s)')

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
            self.diagnostics.set(OK, f'new {self.params["profile"]} profile from t = 0')

    def _on_start(self, request, response):
        self._t0_ns = self.clock.stamp_now_ns()
        response.success = True
        response.message = start_message(self._t0_ns)
        self.diagnostics.set(OK, f'{self.params["profile"]} profile started')
        return response

    def _elapsed(self, now_ns: int | None = None) -> float:
        if self._t0_ns is None:
            return 0.0
        now_ns = self.clock.stamp_now_ns() if now_ns is None else now_ns
        return (now_ns - self._t0_ns) * 1e-9

    def _publish(self):
        now_ns = self.clock.stamp_now_ns()
        if self._t0_ns is None and (self._start == 'immediately' or (
                self._start == 'on_subscriber' and self._pub.get_subscription_count() > 0)):
            self._t0_ns = now_ns
        # the value at the stamp it carries: the controller extrapolates along the stamps
        theta, phi = self.profile(self._elapsed(now_ns))
        sec, nanosec = split_ns(now_ns)
        self._pub.publish(self._encoder.encode(sec, nanosec, float(theta), float(phi)))


def main(argv=None):
    raise SystemExit(run(ReferenceNode, argv))


if __name__ == '__main__':
    main()
