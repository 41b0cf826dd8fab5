"""The fault table's arithmetic and text on made-up results (no graph, nothing timed):
what docs/safety.md prints is what the runs measured."""

import json

import pytest

from elbow_integration_tests import fault_table as ft


def _estop(detection_s, deviation_m=18e-6, out_of_bounds=()):
    return {'kind': 'estop', 'fault': 'plant_sim_node ~/emergency_stop', 'detection_s': detection_s,
            'valves': 'closed, latched until ~/reset', 'latched_deviation_m': deviation_m,
            'reset': (True, 'cleared'), 'reset_again': False, 'out_of_bounds': list(out_of_bounds)}


def test_a_row_gives_median_and_max_detection_and_the_last_runs_figure():
    runs = [_estop(0.010), _estop(0.002, out_of_bounds=['duty (nan, 0.0) at 1.000']),
            {'error': 'AssertionError: no emergency_stop answer within 5.0 s'}, _estop(0.004, 21e-6)]
    head, rule, row = ft.table({'plant_sim_node ~/emergency_stop': runs})
    assert (head, rule) == ft.TABLE_HEAD
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells == ['plant_sim_node ~/emergency_stop', '4 ms', '10 ms', 'closed, latched until ~/reset',
                     '1 (3 runs, 1 failed)',
                     'latched 1 s to 21 um; reset: True, second reset refused: True']


def test_a_scenario_that_always_failed_shows_its_error_in_one_cell():
    error = 'TimeoutError: graph not connected | waited\n30 s'
    (_, _, row) = ft.table({'fk (scenario failed)': [{'error': error}, {'error': 'later'}]})
    assert row == '| fk (scenario failed) | - | - | - | - | 2 of 2 runs failed: ' \
                  'TimeoutError: graph not connected / waited 30 s |'


def test_rows_without_a_detection_say_so():
    r = {'kind': 'stall', 'fault': 'plant_sim_node stalled 2 s (SIGSTOP), resumed', 'detection_s': None,
         'valves': 'closed (controller f = 0 during the stall)', 'resume_max_speed_m_s': 0.0301,
         'normal_max_speed_m_s': 0.0335, 'resume_max_rate_rad_s': 0.35, 'out_of_bounds': [],
         'resume_max_reference_rate_rad_s': 0.349, 'resume_max_error_deg': 1.26, 'before_max_error_deg': 0.31}
    (_, _, row) = ft.table({r['fault']: [r]})
    assert '| n/a | n/a |' in row and 'none (1 runs)' in row
    assert ('after the resume 30 mm/s (the 2 s before: 34 mm/s); tracked reference at up to 0.35 rad/s '
            '(limit 0.35), error up to 1.3 deg (before: 0.3)') in row


def test_a_plant_restart_counts_unexplained_and_lost_state_mismatches_apart():
    r = {'kind': 'plant_restart', 'max_abs_i_during': 0.0,
         'replay': {'checked': 1800, 'mismatches': 3, 'unexplained': [(1.0, 0.01)]}}
    assert ft.note(r) == ("no integration while away (max i 0); 1/1800 cycles after return differ "
                          "from a fresh PID's (2 more where a state was lost on the way)")


def test_a_controller_kill_without_restart_has_no_restart_figures():
    r = {'kind': 'controller_killed', 'plant_silence_s': 0.051, 'timeout_s': 0.05, 'residual_m': 2.2e-5}
    assert ft.note(r) == 'plant closed after 51 ms without a command (timeout 50 ms); arm held to 22 um'
    r.update(fresh_pid_mismatch=0.0, plant_follows_after_kill_s=2.14, first_mode_after_restart_waiting=True,
             replay={'checked': 700, 'mismatches': 1, 'unexplained': []})
    assert ft.note(r).endswith("new controller: first cycle a fresh PID's (mismatch 0e+00), 0/700 cycles "
                               "after it differ from a fresh PID's; plant follows it 2.1 s after the kill")
    r.update(fresh_pid_mismatch=0.0078, first_mode_after_restart_waiting=False)  # a later cycle's
    assert 'new controller: first cycle not seen, 0/700 cycles' in ft.note(r)


def test_a_saved_run_prints_the_same_table_again(tmp_path, capsys):
    results = {'plant_sim_node ~/emergency_stop': [_estop(0.001)]}
    saved = tmp_path / 'run.json'
    saved.write_text(json.dumps({'summary': '1 runs of each scenario', 'results': results},
                                   default=ft._json_default))
    assert ft.main(['--table-from', str(saved)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ['', '1 runs of each scenario', ''] + ft.table(results)


def test_controller_modes_are_named():
    r = {'kind': 'second_reference', 'modes_during': [4], 'modes_after_gone': [2, 4],
         'max_abs_duty_during': 0.0, 'resumed_after_reset_s': 0.012}
    assert ft.note(r) == 'FAULT while both spoke (max |f| 0), TIMEOUT/FAULT after the rogue left; ' \
                         'RUNNING 12 ms after ~/reset'


KNOWN = {'a': (ft.ALL, None), 'b': (ft.PROCESSES, None), 'c': (ft.SEPARATE_PLANT, None)}


def test_choose_leaves_out_what_a_deployment_has_no_such_fault_for():
    assert ft.choose('', 'processes', KNOWN) == (['a', 'b', 'c'], [])
    assert ft.choose('', 'container', KNOWN) == (['a', 'c'], ['b'])
    assert ft.choose('', 'single_process', KNOWN) == (['a'], ['b', 'c'])
    assert ft.choose('c,a', 'container', KNOWN) == (['c', 'a'], [])


def test_choose_refuses_unknown_keys_and_asked_for_ones_that_do_not_apply():
    with pytest.raises(ValueError, match="unknown scenario.*x; known: a, b, c"):
        ft.choose('a,x', 'processes', KNOWN)
    with pytest.raises(ValueError, match='b: not a fault of the single_process deployment'):
        ft.choose('a,b', 'single_process', KNOWN)
