"""The main job stops cleanly when its recording fails (issue 15, item 5b): a full disk in
the middle of the run, an unwritable output directory at its start. The job runs for real
(the four nodes as processes); what is asserted is what it does, never how fast."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from mcap.reader import make_reader


JOB = [sys.executable, '-m', 'elbow_tools.main_job', '--quiet', '--deployment', 'processes']
NODES = ('reference_node', 'fk_node', 'controller_node', 'plant_sim_node')


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith('elbow job: error:')]


@pytest.mark.graph
def test_a_full_disk_stops_the_job_cleanly(small_disk):
    """256 KiB fill within seconds of the graph's topics: the job stops the graph (every node
    exits 0: the plant closes its valves on the way out), says so in one line, exits 1,
    and the MCAP written so far opens with the standard reader."""
    # --record-all: the 1 kHz streams fill the disk in seconds
    r = subprocess.run(JOB + ['--out', str(small_disk), '--run-time', '600', '--record-all'],
                       capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'Traceback' not in r.stderr, r.stderr
    errors = error_lines(r.stderr)
    assert len(errors) == 1, r.stderr
    assert 'recording failed: cannot write' in errors[0] and 'No space left on device' in errors[0]
    assert 'the graph was stopped' in errors[0]
    assert 'node exit codes: ' + ', '.join(f'{n}=0' for n in NODES) in r.stdout, r.stdout
    mcap = small_disk / 'run.mcap'
    with open(mcap, 'rb') as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        messages = list(reader.iter_messages())
    assert messages and {'/piston_lengths', '/duty_cycles'} <= topics
    kept = int(errors[0].split(' keeps ')[1].split()[0])
    assert kept == len(messages)
    summary = small_disk / 'summary.json'
    if summary.exists():  # written where the freed space allowed it
        data = json.loads(summary.read_text())
        assert data['error'] == errors[0].split('error: ', 1)[1] and data['recorded_messages'] == kept
    else:
        assert 'summary not written' in r.stdout


def test_an_unwritable_output_directory_stops_the_job_before_it_starts(unwritable_dir):
    where, prefix = unwritable_dir
    for out, what in ((where / 'new', 'cannot create the output directory'),
                      (where, 'cannot record to')):
        r = subprocess.run(prefix + JOB + ['--out', str(out)], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 1, r.stdout + r.stderr
        assert r.stderr.strip().splitlines() == error_lines(r.stderr), r.stderr  # one line, nothing else
        assert len(error_lines(r.stderr)) == 1 and what in r.stderr and 'Permission denied' in r.stderr
        assert 'started' not in r.stdout + r.stderr  # no node was started
