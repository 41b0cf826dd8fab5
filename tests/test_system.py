"""System test: the main job (`make run`) in each deployment tracks the paper's trapezoids:
the four nodes over Fast DDS, as separate processes, or composed, and the visualizer beside
them. The job records the graph's state at display rates (controller_state at 100 Hz carries
the duty cycles and piston lengths of its cycles)."""

import json
import math

import numpy as np
import pytest

from elbow_eval.checks import check_duty, check_stroke, check_tracking
from elbow_integration_tests.harness import stamp_s, unseen_stretches

PROCESSES = {'processes': {'reference_node', 'fk_node', 'controller_node', 'plant_sim_node',
                           'elbow_visualizer'},
             'container': {'elbow_container', 'plant_sim_node', 'elbow_visualizer'},
             'single_process': {'elbow_container', 'elbow_visualizer'}}
PROFILE_S = 10.0  # the trapezoids' profile, inside the 12 s the job records


def unseen(headers, stretch_s: float = 0.5) -> list[float]:
    """The stretches of the profile in which the recording holds none of these samples: what a
    check over them did not see. Coverage, not a count: how many a loaded host records is its
    rate, and the checks need the whole profile, not a number of samples."""
    stamps = [stamp_s(h) for h in headers]
    if not stamps:
        return [math.nan]
    return unseen_stretches(stamps, min(stamps), min(stamps) + PROFILE_S, round(PROFILE_S / stretch_s))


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
    assert not unseen(m.header for _, m in records['/controller_state'])
    duties = np.array([tuple(m.duty) for _, m in records['/controller_state']])
    assert check_duty(duties) == []


def test_pistons_stay_inside_their_stroke(job):
    _, records = job
    assert not unseen(m.header for _, m in records['/controller_state'])
    lengths = np.array([tuple(m.measured_length) for _, m in records['/controller_state']])
    assert check_stroke(lengths) == []


def test_the_recording_shows_the_arm(job):
    """What Foxglove / RViz replay: joint_states pairs stamp for stamp with controller_state
    (both at 100 Hz from the same samples) and carries the pose the controller used; the
    visualizer's markers are in the base frame."""
    _, records = job
    states = {(m.header.stamp.sec, m.header.stamp.nanosec): m for _, m in records['/controller_state']}
    joints = [m for _, m in records['/joint_states']]
    paired = [(j, states[(j.header.stamp.sec, j.header.stamp.nanosec)]) for j in joints
              if (j.header.stamp.sec, j.header.stamp.nanosec) in states]
    assert not unseen(j.header for j, _ in paired)
    for j, state in paired:
        assert (j.position[0], j.position[1]) == (state.measured_theta, state.measured_phi)
    markers = [m for _, m in records['/elbow_markers']]
    assert not unseen((array.markers[0].header for array in markers), stretch_s=1.0)  # 30 Hz
    assert {mk.header.frame_id for array in markers for mk in array.markers} == {'elbow_base'}


def test_summary_json_is_written_and_complete(job):
    summary, _ = job
    on_disk = json.loads(open(summary['summary_json']).read())
    for key in ('theta_rms_motion_deg', 'phi_ss_deg', 'f1_max_abs_duty', 'loop_rate_hz',
                'sensor_to_command_latency_median_ms', 'plot', 'mcap'):
        assert key in on_disk, key
    import os
    assert os.path.getsize(on_disk['plot']) > 10000
