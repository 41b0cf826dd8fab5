"""Tracking metrics and the Fig. 12-like plot, on plain numpy arrays. No ROS import.

Shared by the offline closed loop (``elbow_eval.offline_loop``) and the DDS main job, so
both report the same numbers from the same definitions:

    m = tracking_metrics(t, reference, measured, duty, profile)

``t`` (N,) [s]; ``reference`` and ``measured`` (N, 2) [rad], columns (theta, phi); ``duty``
(N, 2) (f1, f2) in [-1, 1]; ``profile`` the ``elbow_control.references.Profile`` that produced
the reference (or None). Inputs are SI; the output dict is in degrees (keys ``*_deg``),
seconds (``*_s``) and plain fractions.

Definitions (per angle, ``a`` in {theta, phi}; error = reference - measured):

* Motion: the samples where that angle's reference is changing, |d ref/dt| > 0. With a
  ``profile`` this is decided on the profile itself (a central difference over +-1 us,
  threshold 1e-9 rad), so a reference that reached the controller sample-and-held (e.g.
  the graph's 100 Hz reference_node) is still classified by the underlying motion. Without
  a profile, motion is read off the recorded reference: its changes (> 1e-12 rad) closer
  than ``hold_gap`` (default 50 ms, several reference periods) to each other form one
  motion, which spans its first to its last change (plus the sample either side).
* ``a_rms_motion_deg`` / ``a_max_motion_deg``: RMS and max |error| over the motion samples
  (NaN if the angle never moves).
* Hold segments: maximal runs of non-motion samples lasting at least ``min_hold`` s (1 s):
  the reference has then been constant for at least 1 s. The steady-state window of a
  segment is its last ``ss_window`` s (0.5 s); a segment cut short by the end of the
  recording uses the last 0.5 s recorded.
* ``a_ss_deg``: the steady-state error, mean |error| over a segment's window, WORST
  (largest) segment; ``a_ss_segments_deg`` lists every segment's value in time order and
  ``hold_segments_s`` their (start, end) times. ``a_ss_max_deg`` is the max |error| and
  ``a_ss_pp_deg`` the peak-to-peak error within the windows (an oscillation would show
  here, far above the noise level).
* Per piston (``f1``, ``f2``): ``max_abs_duty``, ``saturated_fraction`` (share of samples
  with |f| >= 1 - 1e-9) and ``longest_saturation_s`` (longest uninterrupted run of
  saturated samples: "sustained" saturation).

``plot_tracking(result_like, path)`` draws references vs measured angles [deg] for theta
and phi, the errors, and the two duty cycles, in a PNG (matplotlib, Agg backend).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

AXES = ('theta', 'phi')
PISTONS = ('f1', 'f2')
SATURATION_LEVEL = 1.0 - 1e-9
_RATE_STEP_S = 1e-6  # half-width of the central difference on the profile
_RATE_TOL_RAD = 1e-9  # reference change over 2 us counted as motion (27 deg/s ramp -> 1e-6 rad)
_CHANGE_TOL_RAD = 1e-12


def _as_series(name: str, value, n: int | None, width: int | None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if width is None:
        if arr.ndim != 1:
            raise ValueError(f'{name} must have shape (N,); got {arr.shape}')
    elif arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f'{name} must have shape (N, {width}); got {arr.shape}')
    if n is not None and arr.shape[0] != n:
        raise ValueError(f'{name} has {arr.shape[0]} samples, t has {n}')
    return arr


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs (stop exclusive) of the True runs of a 1-D bool array."""
    if mask.size == 0:
        return []
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def motion_mask(t: np.ndarray, reference: np.ndarray, profile=None,
                hold_gap: float = 0.05) -> np.ndarray:
    """(N, 2) bool: True where that angle's reference is changing (see module doc)."""
    t = np.asarray(t, dtype=float)
    if profile is not None:
        # Every profile is defined for any finite t (constant before 0, except Sine which
        # continues), so sampling just before the first sample is safe.
        ahead = np.asarray(profile.sample(t + _RATE_STEP_S))
        behind = np.asarray(profile.sample(t - _RATE_STEP_S))
        return np.abs(ahead - behind) > _RATE_TOL_RAD
    reference = np.asarray(reference, dtype=float)
    out = np.zeros(reference.shape, dtype=bool)
    if len(t) < 2:
        return out
    for j in range(reference.shape[1]):
        change = np.flatnonzero(np.abs(np.diff(reference[:, j])) > _CHANGE_TOL_RAD)
        if change.size == 0:
            continue
        # A change happens between samples k and k+1. Changes closer than hold_gap to the
        # previous one belong to the same motion (a sample-and-held ramp changes once per
        # reference period); the motion spans its first to its last change.
        t_change = 0.5 * (t[change] + t[change + 1])
        new_burst = np.concatenate(([True], np.diff(t_change) > hold_gap))
        starts = t_change[new_burst]
        ends = t_change[np.concatenate((new_burst[1:], [True]))]
        for a, b in zip(starts, ends):
            # the sample just before the first change and just after the last one included,
            # as the profile-based test includes both corner samples of a ramp
            out[:, j] |= (t >= a - 0.5 * (t[1] - t[0]) - 1e-12) & (t <= b + 0.5 * (t[1] - t[0]) + 1e-12)
    return out


def tracking_metrics(t, reference, measured, duty, profile=None, *, ss_window: float = 0.5,
                     min_hold: float = 1.0, hold_gap: float = 0.05) -> dict[str, Any]:
    """Tracking metrics of one run (see the module docstring for every definition).

    Returns a flat dict: per angle ``{a}_rms_motion_deg``, ``{a}_max_motion_deg``,
    ``{a}_ss_deg`` (worst hold segment), ``{a}_ss_max_deg``, ``{a}_ss_pp_deg``,
    ``{a}_ss_segments_deg`` (list), ``{a}_hold_segments_s`` (list of (start, end));
    per piston ``{f}_max_abs_duty``, ``{f}_saturated_fraction``, ``{f}_longest_saturation_s``;
    and ``samples``, ``duration_s``.
    """
    t = _as_series('t', t, None, None)
    n = t.shape[0]
    reference = _as_series('reference', reference, n, 2)
    measured = _as_series('measured', measured, n, 2)
    duty = _as_series('duty', duty, n, 2)
    if n and not np.all(np.diff(t) > 0):
        raise ValueError('t must be strictly increasing')
    error = reference - measured
    moving = motion_mask(t, reference, profile, hold_gap)
    period = float(np.median(np.diff(t))) if n > 1 else 0.0
    out: dict[str, Any] = {'samples': int(n),
                           'duration_s': float(t[-1] - t[0] + period) if n else 0.0}

    for j, axis in enumerate(AXES):
        e = np.abs(error[:, j])
        em = e[moving[:, j]]
        if em.size:
            out[f'{axis}_rms_motion_deg'] = math.degrees(float(np.sqrt(np.mean(em ** 2))))
            out[f'{axis}_max_motion_deg'] = math.degrees(float(em.max()))
        else:
            out[f'{axis}_rms_motion_deg'] = out[f'{axis}_max_motion_deg'] = math.nan
        segments, means, windows = [], [], []
        for start, stop in _runs(~moving[:, j]):
            t0, t1 = t[start], t[stop - 1] + period  # the segment covers [t0, t1)
            if t1 - t0 < min_hold - 1e-9:
                continue
            window = (t >= t1 - ss_window - 1e-12) & (np.arange(n) >= start) & (np.arange(n) < stop)
            segments.append((float(t0), float(t1)))
            means.append(math.degrees(float(np.mean(e[window]))))
            windows.append(window)
        out[f'{axis}_hold_segments_s'] = segments
        out[f'{axis}_ss_segments_deg'] = means
        if windows:
            in_windows = np.any(windows, axis=0)
            signed = error[in_windows, j]
            out[f'{axis}_ss_deg'] = max(means)
            out[f'{axis}_ss_max_deg'] = math.degrees(float(np.max(np.abs(signed))))
            out[f'{axis}_ss_pp_deg'] = max(math.degrees(float(np.ptp(error[w, j]))) for w in windows)
        else:
            out[f'{axis}_ss_deg'] = out[f'{axis}_ss_max_deg'] = out[f'{axis}_ss_pp_deg'] = math.nan

    for j, name in enumerate(PISTONS):
        f = np.abs(duty[:, j])
        sat = f >= SATURATION_LEVEL
        out[f'{name}_max_abs_duty'] = float(f.max()) if n else math.nan
        out[f'{name}_saturated_fraction'] = float(np.mean(sat)) if n else math.nan
        runs = _runs(sat)
        out[f'{name}_longest_saturation_s'] = max((b - a for a, b in runs), default=0) * period
    return out


# ------------------------------------------------------------------------------ plotting
def _field(obj, *names):
    for name in names:
        if isinstance(obj, Mapping):
            if name in obj and obj[name] is not None:
                return obj[name]
        elif getattr(obj, name, None) is not None:
            return getattr(obj, name)
    return None


def plot_tracking(result_like, path, title: str | None = None) -> str:
    """Fig. 12-like PNG: theta and phi references vs measured [deg], errors, duty cycles.

    ``result_like``: an ``OfflineResult`` or any object / mapping with ``t`` (N,),
    ``reference`` (N, 2) [rad], ``measured`` (N, 2) [rad] and ``duty`` (N, 2); an optional
    ``true_pose`` (N, 2) [rad] is drawn too (simulation only). Returns the path written.
    """
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt

    t = np.asarray(_field(result_like, 't'), dtype=float)
    reference = np.degrees(np.asarray(_field(result_like, 'reference'), dtype=float))
    measured = np.degrees(np.asarray(_field(result_like, 'measured'), dtype=float))
    duty = np.asarray(_field(result_like, 'duty'), dtype=float)
    true_pose = _field(result_like, 'true_pose')
    true_pose = None if true_pose is None else np.degrees(np.asarray(true_pose, dtype=float))

    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True,
                             gridspec_kw={'height_ratios': [3, 3, 2, 2]})
    labels = (r'\theta', r'\varphi')
    for j, ax in enumerate(axes[:2]):
        ax.plot(t, reference[:, j], 'k--', lw=1.2, label=f'${labels[j]}_{{rif}}$ (reference)')
        ax.plot(t, measured[:, j], 'C0', lw=1.0, label=f'${labels[j]}$ measured (FK)')
        if true_pose is not None:
            ax.plot(t, true_pose[:, j], 'C3:', lw=1.0, label=f'${labels[j]}$ true')
        ax.set_ylabel(f'${labels[j]}$ [deg]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    ax = axes[2]
    actual = true_pose if true_pose is not None else measured
    for j in range(2):
        ax.plot(t, reference[:, j] - actual[:, j], f'C{j}', lw=0.8,
                label=f'${labels[j]}_{{rif}} - {labels[j]}$' + (' (true)' if true_pose is not None else ''))
    ax.set_ylabel('error [deg]')
    # Scale to the tracking itself: a start-up step (plant starting off the reference)
    # would otherwise flatten everything else; the clipped part is said in the label.
    err = np.abs(reference - actual)
    err = err[np.isfinite(err)]
    if err.size:
        lim = 1.2 * float(np.percentile(err, 99.5))
        if 0.0 < lim < float(err.max()):
            ax.set_ylim(-lim, lim)
            ax.set_ylabel(f'error [deg]\n(clipped at +-{lim:.2g})')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    ax = axes[3]
    ax.plot(t, duty[:, 0], 'C0', lw=0.8, label='$f_1$')
    ax.plot(t, duty[:, 1], 'C1', lw=0.8, label='$f_2$')
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel('duty cycle')
    ax.set_xlabel('t [s]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    fig.suptitle(title or 'Closed loop with trapezoidal references (cf. paper Fig. 12)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
