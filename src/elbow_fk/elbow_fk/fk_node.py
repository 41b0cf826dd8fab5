"""fk_node: neural forward kinematics on the piston-length topic.

piston_lengths (elbow_msgs/PistonLengths) -> elbow_angles (elbow_msgs/ElbowAngles),
same header. The ONNX network runs in one onnxruntime session created at start;
optional exact Newton steps refine its answer. A sample that is not finite, lies
outside the workspace, or whose answer would be, is dropped and counted on
/diagnostics: this node never publishes a NaN or an unreachable angle.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from elbow_msgs.msg import ElbowAngles, PistonLengths, Topics
from rclpy.node import Node

from elbow_fk import kinematics, network
from elbow_fk.node_tools import (ERROR, OK, WARN, ConfigError, Diagnostics, LatencyWindow, Param,
                                 ParameterCache, StampGuard, clock_ns, common_params,
                                 declare_parameters, run, stamp_seconds, stream_qos)


def fk_params() -> list[Param]:
    return common_params() + [
        Param('model_path', '', 'ONNX forward-kinematics network; empty = the shipped one',
              read_only=True),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one', read_only=True),
        Param('refinement_steps', 0, 'exact Newton steps applied to the network answer', (0, 3)),
        Param('workspace_tolerance_m', 0.0005, 'lengths further than this outside the workspace '
              'range are rejected [m]', (0.0, 0.01)),
        Param('angle_tolerance_rad', 0.0087, 'answers further than this outside the joint ranges '
              'are rejected [rad]', (0.0, 0.1)),
        Param('onnx_threads', 1, 'onnxruntime intra-op threads (1 = no thread pool, lowest latency)',
              (1, 8), read_only=True),
    ]


class FkNode(Node):
    node_name = 'fk_node'

    def __init__(self):
        super().__init__(self.node_name)
        p = declare_parameters(self, fk_params())
        self.geometry = kinematics.Geometry.from_yaml(p['geometry_file'] or None)
        reach = kinematics.check_workspace(self.geometry)
        model_path = Path(p['model_path']) if p['model_path'] else network.DEFAULT_MODEL
        self.net = network.OnnxForwardKinematics(model_path, threads=p['onnx_threads'])
        trained_for = self.net.metadata.get('geometry')
        if trained_for is None or not self.geometry.matches(trained_for):
            raise ConfigError(f'{model_path}: the model was trained for another geometry than '
                              f'{self.geometry.source}; retrain it (train_network --geometry ...)')
        self._length_min, self._length_max = reach['length_min'], reach['length_max']
        # the hot path compares plain floats (numpy on two scalars costs microseconds)
        (self._lmin1, self._lmin2), (self._lmax1, self._lmax2) = (
            [float(v) for v in reach['length_min']], [float(v) for v in reach['length_max']])
        (self._th_lo, self._th_hi), (self._ph_lo, self._ph_hi) = (self.geometry.theta_limits,
                                                                  self.geometry.phi_limits)
        self._stamps = StampGuard(p['max_stamp_age_s'], p['max_stamp_lead_s']).follow(self)
        self._params = ParameterCache(self, p)  # per-sample reads without get_parameter()
        self._now_ns = clock_ns(self)
        self._input = np.zeros(2)  # one pose, shape (2,): the network's bound-buffer path
        self._out = ElbowAngles()  # reused: publish() serialises it at once
        self._processing = LatencyWindow()  # callback entry -> publish() returned
        self._compute = LatencyWindow()  # callback entry -> publish() called (our own work)

        qos = stream_qos(p['qos_reliability'])
        self._pub = self.create_publisher(ElbowAngles, Topics.MEASURED_ANGLES, qos)
        self.create_subscription(PistonLengths, Topics.PISTON_LENGTHS, self._on_lengths, qos)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(model=model_path.name, processing=self._processing.summary,
                                       compute=self._compute.summary,
                                       refinement_steps=lambda: self._param('refinement_steps'))
        self.diagnostics.set(OK, f'running {model_path.name} for {self.geometry.source}')

    def _param(self, name):
        return self.get_parameter(name).value

    def _on_lengths(self, msg: PistonLengths):
        started = time.perf_counter()
        l1, l2 = msg.l1, msg.l2
        reason = self._stamps.check(stamp_seconds(msg.header.stamp), self._now_ns() * 1e-9)
        if reason:
            return self._reject(reason, msg)
        if not (math.isfinite(l1) and math.isfinite(l2)):
            return self._reject('non_finite', msg)
        params = self._params
        tol = params['workspace_tolerance_m']
        if (l1 < self._lmin1 - tol or l2 < self._lmin2 - tol
                or l1 > self._lmax1 + tol or l2 > self._lmax2 + tol):
            return self._reject('outside_workspace', msg)
        lengths = self._input
        lengths[0], lengths[1] = l1, l2
        angles = self.net(lengths)
        for _ in range(params['refinement_steps']):  # one pose: newton_step's scalar path
            angles = kinematics.newton_step(self.geometry, lengths, angles)
        theta, phi = float(angles[0]), float(angles[1])
        tol = params['angle_tolerance_rad']  # Geometry.in_workspace, on two floats
        if not (math.isfinite(theta) and math.isfinite(phi)
                and self._th_lo - tol <= theta <= self._th_hi + tol
                and self._ph_lo - tol <= phi <= self._ph_hi + tol):
            return self._reject('unreachable_answer', msg)
        out = self._out
        out.header = msg.header
        out.theta, out.phi = theta, phi
        computed = time.perf_counter()
        self._pub.publish(out)
        self._processing.add(time.perf_counter() - started)
        self._compute.add(computed - started)
        if self.diagnostics.level != OK:
            self.diagnostics.set(OK, 'receiving valid piston lengths')
        self.diagnostics.end_of_cycle()

    def _reject(self, reason: str, msg: PistonLengths):
        self.diagnostics.reject(reason, f'l1={msg.l1!r} m, l2={msg.l2!r} m')
        level = ERROR if reason in ('non_finite', 'outside_workspace') else WARN
        self.diagnostics.set(level, f'dropping piston lengths: {reason.replace("_", " ")}')


def main(argv=None):
    raise SystemExit(run(FkNode, argv))


if __name__ == '__main__':
    main()
