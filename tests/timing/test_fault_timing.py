"""The timing tier of the fault scenarios (``make test-timing``): how fast each fault is
detected, against the nodes' own timeouts plus MARGIN_S. It prints every figure.

The margin covers what a loaded 2-core machine adds to a 1 kHz Python loop: the plant and
the controller check their timeouts once per cycle / per 10 ms watchdog tick, and a cycle
can start late by a scheduler slice (4-10 ms under CFS with 4+ runnable processes). 50 ms
keeps the bound (100 ms: up to 8 mm of rod travel at full duty) short of a noticeable drift.
These thresholds need a machine that can run the loop: a quiet one.
"""

import pytest

from elbow_integration_tests import harness as fh

MARGIN_S = 0.05
pytestmark = pytest.mark.timing


def test_controller_kill_detected_within_the_plants_timeout(launched, watch):
    r = fh.scenario_controller_killed(launched, watch, restart=False)
    fh.report(r)
    assert r['detection_s'] <= r['timeout_s'] + MARGIN_S, r
    assert r['travel_after_last_command_m'] <= 2.0 * r['speed_m_s'] * (r['timeout_s'] + MARGIN_S), r
    # the plant's loop kept running through the kill (no frozen publish, docs/safety.md)
    assert r['plant_silence_s'] <= r['timeout_s'] + MARGIN_S, r
    assert 0.8 * r['timeout_s'] <= r['detection_s'], r  # the rods really moved until then


@pytest.mark.parametrize('how', ['kill', 'hang'])
def test_fk_loss_detected_within_the_measurement_timeout(launched, watch, how):
    r = fh.scenario_fk_lost(launched, watch, how)
    fh.report(r)
    assert r['detection_s'] <= r['timeout_s'] + MARGIN_S, r
    assert r['plant_max_gap_s'] <= 0.25, r  # a lost reader never stalls the plant's loop


@pytest.mark.parametrize('target', [fh.CONTROLLER, fh.PLANT])
def test_emergency_stop_holds_before_the_call_returns(launched, watch, target):
    r = fh.scenario_estop(launched, watch, target)
    fh.report(r)
    assert r['still_before_answer_s'] >= -0.002, r
    assert r['detection_s'] <= r['call_round_trip_s'] + 0.002, r


def test_lossy_delayed_measurements_degrade_gracefully(launched, watch):
    """30 % of the measurements lost, the rest 5 ms late (on top of what the machine adds):
    it keeps tracking (>= 95 % of cycles RUNNING), 99 % of cycles within 5 deg, RMS <= 1.5 deg."""
    r = fh.scenario_lossy(launched, watch, drop=0.3, delay_s=0.005)
    fh.report(r)
    assert r['running_fraction_lossy'] >= 0.95, r
    assert r['relay_received'] > 1000 and 0.25 < r['relay_dropped'] / r['relay_received'] < 0.35, r
    assert r['lossy_p99_deg'] <= 5.0 and r['lossy_rms_deg'] <= 1.5, r
    assert r['max_abs_duty'] <= 1.0 and not r['out_of_bounds']
