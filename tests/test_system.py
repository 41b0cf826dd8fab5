"""System test: the main job (`make run`) in each deployment tracks the paper's trapezoids:
the four nodes over Fast DDS, as separate processes, or composed."""

import json

import numpy as np
import pytest

from elbow_eval.checks import check_duty, check_stroke, check_tracking

PROCESSES = {'processes': {'reference_node', 'fk_node', 'controller_node', 'plant_sim_node'},
             'container': {'elbow_container', 'plant_sim_node'},
             'single_process': {'elbow_container'}}


@pytest.fixture(scope='module', params=list(PROCESSES))
def job(request, tmp_path_factory):
    from elbow_tools import main_job
    from elbow_tools.recorder import read_mcap
    out = tmp_path_factory.mktemp(f'job_{request.param}')
    summary = main_job.run(main_job.parse_args(['--quiet', '--out', str(out),
                                                '--deployment', request.param]))
    return summary, read_mcap(summary['mcap'])


def test_every_process_exits_cleanly(job):
    summary, _ = job
    assert set(summary['exit_codes']) == PROCESSES[summary['deployment']]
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


def test_summary_json_is_written_and_complete(job):
    summary, _ = job
    on_disk = json.loads(open(summary['summary_json']).read())
    for key in ('theta_rms_motion_deg', 'phi_ss_deg', 'f1_max_abs_duty', 'loop_rate_hz',
                'sensor_to_command_latency_median_ms', 'plot', 'mcap'):
        assert key in on_disk, key
    import os
    assert os.path.getsize(on_disk['plot']) > 10000
