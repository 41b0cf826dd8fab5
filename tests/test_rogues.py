"""Strangers on the graph (a second driver, a stray bag replay, a rogue node, a second
graph on the same domain): one source per stream, judged by DDS identity, never by name.
Each test is one probe that once drove the arm to a hinge stop or let a spoofed name in."""

import math

import pytest
from elbow_msgs.msg import Topics

from elbow_integration_tests import harness as fh

report = fh.report

DRIFT_DEG = 2.0  # following the rogue's pose 20 deg away would move the arm by ~20 deg


@pytest.mark.parametrize('topic', [Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES])
@pytest.mark.parametrize('lead_s', [0.0, 0.005])
def test_a_second_sensor_source_never_moves_the_arm(launched, watch, topic, lead_s):
    r = fh.scenario_rogue_sensor(launched, watch, topic, lead_s)
    report(r)
    assert r['diag_level'] == fh.ERROR and '2 sources publish' in r['diag_message'], r
    assert r['running_during'] == 0 and fh.RUNNING not in r['modes_during'], r  # valves closed
    assert r['max_drift_deg'] <= DRIFT_DEG, r  # the arm did not follow the rogue
    assert r['resumed_after_s'] > 0  # and the loop took its sensor back once the rogue left
    assert not r['out_of_bounds']


@pytest.mark.parametrize('name', ['elbow_rogue_commander', 'plant_sim_node', 'controller_node'])
def test_a_second_commander_latches_the_plant_until_reset_whatever_its_name(launched, watch, name):
    r = fh.scenario_second_commander(launched, watch, rogue_name=name)
    report(r)
    assert r['diag_level'] == fh.ERROR and '2 sources publish duty_cycles' in r['diag_message'], r
    assert r['hold_deviation_m'] <= fh.STILL_TOL_M  # neither commander moves the arm
    assert r['commands_refused'] > 50  # while the controller kept commanding
    assert r['latched_deviation_m'] <= fh.STILL_TOL_M and 'valves closed' in r['latched_message'], r
    assert 'cleared' in r['reset_message']
    assert r['speed_after_m_s'] >= fh.MIN_SPEED_M_S
    assert not r['out_of_bounds']


@pytest.mark.parametrize('name', ['elbow_rogue_reference', 'controller_node'])
def test_a_second_reference_source_latches_the_controller_until_reset(launched, watch, name):
    r = fh.scenario_second_reference(launched, watch, rogue_name=name)
    report(r)
    assert r['modes_during'] == [fh.FAULT] and r['max_abs_duty_during'] == 0.0, r
    assert r['modes_after_gone'] == [fh.FAULT], r  # latched: the rogue is gone, no reset yet
    assert '2 sources publish reference_angles' in r['diag_message'], r
    assert 'cleared' in r['reset_message']
    assert not r['out_of_bounds']


@pytest.mark.parametrize('target', [fh.PLANT, fh.FK])
def test_control_resumes_gently_after_a_stall(launched, watch, target):
    # 1.5 s: the controller's resume, not Fast DDS's rediscovery (a stall as long as the
    # 2 s discovery lease drops the stalled participant from the graph, or not, by chance)
    r = fh.scenario_resume_after_stall(launched, watch, target, stall_s=1.5)
    report(r)
    # the gentle return moves the tracked reference at <= resume_max_rate_rad_s (0.35 rad/s,
    # a declared limit): the reference the controller tracked never jumps (the old jump to
    # the live reference drove the rods at 77-83 mm/s) ...
    assert r['resume_max_reference_rate_rad_s'] <= r['resume_max_rate_rad_s'] * (1 + 1e-6), r
    # ... so the rods move at about what that rate needs: at most 19 mm/s at the worst
    # Jacobian of the workspace, twice that for the tracking transient on top (measured
    # 19-21 mm/s; the rods' top speed is 80 mm/s, the old lurch 77-83 mm/s). A loop slowed
    # by a loaded machine overshoots the same way on the sine before the stall (there up to
    # 46 mm/s, where 31 is usual), and after the resume by as much (61 mm/s then): the rods
    # are judged against that run's own tracking, never faster than half as much again
    assert r['resume_max_speed_m_s'] <= max(0.04, 1.5 * r['normal_max_speed_m_s']), r
    assert not r['out_of_bounds']


def test_safety_limits_cannot_be_loosened_at_run_time(launched, observer):
    from elbow_bringup.graph import elbow_graph
    launched.start(elbow_graph(visualize=False))
    observer.wait_for_topics({'/' + Topics.DUTY_CYCLES: (1, 1)}, timeout=30.0)
    # looser values inside each range (rclpy itself refuses what lies outside)
    for node, name, loose, tight in (('/plant_sim_node', 'command_timeout_s', 0.1, 0.02),
                                     ('/controller_node', 'measurement_timeout_s', 0.1, 0.02),
                                     ('/controller_node', 'reference_timeout_s', 1.0, 0.2),
                                     ('/fk_node', 'max_stamp_age_s', 0.2, 0.05)):
        refused = observer.set_parameters(node, {name: loose})[0]
        assert not refused.successful and 'can only be lowered' in refused.reason, (node, refused)
        assert observer.get_parameters(node, [name])[name] < loose
        accepted = observer.set_parameters(node, {name: tight})[0]
        assert accepted.successful, (node, accepted.reason)
        assert observer.get_parameters(node, [name])[name] == pytest.approx(tight)
    change = observer.diagnostics.wait(
        'plant_sim_node', lambda s: 'command_timeout_s' in fh.diag_values(s).get('last_parameter_change', ''),
        timeout=10.0)
    assert change is not None
    assert '0.05 -> 0.02' in fh.diag_values(change[1])['last_parameter_change']
    assert math.isfinite(float(fh.diag_values(change[1])['parameter_changes']))
