"""SourceGuard: one publisher per stream, judged by GID, with its own stamp history."""

from elbow_common.sources import UNKNOWN, Publisher, SourceGuard
from elbow_common.stamps import StampGuard

GENUINE, ROGUE, RESTARTED = b'\x01' * 16, b'\x02' * 16, b'\x03' * 16
NOW = 1_800_000_000.0


class Graph:
    """The publishers the guard sees on the topic."""

    def __init__(self, *publishers):
        self.publishers = list(publishers)

    def __call__(self):
        return list(self.publishers)


def stamp(t):
    sec = int(t)
    return sec, int(round((t - sec) * 1e9))


def admit(guard, source, t, mono=0.0):
    return guard.admit(source, *stamp(t), t, mono)


def test_the_first_source_is_expected_and_a_second_one_is_a_conflict_naming_both():
    graph = Graph(Publisher(GENUINE, '/plant_sim_node'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph)
    assert admit(guard, GENUINE, NOW) is None
    graph.publishers.append(Publisher(ROGUE, '/rogue'))
    assert admit(guard, ROGUE, NOW + 0.001) == 'second_source'
    assert admit(guard, GENUINE, NOW + 0.002) == 'source_conflict'  # every sample refused now
    text = guard.describe_conflict()
    assert '/plant_sim_node' in text and '/rogue' in text and '2 sources' in text


def test_a_live_source_missing_from_a_lagging_graph_read_is_no_vacancy():
    # the genuine publisher speaks, but the graph read at the rogue's first sample does not
    # list it (discovery lags, an endpoint is missed): still a conflict, never a take-over
    graph = Graph(Publisher(GENUINE, '/plant_sim_node'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph)
    assert admit(guard, GENUINE, NOW, 0.0) is None
    graph.publishers = [Publisher(ROGUE, '/rogue')]
    assert admit(guard, ROGUE, NOW + 0.001, 0.001) == 'second_source'
    assert guard.expected == GENUINE and guard.conflict is not None
    # once it has been silent longer than the live window and has left the graph, a
    # newcomer (a restarted node) takes over
    restarted = Graph(Publisher(GENUINE, '/p'))
    other = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), restarted)
    assert admit(other, GENUINE, NOW, 0.0) is None
    restarted.publishers = [Publisher(RESTARTED, '/p')]
    assert admit(other, RESTARTED, NOW + 1.0, 1.0) is None and other.expected == RESTARTED


def test_a_name_is_no_identity_two_nodes_of_one_name_look_like_a_second_graph():
    graph = Graph(Publisher(GENUINE, '/controller_node'), Publisher(ROGUE, '/controller_node'))
    guard = SourceGuard('duty_cycles', StampGuard(0.2, 0.01), graph)
    assert admit(guard, GENUINE, NOW) is None
    assert admit(guard, ROGUE, NOW + 0.001) == 'second_source'
    assert 'a second graph on this ROS domain' in guard.describe_conflict()


def test_a_rogue_stamped_ahead_cannot_make_the_genuine_samples_out_of_order():
    graph = Graph(Publisher(GENUINE, '/a'), Publisher(ROGUE, '/b'))
    guard = SourceGuard('elbow_angles', StampGuard(0.2, 0.01), graph, auto_clear_s=1.0)
    assert admit(guard, GENUINE, NOW) is None
    assert admit(guard, ROGUE, NOW + 0.006) == 'second_source'
    graph.publishers = [Publisher(GENUINE, '/a')]
    guard.refresh(1.0)  # the rogue was last heard at monotonic 0: 1 s ago
    assert guard.conflict is None and guard.expected == GENUINE
    assert admit(guard, GENUINE, NOW + 0.003, 1.0) is None  # judged on its own history only


def test_a_sensor_conflict_clears_only_when_one_publisher_is_left_and_heard_alone():
    graph = Graph(Publisher(GENUINE, '/a'), Publisher(ROGUE, '/b'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph, auto_clear_s=1.0)
    admit(guard, GENUINE, NOW, 0.0)
    admit(guard, ROGUE, NOW + 0.001, 0.0)
    guard.refresh(5.0)
    assert guard.conflict is not None  # both still on the graph
    admit(guard, ROGUE, NOW + 5.0, 5.0)
    graph.publishers = [Publisher(GENUINE, '/a')]
    guard.refresh(5.5)
    assert guard.conflict is not None  # the rogue was heard 0.5 s ago
    guard.refresh(6.0)
    assert guard.conflict is None and guard.expected == GENUINE


def test_a_command_conflict_needs_a_reset_refused_while_two_remain():
    graph = Graph(Publisher(GENUINE, '/controller_node'), Publisher(ROGUE, '/x'))
    guard = SourceGuard('duty_cycles', StampGuard(0.2, 0.01), graph)
    admit(guard, GENUINE, NOW)
    admit(guard, ROGUE, NOW + 0.001)
    guard.refresh(100.0)
    assert guard.conflict is not None  # no auto-clear for commands
    assert 'still' in guard.reset()
    graph.publishers = [Publisher(GENUINE, '/controller_node')]
    assert guard.reset() is None and guard.conflict is None
    assert admit(guard, GENUINE, NOW + 0.01) is None


def test_a_restarted_source_takes_over_once_the_old_one_left_the_graph():
    graph = Graph(Publisher(GENUINE, '/plant_sim_node'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph, auto_clear_s=1.0)
    assert admit(guard, GENUINE, NOW) is None
    graph.publishers = [Publisher(RESTARTED, '/plant_sim_node')]
    assert admit(guard, RESTARTED, NOW - 0.05, mono=1.0) is None  # fresh history: an older stamp is fine
    assert guard.expected == RESTARTED and guard.conflict is None


def test_an_expected_source_that_left_is_forgotten_at_refresh():
    graph = Graph(Publisher(GENUINE, '/a'))
    guard = SourceGuard('x', StampGuard(0.2, 0.01), graph)
    admit(guard, GENUINE, NOW)
    graph.publishers = []
    guard.refresh(1.0)
    assert guard.expected is None


def test_stamp_limits_follow_changes_for_the_current_source():
    graph = Graph(Publisher(GENUINE, '/a'))
    guard = SourceGuard('x', StampGuard(0.2, 0.01), graph)
    assert guard.admit(GENUINE, *stamp(NOW), NOW + 0.1, 0.0) is None  # 0.1 s old: fine at 0.2
    guard.set_stamp_limits(0.05, 0.0)
    assert guard.admit(GENUINE, *stamp(NOW + 0.01), NOW + 0.11, 0.0) == 'stamp_too_old'
    assert guard.admit(GENUINE, *stamp(NOW + 0.2), NOW + 0.2 - 1e-3, 0.0) == 'stamp_from_future'


def test_a_newcomer_waits_while_its_silent_predecessor_is_still_on_the_graph():
    graph = Graph(Publisher(GENUINE, '/controller_node'), Publisher(RESTARTED, '/controller_node'))
    guard = SourceGuard('duty_cycles', StampGuard(0.2, 0.01), graph, live_window_s=0.05)
    assert admit(guard, GENUINE, NOW, mono=0.0) is None
    # the old controller died (silent for 1 s, its endpoints not yet gone): no latch, a wait
    assert admit(guard, RESTARTED, NOW + 1.0, mono=1.0) == 'previous_source_present'
    assert guard.conflict is None
    assert admit(guard, RESTARTED, NOW + 1.05, mono=1.05) == 'previous_source_present'
    graph.publishers = [Publisher(RESTARTED, '/controller_node')]
    assert admit(guard, RESTARTED, NOW + 1.2, mono=1.2) is None  # the old one left: take over
    assert guard.expected == RESTARTED


def test_a_stalled_source_speaking_again_after_a_newcomer_makes_a_conflict():
    graph = Graph(Publisher(GENUINE, '/a'), Publisher(ROGUE, '/b'))
    guard = SourceGuard('duty_cycles', StampGuard(0.2, 0.01), graph, live_window_s=0.05)
    assert admit(guard, GENUINE, NOW, mono=0.0) is None
    assert admit(guard, ROGUE, NOW + 0.5, mono=0.5) == 'previous_source_present'
    assert admit(guard, GENUINE, NOW + 0.6, mono=0.6) is None  # the stalled one is back
    assert admit(guard, ROGUE, NOW + 0.61, mono=0.61) == 'second_source'
    assert guard.conflict is not None



# ------------------------------------------------------------- no publisher per sample (Jazzy)
def test_unnamed_samples_are_judged_by_their_sequence_numbers():
    graph = Graph(Publisher(GENUINE, '/plant_sim_node'), Publisher(ROGUE, '/rogue'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph, auto_clear_s=1.0)
    for k in range(5):
        assert guard.admit(UNKNOWN, *stamp(NOW + k * 1e-3), NOW + k * 1e-3, k * 1e-3, sequence=100 + k) is None
    # a second writer starts at 1: below the genuine's numbers while the genuine is live
    assert guard.admit(UNKNOWN, *stamp(NOW + 0.006), NOW + 0.006, 0.006, sequence=1) == 'second_source'
    assert guard.admit(UNKNOWN, *stamp(NOW + 0.007), NOW + 0.007, 0.007, sequence=105) == 'source_conflict'
    text = guard.describe_conflict()
    assert '/plant_sim_node' in text and '/rogue' in text
    graph.publishers = [Publisher(GENUINE, '/plant_sim_node')]
    guard.refresh(0.5)
    assert guard.conflict is not None  # alone on the graph since 0.5 s only
    guard.refresh(1.6)
    assert guard.conflict is None
    assert guard.admit(UNKNOWN, *stamp(NOW + 1.6), NOW + 1.6, 1.6, sequence=900) is None


def test_an_unnamed_writer_restarted_after_silence_takes_over():
    graph = Graph(Publisher(GENUINE, '/plant_sim_node'), Publisher(RESTARTED, '/plant_sim_node'))
    guard = SourceGuard('piston_lengths', StampGuard(0.2, 0.01), graph, auto_clear_s=1.0)
    assert guard.admit(UNKNOWN, *stamp(NOW), NOW, 0.0, sequence=5000) is None
    # silent for 1 s (the old one died), then numbers from 1 again with older stamps allowed
    assert guard.admit(UNKNOWN, *stamp(NOW + 0.9), NOW + 1.0, 1.0, sequence=1) is None
    assert guard.conflict is None
    assert guard.admit(UNKNOWN, *stamp(NOW + 0.901), NOW + 1.001, 1.001, sequence=2) is None
