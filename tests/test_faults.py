"""Fault injection on the real graph: the node processes over Fast DDS, watched from the
test session's observer. Whatever fails, the valves must close and the arm hold still.

Each test brings the graph up (sine reference, so the arm really moves when the fault
hits), injects its fault through ``elbow_integration_tests.harness`` and asserts on what
happened, never on how fast: how fast (detection within the timeouts) is the timing tier's
(tests/timing/test_fault_timing.py, ``make test-timing``), on the same scenarios.

Tracking-quality checks use medians, not maxima: on an overloaded host a > 50 ms gap
somewhere in the loop trips the controller's watchdog now and then (it holds a few ms,
then the arm catches up), which is the safety layer working.
"""

import os

import pytest

from elbow_common.testing import dds_receive_threads
from elbow_integration_tests import harness as fh


report = fh.report


def replay_ok(replay: dict) -> bool:
    """Every cycle follows from the previous one by the PID law, except (< 1 %) where a
    controller_state was lost on the way to us (a longer step)."""
    return not replay['unexplained'] and replay['mismatches'] <= 0.01 * replay['checked']


def recovered(error_before_deg: float) -> float:
    """Tracking counts as recovered within twice the pre-fault median error + 1 deg."""
    return 2.0 * error_before_deg + 1.0


@pytest.mark.parametrize('deployment', ['processes', 'container'])
def test_controller_process_killed_plant_closes_valves_then_fresh_restart(launched, watch, deployment):
    r = fh.scenario_controller_killed(launched, watch, deployment=deployment)
    report(r)
    assert r['speed_m_s'] >= fh.MIN_SPEED_M_S
    # the plant closed the valves on its own timeout and the rods came to rest
    assert r['plant_level'] == fh.ERROR and r['plant_message'].startswith('valves closed: no valid command')
    assert r['plant_valves'].startswith('closed (no valid command')
    assert r['residual_m'] <= fh.STILL_TOL_M
    # the restarted controller starts from a fresh PID: its first cycle is exactly a reset
    # PID's first update on that error (checked when we saw that cycle: WAITING came first)
    if r['first_mode_after_restart_waiting']:
        assert r['first_running_d_term'] == [0.0, 0.0], r
        assert r['fresh_pid_mismatch'] < 1e-9, r
    # ... every cycle after is that fresh PID's, step by step (no replayed memory)
    assert r['replay']['checked'] > 100 and replay_ok(r['replay']), r
    # the plant took the newcomer once the dead one left the graph, without a reset
    assert r['plant_follows_after_kill_s'] > 0
    assert r['error_after_resume_deg'] <= recovered(r['error_before_deg']), r
    assert not r['out_of_bounds']


@pytest.mark.parametrize('how', ['kill', 'hang'])
def test_fk_lost_controller_holds_then_resumes(launched, watch, how):
    r = fh.scenario_fk_lost(launched, watch, how)
    report(r)
    assert r['nonzero_duty_after'] == 0, r  # f = 0 only, once the measurements stopped
    assert r['mode'] == fh.TIMEOUT
    assert r['diag_level'] == fh.ERROR and 'valves closed: ' in r['diag_message']
    assert r['hold_deviation_m'] <= fh.STILL_TOL_M  # the arm holds
    assert r['running_fraction_after'] > 0.5, r
    assert r['error_after_resume_deg'] <= recovered(r['error_before_deg']), r
    assert not r['out_of_bounds']


def test_plant_restart_no_windup(launched, watch):
    r = fh.scenario_plant_restart(launched, watch)
    report(r)
    assert r['timeout_mode'] == fh.TIMEOUT
    assert fh.RUNNING not in r['modes_during'], r  # nothing integrated while the plant was gone
    assert r['max_abs_duty_during'] == 0.0 and r['max_abs_i_during'] == 0.0
    assert r['first_running_d_term'] == [0.0, 0.0] and r['fresh_pid_mismatch'] < 1e-9, r
    assert r['replay']['checked'] > 0.9 * r['running_after'] and replay_ok(r['replay']), r
    assert not r['out_of_bounds']


@pytest.mark.parametrize('target', [fh.CONTROLLER, fh.PLANT])
def test_emergency_stop_latches_until_reset(launched, watch, target):
    r = fh.scenario_estop(launched, watch, target)
    report(r)
    assert r['estop_response'][0] and r['second_estop']
    assert r['latched_deviation_m'] <= fh.STILL_TOL_M, r
    assert r['diag_level'] == fh.ERROR and 'emergency stop' in r['diag_message']
    assert r['reset'][0] and not r['reset_again']
    assert r['speed_after_m_s'] >= fh.MIN_SPEED_M_S
    if target == fh.CONTROLLER:
        assert r['modes_latched'] == [fh.ESTOP] and r['max_abs_duty_latched'] == 0.0, r
    else:  # the controller keeps commanding; the latched plant refuses
        assert r['max_abs_duty_latched'] > 0.05, r
    assert not r['out_of_bounds']


def _receive_threads_of_a_started_plant(env: dict) -> list[str]:
    from elbow_bringup.graph import elbow_graph
    from elbow_tools.launcher import LaunchedGraph

    with LaunchedGraph(echo=False, env={**os.environ, **env}) as graph:
        graph.start([s for s in elbow_graph(deployment='processes') if s.name == fh.PLANT])
        # logged once the node (and so its participant, with every receive resource) exists
        graph.wait_for_log(fh.PLANT, 'waiting for the first valid command', timeout=30.0)
        return dds_receive_threads(graph.process(fh.PLANT).pid)


def test_user_data_never_goes_over_shared_memory(tmp_path, monkeypatch):
    """With the nodes' own Fast DDS profile a node opens no shared-memory port, even in
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST mode, where rmw_fastrtps adds a shared-memory
    transport of its own (a stopped reader holding its lock froze the plant's publish for
    1 s, docs/safety.md). Fast DDS's defaults, for contrast, do open one."""
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)  # the node's own choice
    ours = _receive_threads_of_a_started_plant({})
    assert any(n.startswith('dds.udp.') for n in ours), ours
    assert not any(n.startswith('dds.shm.') for n in ours), ours
    empty = tmp_path / 'fastdds_defaults.xml'
    empty.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<dds xmlns="http://www.eprosima.com"><profiles/></dds>\n')
    defaults = _receive_threads_of_a_started_plant({'FASTDDS_DEFAULT_PROFILES_FILE': str(empty)})
    assert any(n.startswith('dds.shm.') for n in defaults), defaults
