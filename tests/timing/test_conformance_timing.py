"""The timing tier of the driver conformance suite (``make test-timing``): the simulator,
the reference driver, against every timing clause of docs/hardware_driver.md (sensor rate
by the driver's own cycle counters, sample latency, time from timeout and e-stop to valves
closed), judged (``--timing``) and printed. The graph tier runs the same suite with these
clauses reported only: they measure the host as much as the driver, so they need a quiet
machine."""

import json
import subprocess
import sys

import pytest

from elbow_tools import conformance as cf
from elbow_tools.launcher import find_executable

pytestmark = pytest.mark.timing


def test_the_simulator_meets_every_timing_clause(tmp_path):
    report_path = tmp_path / 'timing.json'
    proc = subprocess.run([sys.executable, '-m', 'elbow_tools.conformance', '--timing',
                           '--json', str(report_path), '--',
                           find_executable('elbow_plant_sim', 'plant_sim_node')],
                          capture_output=True, text=True, timeout=600)
    print(proc.stdout)
    report = json.loads(report_path.read_text())
    clauses = report['clauses']
    for clause in cf.TIMING_IDS:  # the figures, then the verdicts
        print(clause, {k: v for k, v in clauses[clause].items() if k != 'problems'})
    assert all(clauses[c]['judged'] for c in cf.TIMING_IDS)
    failed = [c for c, v in clauses.items() if v['passed'] is False]
    assert proc.returncode == 0 and not failed, proc.stdout + proc.stderr
