"""elbow_visualizer in-process: joint states and controller states in, marker arrays out,
spun once per message."""

import math

from elbow_msgs.msg import ControllerState, Topics
from rcl_interfaces.msg import ParameterType
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from elbow_common.names import BASE_FRAME
from elbow_common.stamps import split_ns
from elbow_common.testing import InProcess
from elbow_description.scene import PART_NAMES, duty_colour
from elbow_description.visualizer_node import ElbowVisualizer
from elbow_fk import kinematics
from elbow_fk.joint_state import JointStateBuilder

GEOMETRY = kinematics.Geometry.from_yaml()


class Bench:
    def __init__(self, ros: InProcess):
        self.ros = ros
        self.node = ros.add(ElbowVisualizer(context=ros.context))
        self.probe = ros.probe()
        self.arrays = []
        self.probe.create_subscription(MarkerArray, Topics.MARKERS, self.arrays.append, 10)
        self.joint_states = self.probe.create_publisher(JointState, Topics.JOINT_STATES, 10)
        self.states = self.probe.create_publisher(ControllerState, Topics.CONTROLLER_STATE, 10)
        self.builder = JointStateBuilder(GEOMETRY)
        ros.spin_until(lambda: self.joint_states.get_subscription_count()
                       and self.states.get_subscription_count()
                       and self.node.count_subscribers(Topics.MARKERS), 'discovery')

    def send_duty(self, sec, nanosec, f1, f2):
        state = ControllerState(mode=ControllerState.MODE_RUNNING)
        state.header.stamp.sec, state.header.stamp.nanosec = sec, nanosec
        state.header.frame_id = BASE_FRAME
        state.duty[0], state.duty[1] = f1, f2
        self.states.publish(state)
        self.ros.spin_until(lambda: self.node.view.duty == (f1, f2), 'the duty taken')

    def send_pose(self, sec, nanosec, theta, phi, raw=True):
        """A joint state as fk_node would send it: the builder's CDR bytes (or its message)."""
        if raw:
            self.joint_states.publish(self.builder.encode(sec, nanosec, theta, phi))
        else:
            self.joint_states.publish(self.builder.fill(self.builder.message(), sec, nanosec, theta, phi))


def markers_by_name(array: MarkerArray) -> dict:
    return {m.ns: m for m in array.markers}


def test_a_pose_and_a_duty_become_the_arm_in_the_base_frame_stamped_with_the_pose():
    with InProcess() as ros:
        bench = Bench(ros)
        sec, nanosec = divmod(bench.node.clock.stamp_now_ns(), 10**9)
        bench.send_duty(sec, nanosec, 0.5, -1.0)
        bench.send_pose(sec, nanosec, 0.3, 0.8)
        ros.spin_until(lambda: bench.arrays, 'a marker array')
        markers = bench.arrays[0].markers
        assert [m.ns for m in markers] == list(PART_NAMES)
        assert [m.id for m in markers] == list(range(len(PART_NAMES)))
        for m in markers:
            assert m.header.frame_id == BASE_FRAME
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (sec, nanosec)
            assert m.action == Marker.ADD and m.type in (Marker.CUBE, Marker.CYLINDER)
            assert (m.lifetime.sec, m.lifetime.nanosec) == (0, 500_000_000)  # fades when the graph stops
        by_name = markers_by_name(bench.arrays[0])
        for name, duty in (('piston1', 0.5), ('piston2', -1.0)):
            colour = by_name[name].color
            assert [colour.r, colour.g, colour.b, colour.a] == _float32(duty_colour(duty))
        # the pose drawn is the pose sent: piston 1's length is l1 + rest length
        l1, _ = kinematics.inverse_kinematics_single(GEOMETRY, 0.3, 0.8)
        assert math.isclose(by_name['piston1'].scale.z, l1 + GEOMETRY.rest_length, abs_tol=1e-12)


def _float32(values):
    import array
    return list(array.array('f', values))  # ColorRGBA is float32


def test_without_a_controller_state_the_pistons_are_drawn_as_unknown():
    with InProcess() as ros:
        bench = Bench(ros)
        sec, nanosec = divmod(bench.node.clock.stamp_now_ns(), 10**9)
        bench.send_pose(sec, nanosec, 0.0, 0.5, raw=False)  # a plain JointState message too
        ros.spin_until(lambda: bench.arrays, 'a marker array')
        colour = markers_by_name(bench.arrays[0])['piston1'].color
        assert [colour.r, colour.g, colour.b, colour.a] == _float32(duty_colour(None))


def test_a_joint_state_without_the_pose_joints_draws_nothing_and_is_counted():
    with InProcess() as ros:
        bench = Bench(ros)
        now_ns = bench.node.clock.stamp_now_ns()
        sec, nanosec = split_ns(now_ns)
        other = JointState(name=['gripper_joint'], position=[0.1])
        other.header.stamp.sec, other.header.stamp.nanosec = sec, nanosec
        bench.joint_states.publish(other)
        ros.spin_until(lambda: bench.node.diagnostics.rejected['no_pose_joints'], 'the rejection')
        assert bench.node.published == 0
        bench.send_pose(*split_ns(now_ns + 100_000_000), 0.1, 0.2)  # the next marker interval
        ros.spin_until(lambda: bench.arrays, 'a marker array after a good pose')
        assert len(bench.arrays) == 1


def test_the_parameters_are_declared_with_ranges_and_overrides_apply():
    with InProcess(['--ros-args', '-p', 'marker_rate_hz:=10', '-p', 'marker_lifetime_s:=2.0']) as ros:
        bench = Bench(ros)
        described = bench.node.describe_parameter('marker_rate_hz')
        assert described.type == ParameterType.PARAMETER_DOUBLE
        assert (described.floating_point_range[0].from_value,
                described.floating_point_range[0].to_value) == (0.0, 1000.0)
        assert bench.node.params['marker_rate_hz'] == 10.0
        assert bench.node.describe_parameter('geometry_file').read_only
        sec, nanosec = divmod(bench.node.clock.stamp_now_ns(), 10**9)
        bench.send_pose(sec, nanosec, 0.1, 0.2)
        ros.spin_until(lambda: bench.arrays, 'a marker array')
        assert bench.arrays[0].markers[0].lifetime.sec == 2
