"""System test: the four nodes as separate processes over Fast DDS track the paper's
trapezoids (the main job, `make run`, run into a temporary directory)."""

import json

import numpy as np
import pytest

from system_checks import check_duty, check_stroke, check_tracking


@pytest.fixture(scope='module')
def job(tmp_path_factory):
    from elbow_control import main_job
    out = tmp_path_factory.mktemp('job')
    summary = main_job.run(main_job.parse_args(['--quiet', '--out', str(out)]))
    from elbow_control.recorder import read_mcap
    return summary, read_mcap(summary['mcap'])


def test_every_node_exits_cleanly(job):
    summary, _ = job
    assert set(summary['exit_codes']) == {'reference_node', 'fk_node', 'controller_node', 'plant_sim_node'}
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']


def test_tracks_the_trapezoids(job):
    summary, _ = job
    assert check_tracking(summary) == []


def test_duty_cycles_stay_in_range(job):
    _, records = job
    duties = np.array([(m.f1, m.f2) for _, m in records['/duty_cycles']])
    assert len(duties) > 1000
    assert check_duty(duties) == []


def test_pistons_stay_inside_their_stroke(job):
    _, records = job
    lengths = np.array([(m.l1, m.l2) for _, m in records['/piston_lengths']])
    assert len(lengths) > 1000
    assert check_stroke(lengths) == []


def test_loop_runs_near_the_sensor_rate(job):
    summary, _ = job
    # The plant samples at 1 kHz; every sample should produce one control cycle.
    # Shared CI machines are noisy: the rate itself is a benchmark figure, this
    # only catches a loop that is not closed at the sensor rate at all.
    assert summary['loop_rate_hz'] > 500.0


def test_summary_json_is_written_and_complete(job):
    summary, _ = job
    on_disk = json.loads(open(summary['summary_json']).read())
    for key in ('theta_rms_motion_deg', 'phi_ss_deg', 'f1_max_abs_duty', 'loop_rate_hz',
                'sensor_to_command_latency_median_ms', 'plot', 'mcap'):
        assert key in on_disk, key
    import os
    assert os.path.getsize(on_disk['plot']) > 10000
