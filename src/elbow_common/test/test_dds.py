"""Publisher identity: every sample comes with its publisher's GID (where rclpy gives it:
Kilted; Jazzy's rclpy 7.1.6 does not) and its writer's sequence number, under both
executors; the GID is the one the graph lists for that publisher."""

import pytest
from elbow_msgs.msg import PistonLengths
from rclpy.qos import qos_profile_sensor_data

from elbow_common.dds import publishers_on, subscribe_with_source
from elbow_common.sources import UNKNOWN
from elbow_common.testing import InProcess
from elbow_common.wire import Encoder


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
@pytest.mark.parametrize('raw', [True, False])
def test_each_sample_carries_its_publishers_gid(executor, raw):
    with InProcess(executor=executor) as ros:
        listener = ros.probe('listener')
        got = []
        subscribe_with_source(listener, PistonLengths, 'gid_test',
                              lambda msg, gid, seq: got.append((msg, gid, seq)),
                              qos_profile_sensor_data, raw=raw)
        talkers = [ros.probe(f'talker_{i}').create_publisher(PistonLengths, 'gid_test',
                                                             qos_profile_sensor_data) for i in range(2)]
        ros.spin_until(lambda: len(publishers_on(listener, 'gid_test')) == 2
                       and all(t.get_subscription_count() for t in talkers), 'discovery')
        encoder = Encoder('elbow_base')
        for value, talker in enumerate(talkers * 2):
            talker.publish(encoder.encode(1, 0, float(value), 0.0))
            ros.spin_until(lambda: len(got) > value, f'sample {value}')
        gids = [g for _, g, _ in got]
        sequences = [q for _, _, q in got]
        graph = {p.gid for p in publishers_on(listener, 'gid_test')}
        if UNKNOWN in gids:  # rclpy without publisher_gid (Jazzy): every sample unnamed
            assert set(gids) == {UNKNOWN}
        else:
            assert gids[0] == gids[2] != gids[1] == gids[3] and set(gids) == graph
            assert all(len(gid) == 16 for gid in gids)
        assert sequences[2] > sequences[0] and sequences[3] > sequences[1]  # per writer, growing
        assert isinstance(got[0][0], bytes) is raw


def test_publishers_on_names_the_node():
    with InProcess() as ros:
        node = ros.probe('named_talker')
        node.create_publisher(PistonLengths, 'name_test', 10)
        assert publishers_on(node, 'name_test')[0].node == '/named_talker'


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_an_elbow_nodes_timer_calls_its_callback_with_a_signature_worked_out_once(executor):
    import inspect

    from elbow_common.node_main import ElbowNode

    class Ticker(ElbowNode):
        def __init__(self, **options):
            super().__init__('ticker', [], standalone=False, **options)
            self.ticks = 0
            self.timer = self.create_timer(0.001, self.tick)

        def tick(self):
            self.ticks += 1

    with InProcess(executor=executor) as ros:
        node = ros.add(Ticker(context=ros.context))
        ros.spin_until(lambda: node.ticks >= 3, 'three ticks')
        # what rclpy inspects at every call: no parameters, so no TimerInfo, and no work
        (timer,) = list(node.timers)  # rclpy's own, under the NodeTimer a test's executor runs
        assert inspect.signature(timer.callback).parameters == {}
        assert timer.callback.callback == node.tick
        assert node.timer.timer_period_ns == 1_000_000
