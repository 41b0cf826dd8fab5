"""The MCAP recorder (elbow_tools.recorder): the rosbag2 layout round trip, the message
definitions, and a write failure (disk full) that stops the recording and leaves a file
the standard mcap reader opens. In-process nodes, spun once per message."""

from __future__ import annotations

import subprocess
import time

import pytest
from mcap.reader import make_reader

from elbow_common.testing import InProcess
from elbow_tools.recorder import (SEPARATOR, McapRecorder, definition_from_class, import_message_type,
                                  installed_definition, message_definition, read_mcap)
from process_helpers import ELBOW


def reliable(depth=100):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


@pytest.mark.parametrize('executor', ['single_threaded', 'events'])
def test_mcap_recorder_round_trip(tmp_path, executor):
    """Under either executor (elbow job's recorder runs on the EventsExecutor, which hands
    a message-info callback its arguments in another form)."""
    from elbow_msgs.msg import ControllerState, PistonLengths
    path = tmp_path / 'round_trip.mcap'
    with InProcess(executor=executor) as ros:
        pub_node, rec_node = ros.probe('recorder_test_pub'), ros.probe('recorder_test_rec')
        pub = pub_node.create_publisher(PistonLengths, 'rec_test_lengths', reliable())
        pub_state = pub_node.create_publisher(ControllerState, 'rec_test_state', reliable())
        recorder = McapRecorder(rec_node, ['rec_test_lengths', '/rec_test_state'], path)
        ros.spin_until(lambda: pub.get_subscription_count() and pub_state.get_subscription_count(),
                       what='the recorder subscribing')
        sent = []
        for i in range(50):
            msg = PistonLengths(l1=i * 1e-3, l2=-i * 1e-4)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 7 * i
            msg.header.frame_id = f'f{i}'
            pub.publish(msg)
            sent.append(msg)
        state = ControllerState(mode=ControllerState.MODE_ESTOP, reference_theta=0.25)
        state.duty[:] = [0.5, -1.0]
        state.saturated[:] = [False, True]
        pub_state.publish(state)
        ros.spin_until(lambda: recorder.message_counts.get('/rec_test_lengths') == 50
                       and recorder.message_counts.get('/rec_test_state') == 1, what='51 messages recorded')
        recorder.close()
        recorder.close()  # idempotent
    assert recorder.error is None and recorder.closed_cleanly
    assert recorder.kept_counts == {'/rec_test_lengths': 50, '/rec_test_state': 1}

    data = read_mcap(path)
    assert [m for _, m in data['/rec_test_lengths']] == sent
    assert [m for _, m in data['/rec_test_state']] == [state]
    times = [t for t, _ in data['/rec_test_lengths']]
    assert times == sorted(times) and abs(times[0] * 1e-9 - time.time()) < 3600  # reception time
    with open(path, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == 'ros2'
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {'elbow_msgs/msg/PistonLengths', 'elbow_msgs/msg/ControllerState'}
    for schema in schemas.values():
        assert schema.encoding == 'ros2msg'
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        assert 'reliability: 1' in channel.metadata['offered_qos_profiles']
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
    assert summary.statistics.message_count == 51
    text = schemas['elbow_msgs/msg/PistonLengths'].data.decode()
    assert text == message_definition('elbow_msgs/msg/PistonLengths')
    parts = text.split('\n' + SEPARATOR + '\n')
    assert [p.split('\n', 1)[0] for p in parts[1:]] == ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert 'float64 l1' in parts[0] and 'builtin_interfaces/Time stamp' in parts[1] and 'int32 sec' in parts[2]


def test_definition_fallback_matches_msg_files():
    """The fallback (from the class) has the same fields and types as each installed .msg."""
    def fields(text):
        out = []
        for line in text.splitlines():
            line = line.split('#', 1)[0].strip()
            if line and '=' not in line:
                kind, name = line.split()[:2]
                out.append((kind.split('/')[-1], name))  # 'pkg/Type' and 'Type' alike
        return out
    for t in ('elbow_msgs/msg/ControllerState', 'elbow_msgs/msg/PistonLengths', 'std_msgs/msg/Header',
              'builtin_interfaces/msg/Time', 'diagnostic_msgs/msg/DiagnosticArray'):
        text = installed_definition(t)
        assert text is not None, f'{t}: .msg not installed in share/'
        assert fields(definition_from_class(import_message_type(t))) == fields(text), t
    assert installed_definition('elbow_msgs/msg/NoSuchType') is None


def record_until_full(where, count_limit: int = 200000):
    """Publish incompressible messages to a recorder on ``where`` until it reports a write
    error (or ``count_limit`` messages: far more than the disk holds)."""
    import os

    from std_msgs.msg import UInt8MultiArray
    path = where / 'full.mcap'
    with InProcess() as ros:
        pub_node, rec_node = ros.probe('full_test_pub'), ros.probe('full_test_rec')
        pub = pub_node.create_publisher(UInt8MultiArray, 'full_test_data', reliable(10))
        recorder = McapRecorder(rec_node, ['full_test_data'], path, chunk_size=16 * 1024)
        ros.spin_until(lambda: pub.get_subscription_count(), what='the recorder subscribing')
        sent = 0
        while not recorder.failed and sent < count_limit:
            pub.publish(UInt8MultiArray(data=list(os.urandom(1000))))
            sent += 1
            ros.spin_until(lambda: recorder.message_counts['/full_test_data'] == sent or recorder.failed,
                           what=f'message {sent} recorded')
        # the node keeps spinning after the failure: nothing escapes into the executor
        pub.publish(UInt8MultiArray(data=[1, 2, 3]))
        ros.spin_for(20)
        recorder.close()
    return path, recorder, sent


def test_a_full_disk_stops_the_recording_and_keeps_what_was_written(small_disk):
    path, recorder, sent = record_until_full(small_disk)
    assert recorder.failed, f'{sent} messages of 1 kB did not fill 256 KiB'
    assert recorder.error.startswith(f'cannot write {path}: No space left on device')
    kept = recorder.kept_counts['/full_test_data']
    assert 0 < kept < sent and not recorder.closed_cleanly
    with open(path, 'rb') as f:  # the standard reader opens it and reads every kept message
        reader = make_reader(f)
        assert [c.topic for c in reader.get_summary().channels.values()] == ['/full_test_data']
        messages = list(reader.iter_messages())
    assert len(messages) == kept
    assert [m.sequence for _, _, m in messages] == list(range(1, kept + 1))  # the first ones, in order
    assert len(read_mcap(path)['/full_test_data']) == kept


def test_elbow_record_into_an_unwritable_directory_fails_in_one_line(unwritable_dir):
    where, prefix = unwritable_dir
    r = subprocess.run(prefix + ELBOW + ['record', str(where / 'x.mcap'), 'piston_lengths',
                                         '--duration', '1'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [f"elbow: error: [Errno 13] Permission denied: '{where / 'x.mcap'}'"]


@pytest.mark.parametrize('bad', ['no_such_pkg/msg/X', 'notatype'])
def test_unknown_types_are_named(bad):
    with pytest.raises((LookupError, ValueError), match='not installed|not a message type'):
        import_message_type(bad)
