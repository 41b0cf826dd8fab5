"""Publisher identity: every sample comes with its publisher's GID, under both executors,
and it is the GID the graph lists for that publisher."""

import pytest
from elbow_msgs.msg import PistonLengths
from rclpy.qos import qos_profile_sensor_data

from elbow_common.dds import publishers_on, subscribe_with_source
from elbow_common.testing import InProcess
from elbow_common.wire import Encoder


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
@pytest.mark.parametrize('raw', [True, False])
def test_each_sample_carries_its_publishers_gid(executor, raw):
    with InProcess(executor=executor) as ros:
        listener = ros.probe('listener')
        got = []
        subscribe_with_source(listener, PistonLengths, 'gid_test', lambda msg, gid: got.append((msg, gid)),
                              qos_profile_sensor_data, raw=raw)
        talkers = [ros.probe(f'talker_{i}').create_publisher(PistonLengths, 'gid_test',
                                                             qos_profile_sensor_data) for i in range(2)]
        ros.spin_until(lambda: len(publishers_on(listener, 'gid_test')) == 2
                       and all(t.get_subscription_count() for t in talkers), 'discovery')
        encoder = Encoder('elbow_base')
        seen = {}
        for value, talker in enumerate(talkers):
            talker.publish(encoder.encode(1, 0, float(value), 0.0))
            ros.spin_until(lambda: len(got) > value, f'the sample of talker {value}')
            seen[value] = got[-1][1]
        graph = {p.gid for p in publishers_on(listener, 'gid_test')}
        assert len(set(seen.values())) == 2 and set(seen.values()) == graph
        assert all(len(gid) == 16 for gid in seen.values())
        assert isinstance(got[0][0], bytes) is raw


def test_publishers_on_names_the_node():
    with InProcess() as ros:
        node = ros.probe('named_talker')
        node.create_publisher(PistonLengths, 'name_test', 10)
        assert publishers_on(node, 'name_test')[0].node == '/named_talker'
