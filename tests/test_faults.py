"""Fault injection on the real graph: four node processes over Fast DDS, watched from
the test's own node. Whatever fails, the valves must close and the arm hold still.

Each test brings the graph up once (sine reference, so the arm really moves when the
fault hits), injects its fault(s) through ``tests/fixtures/fault_harness.py`` and
asserts on what was measured. ``tests/fixtures/fault_table.py`` repeats the same
scenarios N times for docs/safety.md.

Timing margins: every deadline below is the node's own timeout plus MARGIN_S. The
margin covers what a loaded 2-core machine adds to a 1 kHz Python loop: the plant and
the controller check their timeouts once per cycle / per 10 ms watchdog tick, and a
cycle can start late by a scheduler slice (4-10 ms under CFS with 4+ runnable
processes) plus a GIL hand-over; measured on this machine at load ~4-6, gaps between
consecutive sensor stamps reach ~15 ms (at load 10-11, seen while other jobs ran, the
fk/SIGSTOP detection once took 91 ms). 50 ms is ~3x the usual worst gap, and keeps the
bound (100 ms: 6 mm of rod travel at full duty) short of a noticeable drift.

Tracking-quality checks use medians and percentiles, not maxima: on an overloaded host
a > 50 ms gap somewhere in the loop trips the controller's watchdog now and then (it
holds a few ms, then the arm catches up), which is the safety layer working.

The last test checks the mechanism behind the two freeze checks directly: no node opens
a shared-memory port for user data (docs/safety.md, "A stopped reader froze ...").

Runtime 65-100 s: one graph bring-up per test (the emergency-stop and two-sources tests
run two scenarios on one).
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / 'fixtures'))
import fault_harness as fh  # noqa: E402

MARGIN_S = 0.05


@pytest.fixture(scope='module')
def _module_watch(ros_node):
    # one set of subscriptions for the module: destroying them while ros_node spins
    # races rclpy's executor (see fault_harness.Watch)
    return fh.Watch(ros_node)


@pytest.fixture
def watch(_module_watch, launched):
    _module_watch.reset(launched)
    yield _module_watch
    _module_watch.reset()


def _report(r: dict):
    print('\n' + ', '.join(f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}' for k, v in r.items()))


def test_controller_killed_mid_motion_plant_closes_valves_then_fresh_restart(launched, watch):
    r = fh.scenario_controller_killed(launched, watch)
    _report(r)
    assert r['speed_m_s'] >= fh.MIN_SPEED_M_S
    # the rods kept moving on the last command until the plant's own timeout, no longer
    assert r['detection_s'] <= r['timeout_s'] + MARGIN_S, r
    # ... and no further than that time at that speed allows (travel)
    assert r['travel_after_last_command_m'] <= 2.0 * r['speed_m_s'] * (r['timeout_s'] + MARGIN_S), r
    # the plant's loop kept running through the kill: it closed the valves on its own
    # timeout, not a frozen second later (it froze ~1 s in ~1 of 10-30 kills while user
    # data went over shared memory, docs/safety.md)
    assert r['plant_silence_s'] <= r['timeout_s'] + MARGIN_S, r
    # the rods really moved until the timeout: the measure is real
    assert 0.8 * r['timeout_s'] <= r['detection_s'], r
    assert r['residual_m'] <= fh.STILL_TOL_M
    assert r['plant_level'] == fh.ERROR and r['plant_message'].startswith('valves closed: no valid command')
    assert r['plant_valves'].startswith('closed (no valid command')
    # the restarted controller starts from a fresh PID: its first cycle is exactly a reset
    # PID's first update on that error (derivative 0, integral ki*e*dt), nothing stored
    # (checked when we saw that cycle: the new controller reported WAITING first)
    if r['first_mode_after_restart_waiting']:
        assert r['first_running_d_term'] == [0.0, 0.0], r
        assert r['fresh_pid_mismatch'] < 1e-9, r
    # the plant follows the new controller once it runs and the dead one's DDS lease (2 s)
    # is over, within a second (50 Hz source check, graph update, next command)
    assert r['plant_follows_late_s'] <= 1.0, r
    # and every cycle after is that fresh PID's, step by step (no replayed memory)
    assert r['replay']['checked'] > 100 and _replay_ok(r['replay']), r
    # and it tracks again: 1.5-2.5 s after it resumed, the (median) error is back to what
    # it was in the second before the kill: the arm caught up with the reference
    assert r['error_after_resume_deg'] <= _recovered(r['error_before_deg']), r
    assert not r['out_of_bounds']


def _replay_ok(replay: dict) -> bool:
    """Every cycle follows from the previous one by the PID law, except (< 1 %) where a
    controller_state was lost on the way to us (a longer step)."""
    return not replay['unexplained'] and replay['mismatches'] <= 0.01 * replay['checked']


def _recovered(error_before_deg: float) -> float:
    """Tracking counts as recovered within twice the pre-fault median error + 1 deg."""
    return 2.0 * error_before_deg + 1.0


@pytest.mark.parametrize('how', ['kill', 'hang'])
def test_fk_lost_controller_holds_then_resumes(launched, watch, how):
    r = fh.scenario_fk_lost(launched, watch, how)
    _report(r)
    # the controller commands f = 0 within its measurement timeout (+ its 10 ms watchdog
    # tick and the margin) and keeps nothing else on the wire
    assert r['detection_s'] <= r['timeout_s'] + MARGIN_S, r
    assert r['nonzero_duty_after'] == 0, r
    assert r['mode'] == fh.TIMEOUT
    assert r['diag_level'] == fh.ERROR and 'valves closed: ' in r['diag_message']
    assert r['hold_deviation_m'] <= fh.STILL_TOL_M  # the arm holds
    # ... and the plant kept sampling meanwhile: a lost reader must not stall its loop
    # (it did for 1 s at a time, docs/safety.md; gaps under load stay below ~0.1 s)
    assert r['plant_max_gap_s'] <= 0.25, r
    # tracking again. Mostly RUNNING: on a machine loaded beyond its cores (load 10+ seen)
    # or with a freshly started fk_node, a measurement gap > 50 ms trips the watchdog
    # again now and then, for a few ms (which is the watchdog doing its job)
    assert r['running_fraction_after'] > 0.5, r
    assert r['error_after_resume_deg'] <= _recovered(r['error_before_deg']), r
    assert not r['out_of_bounds']


def test_plant_restart_no_windup(launched, watch):
    r = fh.scenario_plant_restart(launched, watch)
    _report(r)
    assert r['timeout_mode'] == fh.TIMEOUT
    assert fh.RUNNING not in r['modes_during'], r  # nothing integrated while the plant was gone
    assert r['max_abs_duty_during'] == 0.0 and r['max_abs_i_during'] == 0.0
    assert r['first_running_d_term'] == [0.0, 0.0] and r['fresh_pid_mismatch'] < 1e-9, r
    # saturation after the return is exactly what a fresh PID makes of the tracking error:
    # each cycle reproduces from the previous one by the PID law, starting from zero
    assert r['saturated_after'] > 0  # (the arm came back far from the reference)
    assert r['replay']['checked'] > 0.9 * r['running_after'] and _replay_ok(r['replay']), r
    assert not r['out_of_bounds']


def test_lossy_delayed_measurements_degrade_gracefully(launched, watch):
    """30 % of the measurements lost, the rest 5 ms late (on top of what the loaded
    machine adds). The tuned loop (kp 1500/m) has a limit cycle from ~12 cycles of
    latency (docs/tuning.md); with 10 / 20 ms it oscillates, bounded by the valves'
    saturation: error p99 1.5-2.6 / 5.2-5.6 deg (docs/safety.md). 'Graceful': it keeps tracking (>= 95 %
    of cycles RUNNING: the loss never trips the watchdog; on a machine loaded past its
    cores a hold may still come from elsewhere), 99 % of cycles within 5 deg (28 mm at
    the 0.32 m grip), RMS <= 1.5 deg, and no duty outside [-1, 1]."""
    r = fh.scenario_lossy(launched, watch, drop=0.3, delay_s=0.005)
    _report(r)
    assert r['running_fraction_lossy'] >= 0.95, r  # the loss itself never trips the watchdog
    # the loss was real: the relay dropped ~30 % of what it got in the lossy phase
    assert r['relay_received'] > 1000 and 0.25 < r['relay_dropped'] / r['relay_received'] < 0.35, r
    assert r['lossy_p99_deg'] <= 5.0 and r['lossy_rms_deg'] <= 1.5, r
    assert r['max_abs_duty'] <= 1.0
    assert not r['out_of_bounds']


def test_second_commander_and_second_reference(launched, watch):
    specs = fh.bring_up(launched, watch, fh.sine_graph())
    r = fh.scenario_second_commander(launched, watch, specs)
    _report(r)
    assert r['command_sources'] == '2' and r['diag_level'] == fh.ERROR
    assert 'nodes publish duty cycles' in r['diag_message']
    assert r['hold_deviation_m'] <= fh.STILL_TOL_M  # refused: neither commander moves the arm
    assert r['commands_refused'] > 100  # while the controller kept commanding
    assert r['speed_after_m_s'] >= fh.MIN_SPEED_M_S
    r = fh.scenario_second_reference(launched, watch, specs)
    _report(r)
    assert r['modes_during'] == [fh.FAULT] and r['max_abs_duty_during'] == 0.0, r
    assert r['reference_sources'] == '2' and 'reference publishers' in r['diag_message']
    assert not r['out_of_bounds']


def test_emergency_stop_latches_until_reset(launched, watch):
    specs = fh.bring_up(launched, watch, fh.sine_graph())
    for target in (fh.CONTROLLER, fh.PLANT):
        r = fh.scenario_estop(launched, watch, target, specs)
        _report(r)
        assert r['estop_response'][0] and r['second_estop']
        # immediately: the pistons stand still by the time the call is answered (one 1 ms
        # sensor cycle of slack); the call itself took ~10 ms, up to ~95 ms at load 11
        assert r['still_before_answer_s'] >= -0.002, r
        assert r['detection_s'] <= r['call_round_trip_s'] + 0.002, r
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
    import os

    from elbow_control.graph import elbow_graph
    from elbow_control.launcher import LaunchedGraph

    with LaunchedGraph(echo=False, env={**os.environ, **env}) as graph:
        graph.start([s for s in elbow_graph() if s.name == fh.PLANT])
        # logged once the node (and so its participant, with every receive resource) exists
        graph.wait_for_log(fh.PLANT, 'waiting for the first valid command', timeout=20.0)
        return fh.dds_receive_threads(graph.process(fh.PLANT).pid)


def test_user_data_never_goes_over_shared_memory(tmp_path, monkeypatch):
    """The mechanism behind the two freeze checks above: with the nodes' own Fast DDS
    profile (node_tools.run sets it) a node opens no shared-memory port, even in
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST mode, where rmw_fastrtps adds a
    shared-memory transport of its own. Fast DDS's defaults, for contrast, do open one."""
    import os

    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)  # the node's own choice
    ours = _receive_threads_of_a_started_plant({})
    assert any(n.startswith('dds.udp.') for n in ours), ours
    assert not any(n.startswith('dds.shm.') for n in ours), ours
    empty = tmp_path / 'fastdds_defaults.xml'
    empty.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<dds xmlns="http://www.eprosima.com"><profiles/></dds>\n')
    defaults = _receive_threads_of_a_started_plant({'FASTDDS_DEFAULT_PROFILES_FILE': str(empty)})
    assert any(n.startswith('dds.shm.') for n in defaults), defaults
