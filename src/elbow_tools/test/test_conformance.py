"""The hardware-driver conformance suite (elbow_tools.conformance).

Its figures are checked on known data; then it runs for real: a deliberately broken driver
(fixtures/broken_driver.py: plant_sim_node that ignores the command timeout, clamps
out-of-range duties and reads a malformed nanosec as the time it adds up to) must fail
exactly the behavioural clauses it breaks, and the simulator (the reference driver) must
pass every behavioural clause. Timing clauses are reported, not judged, in this tier: they
measure the host as much as the driver."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from elbow_tools import conformance as cf
from elbow_tools.launcher import find_executable
from process_helpers import FIXTURES

SUITE = [sys.executable, '-m', 'elbow_tools.conformance']


# --------------------------------------------------------------------------------------
# the clauses and the figures
# --------------------------------------------------------------------------------------

def test_every_clause_is_behavioural_or_timing_and_every_bad_class_has_one():
    assert set(cf.BEHAVIOURAL_IDS) | set(cf.TIMING_IDS) == set(cf.CLAUSE_IDS)
    assert not set(cf.BEHAVIOURAL_IDS) & set(cf.TIMING_IDS)
    assert len(set(cf.CLAUSE_IDS)) == len(cf.CLAUSE_IDS)
    assert {f'bad_{k}' for k in cf.BAD_CLASSES} <= set(cf.BEHAVIOURAL_IDS)
    assert {'rate', 'sample_latency', 'timeout_delay', 'estop_delay'} <= set(cf.TIMING_IDS)
    assert cf.parser().parse_args(['--only', 'timing,shutdown']).only == [*cf.TIMING_IDS, 'shutdown']


def test_a_timing_result_is_judged_only_when_asked():
    assert cf.Result('rate', cf.TIMING, False, False, '').passed is None
    assert cf.Result('rate', cf.TIMING, False, True, '').passed is False
    assert cf.Result('stamps', cf.BEHAVIOUR, True, True, '').passed is True


def test_stop_delay_finds_where_a_rod_came_to_rest():
    t = np.arange(0.0, 0.5, 0.001)
    speed, stop = -0.02, 0.0405  # m/s until the valves shut 40.5 ms after the event at t = 0.1
    x = np.where(t < 0.1 + stop, speed * (t - 0.1), speed * stop)
    assert cf.stop_delay(t, x, 0.1, tol=3e-5) == pytest.approx(stop, abs=2e-3)  # ~ a period
    moving = speed * (t - 0.1)
    assert cf.stop_delay(t, moving, 0.1, tol=3e-5) == math.inf
    assert cf.stop_delay(t[:5], x[:5], 0.1, tol=3e-5) == math.inf  # too few samples to tell


def test_excursion_is_of_10_sample_averages():
    noise = np.tile([1e-5, -1e-5], 50)
    assert cf.excursion(noise) < 1e-6  # sensor noise averages out
    step = np.concatenate([np.zeros(50), np.full(50, 2e-4)])
    assert cf.excursion(step) == pytest.approx(2e-4)


def test_the_drivers_rate_comes_from_its_own_counter_and_stamps():
    # (arrival here, the driver's report stamp, its cycles): arrivals late and bunched up
    reports = [(10.9, 10.0, 1000), (11.0, 10.5, 1480), (12.6, 12.0, 2950)]
    rate, span = cf.driver_rate(reports)
    assert rate == pytest.approx(1950 / 2.0) and span == pytest.approx(2.0)
    assert cf.driver_rate(reports[:1]) is None
    assert cf.driver_rate([(0.0, 5.0, 10), (1.0, 5.0, 20)]) is None  # no time between them
    arrivals = np.arange(0.0, 2.0, 0.002)
    assert cf.reception_rate(arrivals, 0.5, 1.5) == pytest.approx(500.0, rel=0.01)


def test_usage_errors_exit_2():
    ran = [subprocess.run(SUITE + args, capture_output=True, text=True, timeout=120) for args in
           (['--json', '/dev/null'], ['--only', 'no_such_clause', '--', 'true'],
            ['--', '/no/such/driver'])]
    assert [r.returncode for r in ran] == [2, 2, 2]
    assert 'no driver command' in ran[0].stderr and 'no_such_clause' in ran[1].stderr
    assert "cannot start '/no/such/driver'" in ran[2].stderr
    assert all('Traceback' not in r.stderr for r in ran)


# --------------------------------------------------------------------------------------
# the suite against real drivers (multi-process)
# --------------------------------------------------------------------------------------

def run_suite(args: list[str], driver: list[str], json_path, timeout: float = 600.0):
    proc = subprocess.run(SUITE + args + ['--json', str(json_path), '--'] + driver,
                          capture_output=True, text=True, timeout=timeout)
    print(proc.stdout)
    report = json.loads(json_path.read_text()) if json_path.exists() else None
    return proc, report


@pytest.mark.graph
def test_broken_driver_fails_the_behavioural_clauses_it_breaks(tmp_path):
    """It ignores the timeout, clamps 1.5 to 1 and takes nanosec >= 1e9: exactly those
    clauses fail; the NaN class (which it still refuses), discovery and shutdown pass."""
    only = 'discovery,command_timeout,timeout_diagnostics,bad_nan,bad_out_of_range,bad_nanosec,shutdown'
    proc, report = run_suite(['--only', only],
                             [sys.executable, str(FIXTURES / 'broken_driver.py'),
                              'ignore_timeout,clamp_out_of_range,lenient_nanosec'],
                             tmp_path / 'broken.json')
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert report is not None and not report['passed']
    verdict = {k: v['passed'] for k, v in report['clauses'].items()}
    assert verdict == {'discovery': True, 'command_timeout': False, 'timeout_diagnostics': False,
                       'bad_nan': True, 'bad_out_of_range': False, 'bad_nanosec': False,
                       'shutdown': True}, proc.stdout
    clauses = report['clauses']
    assert clauses['command_timeout']['stopped'] is False  # it kept moving
    assert clauses['command_timeout']['travel_m'] >= 1e-2  # until the suite's travel cap
    for kind in ('out_of_range', 'nanosec'):
        assert clauses[f'bad_{kind}']['excursion_m'] > 1e-4  # it moved on them
        assert clauses[f'bad_{kind}']['rejected_total_delta'] == 0
    assert 'FAIL  command_timeout' in proc.stdout and 'FAIL  bad_out_of_range' in proc.stdout


@pytest.mark.graph
def test_simulator_passes_every_behavioural_clause(tmp_path):
    """`elbow conformance -- plant_sim_node`: every behavioural clause PASS, exit status 0;
    the timing clauses reported with their figures, not judged."""
    proc, report = run_suite([], [find_executable('elbow_plant_sim', 'plant_sim_node')],
                             tmp_path / 'sim.json')
    assert report is not None, proc.stdout + proc.stderr
    assert set(report['clauses']) == set(cf.CLAUSE_IDS)
    failed = [c for c, v in report['clauses'].items() if v['passed'] is False]
    assert proc.returncode == 0 and report['passed'] and not failed, proc.stdout + proc.stderr
    clauses = report['clauses']
    assert all(clauses[c]['passed'] is True for c in cf.BEHAVIOURAL_IDS)
    assert all(clauses[c]['judged'] is False and clauses[c]['passed'] is None for c in cf.TIMING_IDS)
    lines = [line[:4] for line in proc.stdout.splitlines() if line[:4] in ('PASS', 'FAIL', 'TIME')]
    assert lines.count('PASS') == len(cf.BEHAVIOURAL_IDS) and lines.count('TIME') == len(cf.TIMING_IDS)
    assert clauses['rate']['rate_hz'] > 0 and clauses['rate']['received_hz'] > 0  # figures, not verdicts
    assert report['declared']['command_timeout_s'] == pytest.approx(0.05)
    assert clauses['timeout_diagnostics']['message'].startswith('valves closed:')
    for kind in cf.BAD_CLASSES:
        assert clauses[f'bad_{kind}']['rejected_total_delta'] >= 1
    assert clauses['two_commanders']['problems'] == []
    assert clauses['values']['non_finite'] == 0 and clauses['stamps']['not_increasing'] == 0
    assert clauses['shutdown']['exit_status'] == 0
