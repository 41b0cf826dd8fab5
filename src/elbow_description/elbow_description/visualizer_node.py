"""elbow_visualizer: the arm as a visualization_msgs/MarkerArray, for RViz and Foxglove.

joint_states (sensor_msgs/JointState: the pose, by joint name) + controller_state (the
duty cycles, 100 Hz) -> elbow_markers (visualization_msgs/MarkerArray): base, hinge,
platform, forearm and the two pistons coloured by duty, in the base frame (elbow_base)
with poses from the kinematics (no tf2 needed), stamped with the pose's stamp, at
``marker_rate_hz`` of pose stamps (``elbow_description.view``). Cheap whatever the rate of
joint_states: a sample between two marker intervals costs only the reading of its stamp;
it never subscribes a 1 kHz stream of the loop. See docs/visualization.md.
"""

from __future__ import annotations

from elbow_msgs.msg import ControllerState, Topics
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from elbow_common.diagnostics import OK, WARN, Diagnostics, diagnostics_params
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import Param
from elbow_common.qos import STATE_DEPTH, stream_qos
from elbow_common.stamps import split_ns
from elbow_description.scene import CUBE, CYLINDER, Part
from elbow_description.view import ArmView, cdr_stamp
from elbow_fk.kinematics import Geometry

_MARKER_TYPES = {CUBE: Marker.CUBE, CYLINDER: Marker.CYLINDER}


def visualizer_params() -> list[Param]:
    return [
        Param('marker_rate_hz', 30.0, 'elbow_markers goes out for the first joint_states sample '
              'of each 1/rate interval of its stamps [Hz] (a display needs no more); 0 = for '
              'every sample', (0.0, 1000.0)),
        Param('marker_lifetime_s', 0.5, 'a viewer removes each marker this long after it came '
              'unless a newer one replaced it, so a stopped graph\'s arm fades [s]; 0 = never',
              (0.0, 60.0)),
        Param('duty_max_age_s', 0.1, 'a piston is coloured by the duty of the controller_state '
              'stamped within this of the pose; otherwise it is drawn grey and see-through '
              '(duty unknown) [s]', (0.0, 10.0)),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one',
              read_only=True),
    ]


class ElbowVisualizer(ElbowNode):
    node_name = 'elbow_visualizer'

    def __init__(self, *, standalone: bool = True, **node_options):
        super().__init__(self.node_name, visualizer_params() + diagnostics_params(),
                         standalone=standalone, **node_options)
        p = self.params
        geometry = Geometry.from_yaml(p['geometry_file'] or None)
        self.view = ArmView(geometry, p['marker_rate_hz'], p['duty_max_age_s'])
        self.published = 0
        self._array = MarkerArray(markers=[self._marker(part) for part in
                                           self.view.scene.parts(0.0, 0.0)])
        self._set_lifetime(p['marker_lifetime_s'])
        p.on_change(self._parameter_changed)

        self._pub = self.create_publisher(MarkerArray, Topics.MARKERS, STATE_DEPTH)
        # best effort, keep last 1: matches reliable and best-effort publishers alike, and a
        # display only needs the newest sample
        newest = stream_qos('best_effort')
        self.create_subscription(JointState, Topics.JOINT_STATES, self._on_joint_state, newest,
                                 raw=True)
        self.create_subscription(ControllerState, Topics.CONTROLLER_STATE, self._on_state, newest)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(
            markers_published=lambda: self.published,
            duty_known=lambda: self.view.duty is not None)
        self.diagnostics.set(OK, f'waiting for {Topics.JOINT_STATES}')

    def _parameter_changed(self, name, old, new):
        if name == 'marker_rate_hz':
            self.view.set_rate(new)
        elif name == 'duty_max_age_s':
            self.view.duty_max_age_s = new
        elif name == 'marker_lifetime_s':
            self._set_lifetime(new)

    # ---------------------------------------------------------------- inputs
    def _on_state(self, msg: ControllerState):
        stamp = msg.header.stamp
        reason = self.view.on_duty(stamp.sec, stamp.nanosec, msg.duty[0], msg.duty[1])
        if reason:
            self._reject(reason, f'controller_state duty {list(msg.duty)}')

    def _on_joint_state(self, data: bytes):
        stamp = cdr_stamp(data)
        if stamp is None:
            return self._reject('malformed', f'{len(data)} bytes that are no JointState')
        if not self.view.due(*stamp):
            return
        try:
            msg = deserialize_message(data, JointState)
        except Exception as exc:  # rclpy raises bare exceptions for bad bytes
            return self._reject('malformed', str(exc))
        parts = self.view.draw(*stamp, msg.name, msg.position)
        if isinstance(parts, str):
            return self._reject(parts, f'joint state {list(msg.name)} = {list(msg.position)}')
        self._publish(stamp, parts)

    def _reject(self, reason: str, detail: str):
        self.diagnostics.reject(reason, detail)
        self.diagnostics.set(WARN, f'not drawing: {reason.replace("_", " ")}')

    # ---------------------------------------------------------------- output
    def _publish(self, stamp: tuple[int, int], parts: tuple[Part, ...]):
        sec, nanosec = stamp
        for marker, part in zip(self._array.markers, parts):
            _write(marker, part, sec, nanosec)
        self._pub.publish(self._array)
        self.published += 1
        self.diagnostics.set(OK, f'drawing the arm on {Topics.MARKERS}')

    @staticmethod
    def _marker(part: Part) -> Marker:
        marker = Marker(ns=part.name, id=part.id, type=_MARKER_TYPES[part.shape],
                        action=Marker.ADD)
        marker.header.frame_id = BASE_FRAME
        return marker

    def _set_lifetime(self, seconds: float):
        sec, nanosec = split_ns(round(seconds * 1e9))
        for marker in self._array.markers:
            marker.lifetime.sec, marker.lifetime.nanosec = sec, nanosec


def _write(marker: Marker, part: Part, sec: int, nanosec: int):
    """Everything of ``part`` into ``marker``, in place (no new messages per publish)."""
    marker.header.stamp.sec, marker.header.stamp.nanosec = sec, nanosec
    position, orientation = marker.pose.position, marker.pose.orientation
    position.x, position.y, position.z = part.position
    orientation.x, orientation.y, orientation.z, orientation.w = part.orientation
    scale, colour = marker.scale, marker.color
    scale.x, scale.y, scale.z = part.scale
    colour.r, colour.g, colour.b, colour.a = part.colour


def main(argv=None):
    raise SystemExit(run(ElbowVisualizer, argv))


if __name__ == '__main__':
    main()
