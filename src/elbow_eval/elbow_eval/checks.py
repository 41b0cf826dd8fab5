"""The checks of a closed-loop run, shared by the system test (tests/test_system.py, through
the project's own launcher), the launch tests (elbow_bringup/test/*.launch.py, under the
real launch_test) and the main job's summary.

Thresholds, on the paper's trapezoids (Fig. 12) with the shipped gains:
* steady-state error < 0.1 deg per angle: the target of the issue; the offline loop
  reaches it with margin (docs/tuning.md), and FK refinement keeps the network's
  error (0.23 deg worst alone on the 1-degree grid) out of the measurement;
* RMS error during motion < 1 deg: the target of the issue;
* duty cycles inside [-1, 1] and rods inside their stroke: hard safety limits.
"""

from __future__ import annotations

import math

import numpy as np

STEADY_STATE_MAX_DEG = 0.1
RMS_MOTION_MAX_DEG = 1.0
STROKE_M = (-0.007, 0.071)  # the shipped plant's stroke_min_m / stroke_max_m (a test keeps them equal)


def check_tracking(metrics: dict) -> list[str]:
    """Problems with the tracking figures (tracking_metrics output); empty if none."""
    problems = []
    for axis in ('theta', 'phi'):
        ss, rms = metrics[f'{axis}_ss_deg'], metrics[f'{axis}_rms_motion_deg']
        if not (math.isfinite(ss) and ss < STEADY_STATE_MAX_DEG):
            problems.append(f'{axis} steady-state error {ss:.4f} deg >= {STEADY_STATE_MAX_DEG}')
        if not (math.isfinite(rms) and rms < RMS_MOTION_MAX_DEG):
            problems.append(f'{axis} RMS error during motion {rms:.3f} deg >= {RMS_MOTION_MAX_DEG}')
    return problems


def check_duty(duty: np.ndarray) -> list[str]:
    duty = np.asarray(duty, float)
    if not np.all(np.isfinite(duty)):
        return ['a duty cycle was not finite']
    worst = float(np.abs(duty).max()) if duty.size else 0.0
    return [] if worst <= 1.0 else [f'a duty cycle reached {worst:.4f}, outside [-1, 1]']


def check_stroke(lengths: np.ndarray, noise_m: float = 5e-5) -> list[str]:
    """Measured elongations inside the stroke (allowing for sensor noise)."""
    lengths = np.asarray(lengths, float)
    lo, hi = float(lengths.min()), float(lengths.max())
    if lo < STROKE_M[0] - noise_m or hi > STROKE_M[1] + noise_m:
        return [f'elongation range [{lo * 1e3:.3f}, {hi * 1e3:.3f}] mm leaves the stroke']
    return []
