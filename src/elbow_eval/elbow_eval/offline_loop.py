"""Offline closed loop: plant -> neural FK -> dual PID -> plant, in one process. No ROS, no DDS.

The very same core classes as the ROS graph (``HydraulicPlant`` as in plant_sim_node,
``FkSolver`` over ``OnnxForwardKinematics`` as in fk_node,
``ElbowController`` as in controller_node, the reference ``Profile`` as in reference_node),
with the same declared parameters, stepped at the control period (1 kHz) in simulated
time: deterministic for a given seed and faster than real time.

One cycle k, at t_k = k * control_period (k = 0 .. N-1, the last sample at ``duration``):

1. the plant publishes a measured length sample ``plant.measure(rng)`` (noise, quantisation);
2. fk_node's solver turns it into angles (the network, ``refinement_steps`` guarded Newton
   steps, the exact IK check); a sample it refuses is dropped, as fk_node drops it: the
   controller does not run that cycle and the last duty stays applied (the next update
   then sees the longer dt);
3. ``ElbowController.update(profile(t_k), angles, dt)`` gives the duty f(t_k);
4. the plant is stepped over [t_k, t_k+1] with the duty computed ``latency_cycles`` cycles
   earlier (zero, valves closed, before the first one). latency_cycles = 0 is the graph
   with a sensor->FK->controller->plant round trip shorter than one period (plant_sim_node
   applies the last command received at its next tick); each extra cycle is 1 ms more of
   DDS/executor latency.

The plant starts at its own initial pose (theta = 0, phi = 0, as shipped), like the graph;
the default trapezoid starts at phi = 10 deg, so the first second is also a 10 deg step
response.

``run_offline(...) -> OfflineResult`` with the recorded arrays and ``summary()``
(``elbow_eval.metrics.tracking_metrics`` on the FK-measured angles the controller saw --
the quantity the DDS main job reports -- and, prefixed ``true_``, on the plant's exact pose:
the physical tracking error, FK error included).

CLI: ``python -m elbow_eval.offline_loop [--profile trapezoid] [--duration S]
[--kp .. --ki .. --kd ..] [--refinement-steps N] [--latency-cycles N] [--payload KG]
[--plot out.png] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from elbow_common.params import defaults, overlay
from elbow_control import references
from elbow_control.control_law import ElbowController, ReferenceExtrapolator
from elbow_control.pid import PidGains
from elbow_control.supervisor import controller_params, gains_from
from elbow_eval.metrics import AXES, plot_tracking, tracking_metrics
from elbow_fk import kinematics
from elbow_fk.fk_solver import fk_params

DEFAULT_DURATION_S = 10.0  # for profiles without a finite duration (sine, constant)
FK_MODES = ('onnx', 'exact')


def shipped_controller() -> dict:
    """controller_node's declared parameters (the shipped values)."""
    return defaults(controller_params())


def shipped_gains() -> PidGains:
    """The shipped gains, built as controller_node builds them."""
    return gains_from(shipped_controller())


def shipped_profile(kind: str | None = None) -> references.Profile:
    """The shipped reference (reference_node's declared parameters; ``kind`` overrides the
    profile), as reference_node builds it."""
    params = defaults(references.reference_params())
    return references.make_profile(kind or params['profile'], params)


def _resolve_gains(gains) -> PidGains:
    if gains is None:
        return shipped_gains()
    if isinstance(gains, PidGains):
        return gains
    if isinstance(gains, Mapping):  # controller_node parameters over the shipped ones
        return gains_from(overlay(controller_params(), gains, 'gains'))
    raise TypeError(f'gains must be PidGains, a mapping or None; got {type(gains).__name__}')


def _resolve_plant(plant_params):
    from elbow_plant_sim.hydraulics import PlantParams
    if plant_params is None:
        return PlantParams.defaults()
    if isinstance(plant_params, PlantParams):
        return plant_params
    if isinstance(plant_params, Mapping):  # plant_sim_node parameters over the shipped ones
        return PlantParams.defaults().replace(**plant_params)
    raise TypeError(f'plant_params must be PlantParams, a mapping or None; '
                    f'got {type(plant_params).__name__}')


def _resolve_profile(profile) -> references.Profile:
    if profile is None:
        return shipped_profile()
    if isinstance(profile, str):
        return shipped_profile(profile)
    if isinstance(profile, references.Profile):
        return profile
    raise TypeError(f'profile must be a Profile, a kind name or None; got {type(profile).__name__}')


@dataclass
class OfflineResult:
    """Recorded arrays of one offline run, one row per control cycle (t_k)."""

    t: np.ndarray  # (N,) [s]
    reference: np.ndarray  # (N, 2) (theta*, phi*) [rad] given to the controller
    measured: np.ndarray  # (N, 2) FK angles the controller used [rad] (NaN where dropped)
    true_pose: np.ndarray  # (N, 2) exact pose of the plant at t_k [rad]
    lengths: np.ndarray  # (N, 2) true elongations at t_k [m]
    measured_lengths: np.ndarray  # (N, 2) sensor readings at t_k [m]
    duty: np.ndarray  # (N, 2) duty computed at t_k (held over a dropped sample)
    applied_duty: np.ndarray  # (N, 2) duty the plant ran on over [t_k, t_k+1]
    error: np.ndarray  # (N, 2) controller's elongation error errorl = l - l* (Eq. 5) [m]
    at_end_stop: np.ndarray  # (N, 2) bool, stroke end stop reached at t_k
    profile: references.Profile
    gains: PidGains
    plant_params: Any
    settings: dict = field(default_factory=dict)
    wall_time_s: float = math.nan
    cpu_time_s: float = math.nan  # process CPU time of the loop (unaffected by other load)
    dropped: int = 0

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second (> 1: faster than real time)."""
        return self.duration / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def held_measurement(self) -> np.ndarray:
        """``measured`` with each dropped sample replaced by the last valid one (what the
        controller was acting on); the true pose before the first valid sample."""
        out = self.measured.copy()
        bad = ~np.all(np.isfinite(out), axis=1)
        if np.any(bad):
            idx = np.where(~bad, np.arange(len(out)), -1)
            np.maximum.accumulate(idx, out=idx)
            out = np.where((idx >= 0)[:, None], out[np.maximum(idx, 0)], self.true_pose)
        return out

    def summary(self) -> dict[str, Any]:
        """``tracking_metrics`` twice, plus FK error and run facts.

        Unprefixed keys: on the FK-measured angles the controller saw, i.e. the same
        quantity the DDS main job reports (it records controller_state). ``true_*`` keys:
        on the plant's exact pose, the physical tracking error (includes the FK error;
        the simulator's advantage). Duty and hold-segment keys are common.
        """
        measured = self.held_measurement()
        out = tracking_metrics(self.t, self.reference, measured, self.duty, self.profile)
        true = tracking_metrics(self.t, self.reference, self.true_pose, self.duty, self.profile)
        for key in [k for k in true if k.startswith(AXES)]:
            out[f'true_{key}'] = true[key]
        fk_error = np.abs(measured - self.true_pose)
        for j, axis in enumerate(AXES):
            out[f'fk_{axis}_max_error_deg'] = math.degrees(float(np.max(fk_error[:, j])))
        p = self.plant_params
        out.update(
            stroke_min_margin_mm=1e3 * float(np.min(self.lengths - np.array(p.stroke_min_m))),
            stroke_max_margin_mm=1e3 * float(np.min(np.array(p.stroke_max_m) - self.lengths)),
            end_stop_samples=int(np.count_nonzero(np.any(self.at_end_stop, axis=1))),
            dropped_samples=int(self.dropped),
            simulated_s=self.duration,
            wall_time_s=float(self.wall_time_s),
            realtime_factor=float(self.realtime_factor),
            cpu_time_s=float(self.cpu_time_s),
            cpu_realtime_factor=float(self.duration / self.cpu_time_s) if self.cpu_time_s > 0 else math.inf,
            cycle_cpu_us=float(1e6 * self.cpu_time_s / max(len(self.t), 1)),
            gains={'kp': self.gains.kp, 'ki': self.gains.ki, 'kd': self.gains.kd,
                   'derivative_filter_tau_s': self.gains.derivative_filter_tau,
                   'antiwindup': self.gains.antiwindup,
                   'tracking_time_constant_s': self.gains.tracking_time_constant},
            payload_mass_kg=float(p.payload_mass_kg),
            **self.settings,
        )
        return out


def run_offline(profile=None, duration: float | None = None, control_period: float = 0.001,
                plant_params=None, gains=None, refinement_steps: int | None = None, seed: int = 42,
                latency_cycles: int = 0, fk: str = 'onnx', *, geometry=None, model_path=None,
                reference_rate_hz: float | None = None,
                reference_extrapolation_s: float | None = None,
                fk_parameters: dict | None = None) -> OfflineResult:
    """Run the closed loop offline (see the module docstring for the cycle).

    profile: a ``references.Profile``, a kind name ('trapezoid', 'step', ...; parameters
      as reference_node declares them) or None (the shipped profile: the paper's trapezoids).
    duration: simulated seconds (default: the profile's duration, 10 s if infinite).
    plant_params: ``PlantParams``, a mapping of plant_sim_node parameters, or None (shipped).
    gains: ``PidGains``, a mapping of controller_node parameters, or None (shipped).
    refinement_steps: exact Newton steps after the network (fk_node's parameter; None =
      its declared default).
    seed: sensor-noise seed (plant_sim_node's random_seed is 42).
    latency_cycles: extra control periods between computing a duty and applying it.
    fk: 'onnx' (the shipped network, as fk_node) or 'exact' (Newton forward kinematics).
    reference_rate_hz: None = the reference evaluated at every cycle; a rate samples it at
      that rate, as reference_node publishing at that rate would, and controller_node's
      first-order hold (``ReferenceExtrapolator``) fills in between.
    reference_extrapolation_s: that hold's horizon (controller_node's
      reference_extrapolation_s when None; 0 = hold each sample).
    fk_parameters: fk_node parameters for its solver (``FkSolver``: admission, refinement,
      IK check), over their declared defaults; a sample the solver refuses is dropped, as
      fk_node drops it (e.g. ``refinement_steps=0`` needs ``ik_tolerance_m`` 5.5e-5).
    """
    if fk not in FK_MODES:
        raise ValueError(f'fk must be one of {FK_MODES}; got {fk!r}')
    if not (control_period > 0 and math.isfinite(control_period)):
        raise ValueError(f'control_period must be > 0 s; got {control_period!r}')
    if refinement_steps is None:
        refinement_steps = defaults(fk_params())['refinement_steps']
    latency_cycles, refinement_steps = int(latency_cycles), int(refinement_steps)
    if latency_cycles < 0 or refinement_steps < 0:
        raise ValueError('latency_cycles and refinement_steps must be >= 0')
    from elbow_plant_sim.hydraulics import HydraulicPlant

    profile = _resolve_profile(profile)
    gains = _resolve_gains(gains)
    params = _resolve_plant(plant_params)
    geom = geometry if geometry is not None else kinematics.Geometry.from_yaml()
    if duration is None:
        duration = profile.duration if math.isfinite(profile.duration) else DEFAULT_DURATION_S
    n = int(round(duration / control_period)) + 1

    plant = HydraulicPlant(params, geom)
    controller = ElbowController(geom, gains)
    rng = np.random.default_rng(seed)
    if fk == 'onnx':  # fk_node's solver, as fk_node builds it
        from elbow_fk import network
        from elbow_fk.fk_solver import FkSolver
        net = network.OnnxForwardKinematics(model_path or network.DEFAULT_MODEL, geometry=geom)
        solver = FkSolver(geom, net, {**defaults(fk_params()), **(fk_parameters or {}),
                                      'refinement_steps': refinement_steps})
    else:
        solver = None

    t = np.arange(n) * control_period
    if reference_rate_hz:
        ref_times = np.floor(t * reference_rate_hz + 1e-9) / reference_rate_hz
        samples = profile.sample(ref_times)
        ctl = shipped_controller()
        hold = ReferenceExtrapolator(
            (geom.theta_limits, geom.phi_limits),
            ctl['reference_extrapolation_s'] if reference_extrapolation_s is None
            else reference_extrapolation_s, ctl['reference_max_rate_rad_s'])
        reference = np.empty((n, 2))
        for k in range(n):
            if k == 0 or ref_times[k] != ref_times[k - 1]:
                hold.add(ref_times[k], *samples[k])
            reference[k] = hold.at(t[k])
    else:
        reference = profile.sample(t)
    measured = np.full((n, 2), np.nan)
    true_pose = np.empty((n, 2))
    lengths = np.empty((n, 2))
    measured_lengths = np.empty((n, 2))
    duty = np.empty((n, 2))
    applied = np.empty((n, 2))
    error = np.full((n, 2), np.nan)
    at_stop = np.empty((n, 2), dtype=bool)

    pending = deque([(0.0, 0.0)] * latency_cycles)  # computed, not yet applied (FIFO)
    current = (0.0, 0.0)
    last_update_k = None
    last_angles = None
    dropped = 0
    started, cpu_started = time.perf_counter(), time.process_time()
    for k in range(n):
        m = plant.measure(rng)
        measured_lengths[k] = m
        lengths[k] = plant.lengths
        true_pose[k] = plant.pose
        at_stop[k] = plant.at_end_stop
        if solver is not None:
            theta, phi, _ = solver.solve(float(m[0]), float(m[1]))  # refused: NaN, dropped
            angles = np.array((theta, phi))
        else:
            try:
                angles = kinematics.forward_kinematics(geom, m, initial=last_angles)
            except kinematics.UnreachableLengthsError:
                angles = np.array((math.nan, math.nan))
        if np.all(np.isfinite(angles)):
            measured[k] = angles
            last_angles = angles
            dt = control_period if last_update_k is None else (k - last_update_k) * control_period
            last_update_k = k
            out = controller.update(reference[k], angles, dt)
            current = out.duty
            error[k] = out.error
        else:
            dropped += 1  # fk_node drops it: no controller cycle, the last duty stays
        duty[k] = current
        if latency_cycles:
            pending.append(current)
            now = pending.popleft()
        else:
            now = current
        applied[k] = now
        if k < n - 1:
            plant.step(now, control_period)
    wall = time.perf_counter() - started
    cpu = time.process_time() - cpu_started

    settings = dict(control_period_s=control_period, refinement_steps=refinement_steps,
                    latency_cycles=latency_cycles, fk=fk, seed=seed,
                    reference_rate_hz=reference_rate_hz, profile=profile.name)
    return OfflineResult(t=t, reference=reference, measured=measured, true_pose=true_pose,
                         lengths=lengths, measured_lengths=measured_lengths, duty=duty,
                         applied_duty=applied, error=error, at_end_stop=at_stop,
                         profile=profile, gains=gains, plant_params=params, settings=settings,
                         wall_time_s=wall, cpu_time_s=cpu, dropped=dropped)


# ----------------------------------------------------------------------------------- CLI
def format_summary(s: Mapping[str, Any]) -> str:
    """The summary as printed by the CLI."""
    rtf = s['realtime_factor']
    g = s['gains']
    lines = [
        f"profile {s['profile']}, {s['simulated_s']:.3f} s simulated in {s['wall_time_s']:.2f} s wall: "
        f"{rtf:.1f}x real time ({'faster' if rtf > 1 else 'SLOWER: machine loaded?'}); CPU "
        f"{s['cpu_time_s']:.2f} s = {s['cycle_cpu_us']:.0f} us/cycle, "
        f"{s['cpu_realtime_factor']:.1f}x faster than real time on a free core",
        f"gains kp={g['kp']:g} ki={g['ki']:g} kd={g['kd']:g} tau_d={g['derivative_filter_tau_s']:g} s "
        f"Tt={g['tracking_time_constant_s']:g} s; fk={s['fk']} refinement_steps={s['refinement_steps']} "
        f"latency_cycles={s['latency_cycles']} payload={s['payload_mass_kg']:g} kg seed={s['seed']}",
        '                      theta               phi    (true pose; FK-measured in brackets)']
    for label, key in (('RMS error, motion', 'rms_motion_deg'), ('max error, motion', 'max_motion_deg'),
                       ('steady-state error', 'ss_deg'), ('max error, ss windows', 'ss_max_deg')):
        cells = [f"{s[f'true_{a}_{key}']:8.4f} [{s[f'{a}_{key}']:.4f}]" for a in AXES]
        lines.append(f'{label:22s}' + '  '.join(cells) + '  deg')
    lines.append(f"FK-measured vs true   {s['fk_theta_max_error_deg']:8.4f}           "
                 f"{s['fk_phi_max_error_deg']:8.4f}         deg, max (network + sensor noise)")
    lines.append(f"duty: max |f1| {s['f1_max_abs_duty']:.3f}, |f2| {s['f2_max_abs_duty']:.3f}; saturated "
                 f"{100 * s['f1_saturated_fraction']:.2f} % / {100 * s['f2_saturated_fraction']:.2f} % "
                 f"of samples, longest {s['f1_longest_saturation_s']:.3f} / "
                 f"{s['f2_longest_saturation_s']:.3f} s")
    lines.append(f"stroke margins min {s['stroke_min_margin_mm']:.2f} mm, max "
                 f"{s['stroke_max_margin_mm']:.2f} mm; end-stop samples {s['end_stop_samples']}; "
                 f"dropped samples {s['dropped_samples']}")
    return '\n'.join(lines)


def _json_ready(value):
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer)):
        return _json_ready(value.item())
    return value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m elbow_eval.offline_loop',
                                 description='Offline closed loop (plant, FK network, dual PID) '
                                             'without ROS, faster than real time.')
    ap.add_argument('--profile', default=None, choices=references.PROFILE_KINDS,
                    help="reference kind (reference_node's shipped parameters); default: the shipped profile")
    ap.add_argument('--duration', type=float, default=None, help='simulated seconds (default: the profile)')
    ap.add_argument('--kp', type=float, help='kp [1/m] (default: controller_node\'s)')
    ap.add_argument('--ki', type=float, help='ki [1/(m s)] (default: controller_node\'s)')
    ap.add_argument('--kd', type=float, help='kd [s/m] (default: controller_node\'s)')
    ap.add_argument('--tau-d', type=float, dest='tau_d', help='derivative filter time constant [s]')
    ap.add_argument('--refinement-steps', type=int, default=None,
                    help="exact Newton steps after the network (default: fk_node's refinement_steps)")
    ap.add_argument('--latency-cycles', type=int, default=0, help='extra control periods of latency')
    ap.add_argument('--payload', type=float, default=None, help='payload mass [kg] (default: plant_sim_node\'s, 0.5)')
    ap.add_argument('--seed', type=int, default=42)
    ap.add_argument('--fk', choices=FK_MODES, default='onnx')
    ap.add_argument('--period', type=float, default=0.001, help='control period [s]')
    ap.add_argument('--reference-rate', type=float, default=None,
                    help='hold the reference at this rate [Hz] (reference_node: 100)')
    ap.add_argument('--plot', metavar='PNG', help='write a Fig. 12-like plot')
    ap.add_argument('--json', metavar='FILE', help='write the summary as JSON')
    args = ap.parse_args(argv)

    overrides = {k: v for k, v in (('kp', args.kp), ('ki', args.ki), ('kd', args.kd),
                                   ('derivative_filter_tau_s', args.tau_d)) if v is not None}
    plant = {'payload_mass_kg': args.payload} if args.payload is not None else None
    try:
        result = run_offline(profile=args.profile, duration=args.duration, control_period=args.period,
                             plant_params=plant, gains=overrides or None,
                             refinement_steps=args.refinement_steps, seed=args.seed,
                             latency_cycles=args.latency_cycles, fk=args.fk,
                             reference_rate_hz=args.reference_rate)
    except (ValueError, TypeError) as exc:
        print(f'offline_loop: {exc}', file=sys.stderr)
        return 2
    summary = result.summary()
    print(format_summary(summary))
    if args.json:
        Path(args.json).write_text(json.dumps(_json_ready(summary), indent=2) + '\n')
        print(f'summary written to {args.json}')
    if args.plot:
        plot_tracking(result, args.plot)
        print(f'plot written to {args.plot}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
