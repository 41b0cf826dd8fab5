"""fk_node: neural forward kinematics on the piston-length topic.

piston_lengths (elbow_msgs/PistonLengths) -> elbow_angles (elbow_msgs/ElbowAngles), same
stamp, frame elbow_base; and joint_states (sensor_msgs/JointState: the URDF's joints, for
robot_state_publisher, RViz and Foxglove) for the first sample of each 1/joint_state_rate_hz.
The ONNX network runs in one onnxruntime session created at start; ``elbow_fk.fk_solver``
admits the lengths, refines and checks the answer against the exact IK, and self-tests the
model before this node subscribes (a model that fails refuses the start with one line). A
sample from a second source, with a bad stamp, or that the solver refuses is dropped,
counted by reason on /diagnostics and logged (at most once a second): this node never
publishes a NaN or a pose it cannot vouch for, and the controller's measurement timeout
closes the valves when nothing valid comes.
"""

from __future__ import annotations

import time
from pathlib import Path

from elbow_msgs.msg import ElbowAngles, PistonLengths, Topics
from sensor_msgs.msg import JointState

from elbow_common.dds import publishers_on, subscribe_with_source
from elbow_common.diagnostics import ERROR, OK, WARN, Diagnostics, diagnostics_params
from elbow_common.latency import LatencyWindow
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import Param
from elbow_common.qos import STATE_DEPTH, qos_params, stream_qos
from elbow_common.sources import SourceGuard
from elbow_common.stamps import Decimator, StampGuard, stamp_params
from elbow_common.wire import Encoder, MalformedMessage, decode
from elbow_fk import kinematics, network
from elbow_fk.fk_solver import FkSolver, check_geometry, fk_params
from elbow_fk.joint_state import JointStateBuilder

#: a second piston-length source: the conflict clears by itself once only one publisher has
#: been left (and heard alone) for this long; it becomes the sensor (docs/safety.md)
SENSOR_CONFLICT_CLEAR_S = 1.0
_SEVERE = ('non_finite', 'outside_workspace', 'ik_mismatch', 'malformed', 'second_source',
           'source_conflict')


def node_params() -> list[Param]:
    return fk_params() + stamp_params('piston-length samples') + qos_params() + diagnostics_params() + [
        Param('joint_state_rate_hz', 100.0, 'joint_states is published for the first sample of '
              'each 1/rate interval of sample stamps [Hz], stamped as that sample (it pairs with '
              'controller_state at the same rate); 0 = every sample', (0.0, 10000.0)),
    ]


class FkNode(ElbowNode):
    """``clock``: the clock stamps are judged on (default: the node's ROS clock and the OS
    monotonic clock; tests pass a FakeClock)."""

    node_name = 'fk_node'

    def __init__(self, *, standalone: bool = True, clock=None, **node_options):
        super().__init__(self.node_name, node_params(), standalone=standalone, **node_options)
        if clock is not None:
            self.clock = clock
        p = self.params
        geometry = kinematics.Geometry.from_yaml(p['geometry_file'] or None)
        check_geometry(geometry, p['angle_tolerance_rad'])  # before the model: it names the file
        model_path = Path(p['model_path']) if p['model_path'] else network.DEFAULT_MODEL
        net = network.OnnxForwardKinematics(model_path, threads=p['onnx_threads'], geometry=geometry)
        self.solver = FkSolver(geometry, net, p)  # runs the self-test: ModelError refuses the start
        self.sources = SourceGuard(
            Topics.PISTON_LENGTHS, StampGuard(p['max_stamp_age_s'], p['max_stamp_lead_s']),
            lambda: publishers_on(self, Topics.PISTON_LENGTHS), auto_clear_s=SENSOR_CONFLICT_CLEAR_S)
        self.params.on_change(self._on_parameter_change)
        self._encoder = Encoder(BASE_FRAME)
        self._joint_states = JointStateBuilder(geometry)
        self._joint_states_due = Decimator(p['joint_state_rate_hz'])
        self._processing = LatencyWindow()  # callback entry -> publish() returned
        self._compute = LatencyWindow()  # callback entry -> publish() called (our own work)

        qos = stream_qos(p['qos_reliability'])
        self._pub = self.create_publisher(ElbowAngles, Topics.MEASURED_ANGLES, qos)
        # reliable: robot_state_publisher subscribes reliable, and a best-effort reader
        # matches it too
        self._joint_pub = self.create_publisher(JointState, Topics.JOINT_STATES, STATE_DEPTH)
        subscribe_with_source(self, PistonLengths, Topics.PISTON_LENGTHS, self._on_lengths, qos,
                              raw=True)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(
            model=model_path.name, processing=self._processing.summary,
            compute=self._compute.summary, refinement_steps=p['refinement_steps'],
            ik_tolerance_m=lambda: p['ik_tolerance_m'],
            angle_tolerance_rad=lambda: p['angle_tolerance_rad'],
            self_test=dict(self.solver.self_test))
        self.diagnostics.on_report.append(self._refresh_sources)
        self.diagnostics.set(OK, f'running {model_path.name} for {geometry.source}')

    def _on_parameter_change(self, name, old, new):
        self.sources.set_stamp_limits(self.params['max_stamp_age_s'], self.params['max_stamp_lead_s'])
        if name == 'joint_state_rate_hz':
            self._joint_states_due.set_rate(new)
        self.solver.configure()

    def _refresh_sources(self):
        self.sources.refresh(self.clock.monotonic())
        if self.sources.conflict is not None:
            self.diagnostics.set(ERROR, f'dropping piston lengths: {self.sources.describe_conflict()}')

    def _on_lengths(self, data: bytes, source: bytes, sequence: int | None):
        started = time.perf_counter()
        try:
            msg = decode(data)
        except MalformedMessage as exc:
            return self._reject('malformed', str(exc))
        clock = self.clock
        reason = self.sources.admit(source, msg.sec, msg.nanosec, clock.stamp_now(),
                                    clock.monotonic(), sequence=sequence)
        if reason is None:
            theta, phi, reason = self.solver.solve(msg.first, msg.second)
        if reason:
            return self._reject(reason, f'l1={msg.first!r} m, l2={msg.second!r} m')
        payload = self._encoder.encode(msg.sec, msg.nanosec, theta, phi)
        computed = time.perf_counter()
        self._pub.publish(payload)
        self._processing.add(time.perf_counter() - started)
        self._compute.add(computed - started)
        if self._joint_states_due.due(msg.sec, msg.nanosec):  # after elbow_angles: off its latency
            self._joint_pub.publish(self._joint_states.encode(msg.sec, msg.nanosec, theta, phi))
        if self.diagnostics.level != OK:
            self.diagnostics.set(OK, 'receiving valid piston lengths')
        self.diagnostics.end_of_cycle()

    def _reject(self, reason: str, detail: str):
        self.diagnostics.reject(reason, detail)
        if reason in ('second_source', 'source_conflict'):
            message = self.sources.describe_conflict()
        else:
            message = reason.replace('_', ' ')
        self.diagnostics.set(ERROR if reason in _SEVERE else WARN,
                             f'dropping piston lengths: {message}')


def main(argv=None):
    raise SystemExit(run(FkNode, argv))


if __name__ == '__main__':
    main()
