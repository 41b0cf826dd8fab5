"""reference_node: publishes the reference angles (theta*, phi*) at a fixed rate.

The profile (trapezoid as in the paper's Fig. 12, step, sine, CSV waypoints or
constant) is built from parameters by elbow_control.references, which refuses any
profile that leaves the joint ranges: the node then exits with that one line.
The profile clock starts when the first subscriber appears (until then the t = 0
value is published), so a graph that is still discovering itself does not miss
the first ramp; the ~/start service (std_srvs/Trigger) starts it (again) from
t = 0, and with start:=on_request only that service starts it. Profile parameters may be changed at run time: the new profile is
validated first (refused with the reason otherwise) and then starts from t = 0.
"""

from __future__ import annotations

import math

from elbow_msgs.msg import ElbowAngles, Topics
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_srvs.srv import Trigger

from elbow_control import references
from elbow_fk import kinematics
from elbow_fk.node_tools import (OK, ConfigError, Diagnostics, Param, common_params,
                                 declare_parameters, run)

DESCRIPTIONS = {'_rad': 'angle [rad]', '_s': 'time [s]', '_hz': 'frequency [Hz]',
                'repeats': 'number of repetitions (0 = forever)', 'csv_file': 'waypoint file'}


def _profile_params() -> list[Param]:
    params = [Param('profile', 'trapezoid', 'reference profile', choices=references.PROFILE_KINDS)]
    for keys in references.PROFILE_DEFAULTS.values():
        for key, default in keys.items():
            unit = next((d for suffix, d in DESCRIPTIONS.items() if key.endswith(suffix)), key)
            if isinstance(default, str):
                params.append(Param(key, default, f'{key}: {unit} (columns t_s, theta_rad, phi_rad)'))
            elif isinstance(default, int):
                params.append(Param(key, default, f'{key}: {unit}', (0, 1000000)))
            elif key.endswith('_rad'):
                # the joint ranges themselves are checked on the whole profile by
                # references.make_profile; this range only catches gross typos
                params.append(Param(key, float(default), f'{key}: {unit}',
                                    (-2 * math.pi, 2 * math.pi)))
            else:
                params.append(Param(key, float(default), f'{key}: {unit}', (0.0, 3600.0)))
    return params


def start_message(t0_ns: int) -> str:
    return f'profile started: t = 0 at stamp {t0_ns} ns'


def parse_start_message(message: str) -> float:
    """The stamp [s] of t = 0 from the ~/start service's reply."""
    return int(message.rsplit('stamp ', 1)[1].split(' ns')[0]) * 1e-9


class ReferenceNode(Node):
    node_name = 'reference_node'

    def __init__(self):
        super().__init__(self.node_name)
        self._profile_keys = [p.name for p in _profile_params()]
        p = declare_parameters(self, common_params() + _profile_params() + [
            Param('publish_rate_hz', 100.0, 'reference publishing rate [Hz]; controller_node '
                  'continues the slope between samples (its reference_extrapolation_s)',
                  (1.0, 2000.0), read_only=True),
            Param('start', 'on_subscriber', 'when the profile clock starts: on_subscriber (when '
                  'the first subscriber appears), immediately, or on_request (the ~/start '
                  'service); until then the t = 0 value is published',
                  choices=('on_subscriber', 'immediately', 'on_request'), read_only=True),
            Param('geometry_file', '', 'geometry whose joint ranges bound the references; empty = '
                  'the shipped one', read_only=True),
        ])
        self.limits = references.JointLimits.from_geometry(
            kinematics.Geometry.from_yaml(p['geometry_file'] or None))
        try:
            self.profile = self._build({k: p[k] for k in self._profile_keys})
        except references.ReferenceError as exc:
            raise ConfigError(f'reference profile refused: {exc}') from None
        self._t0_ns: int | None = None
        self._start = p['start']
        self._pub = self.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, 10)
        self.add_on_set_parameters_callback(self._validate_profile_change)
        self.add_post_set_parameters_callback(self._apply_profile_change)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_timer(1.0 / p['publish_rate_hz'], self._publish)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(profile=lambda: self.get_parameter('profile').value,
                                       t_s=lambda: self._elapsed())
        self.diagnostics.set(OK, f'publishing {p["profile"]} references '
                                 f'({self.profile.duration:.1f} s)')

    def _build(self, values: dict) -> references.Profile:
        return references.make_profile(values['profile'], values, limits=self.limits)

    def _validate_profile_change(self, changes):
        values = {k: self.get_parameter(k).value for k in self._profile_keys}
        touched = False
        for change in changes:
            if change.name in values:
                values[change.name] = change.value
                touched = True
        if touched:
            try:
                self._build(values)
            except references.ReferenceError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_profile_change(self, changes):
        if any(c.name in self._profile_keys for c in changes):
            self.profile = self._build({k: self.get_parameter(k).value for k in self._profile_keys})
            self._t0_ns = None
            self.diagnostics.set(OK, f'new {self.get_parameter("profile").value} profile from t = 0')

    def _on_start(self, request, response):
        self._t0_ns = self.get_clock().now().nanoseconds
        response.success = True
        response.message = start_message(self._t0_ns)
        self.diagnostics.set(OK, f'{self.get_parameter("profile").value} profile started')
        return response

    def _elapsed(self, now_ns: int | None = None) -> float:
        if self._t0_ns is None:
            return 0.0
        now_ns = self.get_clock().now().nanoseconds if now_ns is None else now_ns
        return (now_ns - self._t0_ns) * 1e-9

    def _publish(self):
        now = self.get_clock().now()
        if self._t0_ns is None and (self._start == 'immediately' or (
                self._start == 'on_subscriber' and self._pub.get_subscription_count() > 0)):
            self._t0_ns = now.nanoseconds
        # the value at the stamp it carries: the controller extrapolates along the stamps
        theta, phi = self.profile(self._elapsed(now.nanoseconds))
        msg = ElbowAngles(theta=float(theta), phi=float(phi))
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)


def main(argv=None):
    raise SystemExit(run(ReferenceNode, argv))


if __name__ == '__main__':
    main()
