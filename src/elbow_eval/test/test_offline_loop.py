"""elbow_eval.offline_loop and elbow_eval.metrics: the tuned loop meets its targets.

Thresholds (docs/tuning.md, "Targets"): on the paper's trapezoids (reference_node's declared
profile) with the shipped plant (plant_sim_node's declared parameters: 0.5 kg payload,
sensor noise on) and the shipped gains (controller_node's declared parameters):

* steady-state error < 0.1 deg and RMS error during motion < 1 deg, per angle (the brief's
  targets; the tuned loop has ~0.004 / ~0.05 deg, so these only fail on a real regression);
* max error during motion < 1 deg (tuned: 0.34 deg, the ramp corners);
* no sustained saturation: the only saturation is the start-up step (the plant starts at
  phi = 0, the reference at 10 deg), < 0.2 s (tuned: 38 ms); after it |f| < 0.9 (tuned 0.6);
* no oscillation: peak-to-peak error within the steady-state windows < 0.1 deg (tuned 0.03).

The steady-state target is on the TRUE pose, so it needs refinement_steps = 1 in general
(the network alone can be off by more than 0.1 deg somewhere in the workspace); with
refinement_steps = 0 the true steady-state error is bounded by the network's own error at
the hold poses, which is what test_network_error_floor_without_refinement checks.
Whole file: ~5 offline runs, well under 30 s.
"""

import math

import numpy as np
import pytest

from elbow_control import references
from elbow_eval import metrics
from elbow_eval.offline_loop import main, run_offline, shipped_gains
from elbow_fk import kinematics, network

SS_TARGET_DEG = 0.1
RMS_TARGET_DEG = 1.0
MAX_MOTION_DEG = 1.0
STARTUP_SATURATION_S = 0.2
DUTY_AFTER_STARTUP = 0.9
SS_PP_DEG = 0.1
AXES = ('theta', 'phi')


@pytest.fixture(scope='module')
def tuned():
    result = run_offline(refinement_steps=1)
    return result, result.summary()


@pytest.fixture(scope='module')
def tuned_no_refinement():
    # the network alone reproduces the widened corners to 52 um: fk_node needs this tolerance
    result = run_offline(refinement_steps=0, fk_parameters={'ik_tolerance_m': 5.5e-5})
    return result, result.summary()


@pytest.fixture(scope='module')
def no_integral():
    result = run_offline(gains={'ki': 0.0}, refinement_steps=1)
    return result, result.summary()


def test_shipped_gains_are_the_tuned_ones():
    g = shipped_gains()
    assert (g.kp, g.ki, g.kd) == (1500.0, 30000.0, 0.0)
    assert g.antiwindup == 'back_calculation' and g.tracking_time_constant == 0.01


@pytest.mark.parametrize('prefix', ['true_', ''])  # true pose / FK-measured (controller's view)
def test_trapezoid_tracked_within_targets(tuned, prefix):
    _, s = tuned
    for axis in AXES:
        assert s[f'{prefix}{axis}_ss_deg'] < SS_TARGET_DEG, axis
        assert s[f'{prefix}{axis}_rms_motion_deg'] < RMS_TARGET_DEG, axis
        assert s[f'{prefix}{axis}_max_motion_deg'] < MAX_MOTION_DEG, axis
        # three holds: start rest, plateau, final rest
        assert len(s[f'{prefix}{axis}_ss_segments_deg']) == 3


def test_no_oscillation_at_steady_state(tuned):
    # on the true pose: the FK-measured angles carry the sensor noise (theta: ~0.12 deg p-p)
    _, s = tuned
    for axis in AXES:
        assert s[f'true_{axis}_ss_pp_deg'] < SS_PP_DEG, axis


def test_no_sustained_saturation(tuned):
    result, s = tuned
    for f in ('f1', 'f2'):
        assert s[f'{f}_longest_saturation_s'] < STARTUP_SATURATION_S
    after = result.t >= 0.5  # the start-up step is over
    assert np.max(np.abs(result.duty[after])) < DUTY_AFTER_STARTUP


def test_duty_always_within_limits(tuned, no_integral):
    for result, _ in (tuned, no_integral):
        for arr in (result.duty, result.applied_duty):
            assert np.all(np.isfinite(arr))
            assert np.all(np.abs(arr) <= 1.0)


def test_plant_stays_inside_its_stroke(tuned, no_integral):
    for result, s in (tuned, no_integral):
        p = result.plant_params
        assert np.all(result.lengths >= np.array(p.stroke_min_m))
        assert np.all(result.lengths <= np.array(p.stroke_max_m))
        assert not np.any(result.at_end_stop)  # never even touches a stop
        assert s['stroke_min_margin_mm'] > 1.0 and s['stroke_max_margin_mm'] > 1.0
        assert s['dropped_samples'] == 0 and np.all(np.isfinite(result.measured))


def test_network_error_floor_without_refinement(tuned_no_refinement):
    """fk_node's default (network only): the controller drives the FK-measured angles onto
    the reference, so the true steady-state error is the network's error at the hold poses
    (+ noise), whatever that network is."""
    result, s = tuned_no_refinement
    for axis in AXES:
        assert s[f'{axis}_ss_deg'] < SS_TARGET_DEG
        assert s[f'{axis}_rms_motion_deg'] < RMS_TARGET_DEG
    geom = kinematics.Geometry.from_yaml()
    net = network.OnnxForwardKinematics(network.DEFAULT_MODEL)
    prof = result.profile
    hold_poses = np.array([prof.start, prof.plateau])
    lengths = kinematics.inverse_kinematics(geom, hold_poses[:, 0], hold_poses[:, 1])
    floor = np.degrees(np.max(np.abs(net(lengths) - hold_poses), axis=0))
    for j, axis in enumerate(AXES):
        assert s[f'true_{axis}_ss_deg'] <= floor[j] + 0.02, (axis, floor[j])


def test_deterministic_for_a_seed():
    a = run_offline(duration=1.5, seed=7)
    b = run_offline(duration=1.5, seed=7)
    for name in ('t', 'reference', 'measured', 'true_pose', 'lengths', 'measured_lengths',
                 'duty', 'applied_duty', 'error', 'at_end_stop'):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    c = run_offline(duration=0.2, seed=8)
    assert not np.array_equal(a.measured_lengths[:len(c.t)], c.measured_lengths)


def test_latency_cycles_delay_the_applied_duty():
    r = run_offline(duration=0.3, latency_cycles=3)
    assert np.all(r.applied_duty[:3] == 0.0)
    assert np.array_equal(r.applied_duty[3:], r.duty[:-3])


def test_integral_reduces_the_ramp_error(tuned, no_integral):
    _, s_tuned = tuned
    _, s_p = no_integral
    for axis in AXES:
        # P only leaves a constant following error on the ramps (~0.26 / 0.40 deg RMS)
        assert s_p[f'true_{axis}_rms_motion_deg'] > 3.0 * s_tuned[f'true_{axis}_rms_motion_deg'], axis


def test_cli_prints_summary_and_writes_json(tmp_path, capsys):
    out = tmp_path / 'summary.json'
    assert main(['--duration', '0.5', '--json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'real time' in text and 'steady-state error' in text
    import json
    data = json.loads(out.read_text())
    assert data['gains']['kp'] == 1500.0 and data['simulated_s'] == pytest.approx(0.5)


# ---------------------------------------------------------------------- tracking_metrics
def _synthetic():
    prof = references.Trapezoid(start=(0.0, 0.2), plateau=(0.5, 1.0), rise_time=1.0,
                                hold_time=2.0, fall_time=1.0, rest_time=2.0, delay=1.0)
    t = np.arange(7500) / 1000.0  # 0 .. 7.499 s at 1 kHz
    ref = prof.sample(t)
    moving = ((t >= 1.0) & (t <= 2.0)) | ((t >= 4.0) & (t <= 5.0))
    err = np.empty((len(t), 2))
    err[:, 0] = np.where(moving, 0.002, 0.0005)  # theta: constant errors
    alternating = np.where(np.arange(len(t)) % 2 == 0, 0.001, -0.001)
    err[:, 1] = np.where(moving, 0.003 * np.sin(2 * np.pi * 5.0 * t), alternating)
    duty = np.empty((len(t), 2))
    duty[:, 0] = np.where(t < 0.1, 1.0, 0.2)  # 100 saturated samples
    duty[:, 1] = -0.5
    return prof, t, ref, ref - err, duty, moving


def test_tracking_metrics_on_a_synthetic_signal():
    prof, t, ref, measured, duty, moving = _synthetic()
    np.testing.assert_array_equal(metrics.motion_mask(t, ref, prof)[:, 0], moving)
    m = metrics.tracking_metrics(t, ref, measured, duty, prof)
    deg = math.degrees
    assert m['theta_rms_motion_deg'] == pytest.approx(deg(0.002), rel=1e-9)
    assert m['theta_max_motion_deg'] == pytest.approx(deg(0.002), rel=1e-9)
    assert m['theta_ss_deg'] == pytest.approx(deg(0.0005), rel=1e-9)
    assert m['theta_ss_segments_deg'] == pytest.approx([deg(0.0005)] * 3, rel=1e-9)
    # 5 Hz sine over two whole 1 s motion intervals (+ one sample at each end)
    phi_motion = 0.003 * np.sin(2 * np.pi * 5.0 * t[moving])
    assert m['phi_rms_motion_deg'] == pytest.approx(deg(float(np.sqrt(np.mean(phi_motion ** 2)))), rel=1e-9)
    assert m['phi_rms_motion_deg'] == pytest.approx(deg(0.003 / math.sqrt(2.0)), rel=2e-3)
    assert m['phi_max_motion_deg'] == pytest.approx(deg(0.003), rel=1e-6)
    assert m['phi_ss_deg'] == pytest.approx(deg(0.001), rel=1e-9)
    assert m['phi_ss_pp_deg'] == pytest.approx(deg(0.002), rel=1e-9)
    segments = m['theta_hold_segments_s']
    assert [round(a, 3) for a, _ in segments] == [0.0, 2.001, 5.001]
    assert [round(b, 3) for _, b in segments] == [1.0, 4.0, 7.5]
    assert m['f1_max_abs_duty'] == 1.0 and m['f2_max_abs_duty'] == 0.5
    assert m['f1_saturated_fraction'] == pytest.approx(100 / 7500)
    assert m['f1_longest_saturation_s'] == pytest.approx(0.1)
    assert m['f2_saturated_fraction'] == 0.0 and m['f2_longest_saturation_s'] == 0.0


def test_tracking_metrics_without_profile_reads_the_recorded_reference():
    """The DDS main job has no profile object: motion is read off the reference samples.
    A 1 kHz reference gives the profile's own mask; a 100 Hz sample-and-hold one counts as
    moving from its first to its last step."""
    prof, t, ref, measured, duty, moving = _synthetic()
    np.testing.assert_array_equal(metrics.motion_mask(t, ref, None)[:, 0], moving)
    with_profile = metrics.tracking_metrics(t, ref, measured, duty, prof)
    without = metrics.tracking_metrics(t, ref, measured, duty)
    for key in ('theta_rms_motion_deg', 'phi_max_motion_deg', 'theta_ss_deg', 'phi_ss_deg'):
        assert without[key] == pytest.approx(with_profile[key], rel=1e-12), key
    held = prof.sample(np.floor(t * 100.0) / 100.0)  # as reference_node at 100 Hz
    mask = metrics.motion_mask(t, held, None)
    # the held reference first changes one period (10 ms) after the ramp starts
    assert np.all(mask[moving & (t > 1.0095) & (t < 1.999)])
    assert np.all(mask[moving & (t > 4.0095) & (t < 4.999)])
    assert not np.any(mask[(t > 2.011) & (t < 4.0)])  # plateau: holding
    m = metrics.tracking_metrics(t, held, held, duty)
    assert m['theta_rms_motion_deg'] == 0.0 and m['phi_ss_deg'] == 0.0
    assert len(m['theta_hold_segments_s']) == 3


def test_tracking_metrics_rejects_bad_shapes():
    t = np.arange(10) * 0.001
    with pytest.raises(ValueError):
        metrics.tracking_metrics(t, np.zeros((10, 3)), np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError):
        metrics.tracking_metrics(t, np.zeros((9, 2)), np.zeros((10, 2)), np.zeros((10, 2)))


def test_plot_tracking_writes_a_png(tmp_path, tuned):
    result, _ = tuned
    path = metrics.plot_tracking(result, tmp_path / 'fig12.png')
    data = (tmp_path / 'fig12.png').read_bytes()
    assert path.endswith('fig12.png') and data[:8] == b'\x89PNG\r\n\x1a\n'
    # the same from a plain mapping (what the DDS main job passes)
    metrics.plot_tracking({'t': result.t, 'reference': result.reference,
                           'measured': result.measured, 'duty': result.duty},
                          tmp_path / 'mapping.png')
    assert (tmp_path / 'mapping.png').stat().st_size > 1000


# ---------------------------------------------------------------------- reference hold
def _motion_rms(result):
    err = np.degrees(result.true_pose - result.profile.sample(result.t))
    moving = np.any(np.abs(np.gradient(result.profile.sample(result.t), axis=0)) > 1e-9, axis=1)
    return np.sqrt(np.mean(err[moving] ** 2, axis=0))


def test_100hz_reference_with_the_hold_tracks_like_the_continuous_one(tuned):
    """controller_node's first-order hold (control_law.ReferenceExtrapolator) in the loop:
    a 100 Hz reference tracks the trapezoids nearly as well as one at every cycle, and
    clearly better than holding each sample."""
    continuous = _motion_rms(tuned[0])
    held = _motion_rms(run_offline(refinement_steps=1, reference_rate_hz=100,
                                   reference_extrapolation_s=0.0))
    extended = _motion_rms(run_offline(refinement_steps=1, reference_rate_hz=100))
    # measured: continuous 0.037/0.052, held 0.135/0.203, first-order hold 0.042/0.061 deg
    assert np.all(extended < 1.3 * continuous)
    assert np.all(held > 2.0 * extended)
