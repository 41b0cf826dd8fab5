"""The hardware-driver conformance suite (elbow_plant_sim.conformance), run for real.

The simulator must pass every clause of docs/hardware_driver.md (it is the reference
driver, and CI runs exactly this); a deliberately broken driver (tests/fixtures/
broken_driver.py: plant_sim_node that ignores the command timeout and clamps
out-of-range duties instead of refusing them) must fail exactly those clauses, so the
suite can fail. Both run as separate processes on this session's ROS domain.

The simulator is a Python process at 1 kHz: on an overloaded host (the suite reports
it: the simulator's own late_cycles, the load average per core) a timing or count
clause may fail for the host's sake; those clauses are then checked once more, alone,
and must pass then. A driver that really breaks a clause fails both times.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from elbow_control.launcher import find_executable
from elbow_plant_sim import conformance

FIXTURES = Path(__file__).resolve().parent / 'fixtures'
BROKEN_DRIVER = FIXTURES / 'broken_driver.py'


def run_suite(args: list[str], driver: list[str], json_path: Path, timeout: float = 120.0):
    proc = subprocess.run(args + ['--json', str(json_path), '--'] + driver, capture_output=True,
                          text=True, timeout=timeout)
    print(proc.stdout)
    report = json.loads(json_path.read_text()) if json_path.exists() else None
    return proc, report


def test_simulator_passes_every_clause(tmp_path):
    """`elbow conformance -- plant_sim_node`: every clause PASS, exit status 0, figures in JSON."""
    suite = [sys.executable, '-m', 'elbow_control.cli', 'conformance']
    driver = [find_executable('elbow_plant_sim', 'plant_sim_node')]
    proc, report = run_suite(suite, driver, tmp_path / 'sim.json')
    assert report is not None, proc.stdout + proc.stderr
    assert set(report['clauses']) == set(conformance.CLAUSE_IDS)
    lines = [line for line in proc.stdout.splitlines() if line[:4] in ('PASS', 'FAIL')]
    assert len(lines) == len(conformance.CLAUSE_IDS)
    failed = [c for c, v in report['clauses'].items() if not v['passed']]
    if failed and report.get('host_note'):
        # The suite said the host, not the driver, was overloaded (the simulator's own
        # late_cycles, the load average): check the failed clauses once more, alone. A
        # real regression fails again; a scheduling stall of a shared machine does not.
        print(f'retrying {failed} once: {report["host_note"]}')
        again, retry = run_suite(suite + ['--only', ','.join(['discovery', *failed, 'shutdown'])],
                                 driver, tmp_path / 'retry.json')
        assert again.returncode == 0, again.stdout + again.stderr
        report['clauses'].update({c: retry['clauses'][c] for c in failed})
    else:
        assert proc.returncode == 0 and report['passed'], proc.stdout + proc.stderr
    assert all(v['passed'] for v in report['clauses'].values())
    c = report['clauses']
    assert abs(c['rate']['relative_error']) <= 0.05
    assert report['declared']['command_timeout_s'] == pytest.approx(0.05)
    assert c['command_timeout']['detection_s'] <= 0.05 + 0.05
    assert c['timeout_diagnostics']['message'].startswith('valves closed:')
    for kind in conformance.BAD_CLASSES:
        figures = c[f'bad_{kind}']
        assert figures['excursion_m'] < 1e-4 and figures['rejected_total_delta'] >= 0.5 * figures['sent']
    assert c['emergency_stop']['stop_delay_s'] <= 0.05
    assert c['values']['non_finite'] == 0 and c['stamps']['not_increasing'] == 0
    assert c['shutdown']['exit_status'] == 0


def test_broken_driver_fails_the_clauses_it_breaks(tmp_path):
    """The suite fails a driver that ignores the timeout and clamps 1.5 to 1 -- and only on
    those clauses: the NaN class (which it still refuses) and shut-down pass."""
    only = 'discovery,command_timeout,timeout_diagnostics,bad_nan,bad_out_of_range,shutdown'
    proc, report = run_suite([sys.executable, '-m', 'elbow_plant_sim.conformance', '--only', only],
                             [sys.executable, str(BROKEN_DRIVER), 'ignore_timeout,clamp_out_of_range'],
                             tmp_path / 'broken.json')
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert report is not None and not report['passed']
    verdict = {k: v['passed'] for k, v in report['clauses'].items()}
    assert verdict == {'discovery': True, 'command_timeout': False, 'timeout_diagnostics': False,
                       'bad_nan': True, 'bad_out_of_range': False, 'shutdown': True}, proc.stdout
    assert report['clauses']['command_timeout']['detection_s'] is None  # never stopped (inf)
    assert report['clauses']['bad_out_of_range']['excursion_m'] > 1e-3  # it moved on 1.5
    assert report['clauses']['bad_out_of_range']['rejected_total_delta'] == 0
    assert 'FAIL  command_timeout' in proc.stdout and 'FAIL  bad_out_of_range' in proc.stdout


def test_usage_errors_exit_2():
    ran = [subprocess.run([sys.executable, '-m', 'elbow_plant_sim.conformance', *args],
                          capture_output=True, text=True, timeout=30) for args in
           (['--json', '/dev/null'], ['--only', 'no_such_clause', '--', 'true'])]
    assert [r.returncode for r in ran] == [2, 2]
    assert 'no driver command' in ran[0].stderr and 'no_such_clause' in ran[1].stderr
    assert all('Traceback' not in r.stderr for r in ran)
