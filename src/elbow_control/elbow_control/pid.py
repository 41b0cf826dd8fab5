"""PID controller for the elbow's two valve loops (paper Sec. 3, Fig. 4b). No ROS import.

Modelled on control_toolbox's ``Pid`` (parallel form, integral term stored in output
units, selectable anti-windup), with a first-order filter on the derivative and an
optional derivative-on-measurement path. Pure Python floats: one update costs about a
microsecond, so two of them (``DualPid``) fit comfortably in a 100 Hz-1 kHz cycle.

Sign convention (as in control_toolbox): ``error = setpoint - measurement`` and the
gains are non-negative, so a positive error drives a positive output. The paper's
Eq. 5 error is the other way round (``errorl_i = l_i - l_i*``) and a positive duty
extends the piston, so the controller passes ``error = -errorl_i = l_i* - l_i`` [m]
and ``measurement = l_i`` [m]; the output is then the duty cycle f_i in [-1, 1].

Discrete update, at each call with error e, step dt (> 0) and optional measurement y:

    p   = kp * e
    r   = (e - e_prev) / dt            derivative on error (default), or
    r   = -(y - y_prev) / dt           derivative on measurement (no kick on setpoint steps)
    df += (r - df) * dt / (tau + dt)   first-order filter, tau = derivative_filter_tau
    d   = kd * df                      (r = 0 on the first sample after construction/reset)
    i  += ki * e * dt                  (forward Euler; see anti-windup below)
    u_unsat = p + i + d;  u = clamp(u_unsat, u_min, u_max);  saturated = u != u_unsat

Anti-windup:
  * ``back_calculation``: after the output is computed, i += (u - u_unsat) * min(dt/Tt, 1),
    Tt = ``tracking_time_constant`` (0 selects the usual sqrt(kd/ki), or kp/ki if kd == 0).
    The min(., 1) keeps the correction stable when dt > Tt (it then tracks fully).
  * ``conditional_integration``: the integral is not advanced on a step where the output
    would saturate and ki*e pushes further into that saturation.
  * ``none``: plain integration (winds up; for comparison only).
``i_clamp`` (optional, > 0) additionally bounds |i| in every mode.

Gain changes (``set_gains``): because the integral is stored already multiplied by ki,
changing ki leaves the integral contribution, hence u, continuous (this is what
control_toolbox does; the equivalent with an error integral is rescaling it by
ki_old/ki_new). Changes of kp or kd act on the next update directly (a proportional /
derivative step, as in control_toolbox). Use ``reset()`` to drop the stored integral
(e.g. restarting after a fault, so nothing from before the fault is replayed).

State: ``Pid.state`` is a ``PidState`` snapshot of everything an update remembers (the
stored integral, the filtered derivative rate, the previous error or measurement);
``Pid.restore(state)`` puts one back. Tests compare snapshots (a refused update changed
nothing), and a replay of recorded controller_state cycles restores the recorded terms
before checking the next cycle.

Robustness: non-finite error/measurement or dt <= 0 raise ValueError and leave the
state untouched. Internal terms are bounded by ``TERM_LIMIT`` so that even absurd but
finite inputs (1e300 errors, 1e-300 s steps) give a finite, clamped output, never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, NamedTuple, Optional

ANTIWINDUP_MODES = ('back_calculation', 'conditional_integration', 'none')

# Bound on |p|, |i|, |d| and on the raw derivative rate: far beyond any useful value
# (duty is in [-1, 1]) yet keeps every sum finite, so no inf - inf = NaN is possible.
TERM_LIMIT = 1e150


def _clip(x: float, limit: float = TERM_LIMIT) -> float:
    return -limit if x < -limit else (limit if x > limit else x)


@dataclass(frozen=True)
class PidGains:
    """Gains and limits of one PID; validated on construction (ValueError names the field).

    kp [1/m], ki [1/(m s)], kd [s/m] for an error in metres and a dimensionless duty.
    """

    kp: float
    ki: float
    kd: float
    u_min: float = -1.0
    u_max: float = 1.0
    derivative_filter_tau: float = 0.0  # [s], 0 = unfiltered
    antiwindup: str = 'back_calculation'
    tracking_time_constant: float = 0.0  # [s], back-calculation; 0 = automatic
    i_clamp: Optional[float] = None  # bound on |i| (output units); None = no bound

    def __post_init__(self):
        for name in ('kp', 'ki', 'kd', 'u_min', 'u_max', 'derivative_filter_tau',
                     'tracking_time_constant'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'PidGains.{name} must be a number; got {value!r}')
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f'PidGains.{name} must be finite; got {value}')
            object.__setattr__(self, name, value)
        for name in ('kp', 'ki', 'kd'):
            if getattr(self, name) < 0.0:
                raise ValueError(f'PidGains.{name} must be >= 0 (error = setpoint - measurement); '
                                 f'got {getattr(self, name)}')
        for name in ('derivative_filter_tau', 'tracking_time_constant'):
            if getattr(self, name) < 0.0:
                raise ValueError(f'PidGains.{name} must be >= 0 s; got {getattr(self, name)}')
        if not self.u_min < self.u_max:
            raise ValueError(f'PidGains.u_min must be < u_max; got u_min={self.u_min}, '
                             f'u_max={self.u_max}')
        if self.antiwindup not in ANTIWINDUP_MODES:
            raise ValueError(f'PidGains.antiwindup must be one of {", ".join(ANTIWINDUP_MODES)}; '
                             f'got {self.antiwindup!r}')
        if self.i_clamp is not None:
            value = self.i_clamp
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'PidGains.i_clamp must be a number or None; got {value!r}')
            value = float(value)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'PidGains.i_clamp must be finite and > 0 (or None); got {value}')
            object.__setattr__(self, 'i_clamp', value)

    @property
    def effective_tracking_time_constant(self) -> float:
        """Tt used by back-calculation [s]: the set value, or sqrt(kd/ki) (kp/ki if kd == 0)."""
        if self.tracking_time_constant > 0.0 or self.ki == 0.0:
            return self.tracking_time_constant
        return math.sqrt(self.kd / self.ki) if self.kd > 0.0 else self.kp / self.ki

    def replace(self, **changes) -> PidGains:
        return replace(self, **changes)

    # Keys in a ROS parameter mapping -> field names (SI suffixes on the ROS side).
    # (Not annotated, so a plain class attribute rather than a dataclass field.)
    ROS_KEYS = {
        'kp': 'kp', 'ki': 'ki', 'kd': 'kd', 'u_min': 'u_min', 'u_max': 'u_max',
        'derivative_filter_tau_s': 'derivative_filter_tau', 'antiwindup': 'antiwindup',
        'tracking_time_constant_s': 'tracking_time_constant', 'i_clamp': 'i_clamp',
    }

    @classmethod
    def from_ros_params(cls, params: Mapping) -> PidGains:
        """Build from a ``ros__parameters`` mapping (controller_node's parameter names, e.g. a
        parameter file's section); other keys are ignored.

        kp, ki, kd are required. ``i_clamp: 0.0`` means no clamp (ROS parameters have no None).
        """
        missing = [k for k in ('kp', 'ki', 'kd') if k not in params]
        if missing:
            raise ValueError(f'PID parameters missing: {", ".join(missing)}')
        kwargs = {field: params[key] for key, field in cls.ROS_KEYS.items() if key in params}
        if kwargs.get('i_clamp') == 0:
            kwargs['i_clamp'] = None
        return cls(**kwargs)

    def to_ros_params(self) -> dict:
        out = {key: getattr(self, field) for key, field in self.ROS_KEYS.items()}
        out['i_clamp'] = 0.0 if self.i_clamp is None else self.i_clamp
        return out


class PidOutput(NamedTuple):
    u: float  # clamped output, in [u_min, u_max]
    p: float  # proportional contribution
    i: float  # integral contribution (after this step's anti-windup correction)
    d: float  # derivative contribution
    saturated: bool  # True if p + i + d (before correction) was outside [u_min, u_max]


class PidState(NamedTuple):
    """What a ``Pid`` remembers between updates (``Pid.state`` / ``Pid.restore``).

    At most one of ``previous_error`` / ``previous_measurement`` is set: the input of the
    derivative at the last update (the error, or the measurement when one was given);
    neither after construction or ``reset()`` (the next update has no derivative kick).
    """

    integral: float = 0.0  # stored integral contribution (output units)
    filtered_rate: float = 0.0  # the derivative filter's state, d = kd * filtered_rate
    previous_error: Optional[float] = None
    previous_measurement: Optional[float] = None


class Pid:
    """One PID loop. ``update(error, dt, measurement=None) -> PidOutput``; see module doc."""

    __slots__ = ('_g', '_kp', '_ki', '_kd', '_lo', '_hi', '_tau', '_mode', '_tt', '_iclamp',
                 '_i', '_df', '_prev', '_prev_kind')

    def __init__(self, gains: PidGains):
        if not isinstance(gains, PidGains):
            raise TypeError(f'Pid needs a PidGains; got {type(gains).__name__}')
        self._set(gains)
        self.reset()

    def _set(self, g: PidGains) -> None:
        self._g = g
        self._kp, self._ki, self._kd = g.kp, g.ki, g.kd
        self._lo, self._hi = g.u_min, g.u_max
        self._tau = g.derivative_filter_tau
        self._mode = ANTIWINDUP_MODES.index(g.antiwindup)  # 0 back-calc, 1 conditional, 2 none
        self._tt = g.effective_tracking_time_constant
        self._iclamp = TERM_LIMIT if g.i_clamp is None else min(g.i_clamp, TERM_LIMIT)

    @property
    def gains(self) -> PidGains:
        return self._g

    @property
    def integral(self) -> float:
        """Stored integral contribution (output units)."""
        return self._i

    @property
    def state(self) -> PidState:
        """A snapshot of the memory of this PID (see ``PidState``)."""
        if self._prev is None:
            return PidState(self._i, self._df)
        if self._prev_kind == 1:
            return PidState(self._i, self._df, previous_measurement=-self._prev)
        return PidState(self._i, self._df, previous_error=self._prev)

    def restore(self, state: PidState) -> None:
        """Put back a snapshot (``state``), e.g. one recorded cycle's terms; ValueError
        (state untouched) if a value is not finite or both previous inputs are given."""
        if not isinstance(state, PidState):
            raise TypeError(f'restore needs a PidState; got {type(state).__name__}')
        values = [state.integral, state.filtered_rate] + [
            v for v in (state.previous_error, state.previous_measurement) if v is not None]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in values):
            raise ValueError(f'Pid.restore: every value must be a finite number; got {state}')
        if state.previous_error is not None and state.previous_measurement is not None:
            raise ValueError('Pid.restore: give previous_error or previous_measurement, not both')
        self._i = _clip(float(state.integral), self._iclamp)
        self._df = float(state.filtered_rate)
        if state.previous_measurement is not None:
            self._prev, self._prev_kind = -float(state.previous_measurement), 1
        elif state.previous_error is not None:
            self._prev, self._prev_kind = float(state.previous_error), 0
        else:
            self._prev = self._prev_kind = None

    def reset(self) -> None:
        """Forget the integral and the derivative memory: the next update acts like a fresh Pid."""
        self._i = 0.0
        self._df = 0.0
        self._prev = None
        self._prev_kind = None

    def set_gains(self, gains: PidGains) -> None:
        """Swap gains at run time; the integral contribution is kept, so a ki change is bumpless.

        A new i_clamp is applied to the stored integral at once.
        """
        if not isinstance(gains, PidGains):
            raise TypeError(f'set_gains needs a PidGains; got {type(gains).__name__}')
        self._set(gains)
        self._i = _clip(self._i, self._iclamp)

    def update(self, error: float, dt: float, measurement: Optional[float] = None) -> PidOutput:
        """Advance one step. ``error`` = setpoint - measurement; ``dt`` [s] > 0.

        With ``measurement`` given, the derivative acts on -measurement (no kick when the
        setpoint steps); otherwise on the error. The controller node passes the measurement.
        """
        # Validation first, so a rejected call leaves the state untouched.
        try:
            e = float(error)
            h = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f'Pid.update: error and dt must be numbers; got {error!r}, {dt!r}') from None
        if not math.isfinite(e):
            raise ValueError(f'Pid.update: error must be finite; got {e}')
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f'Pid.update: dt must be finite and > 0 s; got {h}')
        if measurement is None:
            sig, kind = e, 0
        else:
            try:
                y = float(measurement)
            except (TypeError, ValueError):
                raise ValueError(f'Pid.update: measurement must be a number; got {measurement!r}') from None
            if not math.isfinite(y):
                raise ValueError(f'Pid.update: measurement must be finite; got {y}')
            sig, kind = -y, 1

        kp, ki, kd, lo, hi = self._kp, self._ki, self._kd, self._lo, self._hi

        # Derivative (filtered). No rate on the first sample or when the source switches.
        if kd != 0.0 or self._tau > 0.0:
            if self._prev is not None and self._prev_kind == kind:
                rate = _clip((sig - self._prev) / h)
            else:
                rate = 0.0
            tau = self._tau
            df = self._df
            self._df = df + (rate - df) * (h / (tau + h)) if tau > 0.0 else rate
            d = _clip(kd * self._df)
        else:
            self._df = 0.0
            d = 0.0
        self._prev, self._prev_kind = sig, kind

        p = _clip(kp * e)
        i_old = self._i
        if ki != 0.0:
            i = _clip(i_old + ki * e * h, self._iclamp)
        else:
            i = i_old
        u_unsat = p + i + d
        if self._mode == 1 and ki != 0.0:  # conditional integration
            if (u_unsat > hi and ki * e > 0.0) or (u_unsat < lo and ki * e < 0.0):
                i = i_old
                u_unsat = p + i + d
        u = lo if u_unsat < lo else (hi if u_unsat > hi else u_unsat)
        saturated = u != u_unsat
        if saturated and self._mode == 0 and ki != 0.0:  # back-calculation
            tt = self._tt
            gain = 1.0 if tt <= h else h / tt
            i = _clip(i + (u - u_unsat) * gain, self._iclamp)
        self._i = i
        return PidOutput(u, p, i, d, saturated)


class DualPid:
    """The paper's two PIDs (Fig. 4b), one per piston, with the same or separate gains.

    Two scalar ``Pid`` objects (~2 us per cycle for both, measured): a numpy-vectorised
    version would be slower, numpy's ~1 us per-operation overhead dominating for two elements.
    """

    __slots__ = ('pids',)

    def __init__(self, gains: PidGains, gains2: Optional[PidGains] = None):
        self.pids = (Pid(gains), Pid(gains if gains2 is None else gains2))

    def update(self, errors, dt: float, measurements=None) -> tuple[PidOutput, PidOutput]:
        """errors = (e1, e2); measurements = (y1, y2) or None. Both or neither piston updates:
        inputs of both are checked before either state changes."""
        e1, e2 = errors
        a, b = self.pids
        if measurements is None:
            y1 = y2 = None
        else:
            y1, y2 = measurements
        # Pre-check piston 2 so a bad second input cannot leave piston 1 advanced alone.
        for v in (e2,) if y2 is None else (e2, y2):
            try:
                ok = math.isfinite(v)
            except TypeError:
                ok = False
            if not ok:
                raise ValueError(f'DualPid.update: piston 2 inputs must be finite numbers; got {v!r}')
        return a.update(e1, dt, y1), b.update(e2, dt, y2)

    def reset(self) -> None:
        for pid in self.pids:
            pid.reset()

    def set_gains(self, gains: PidGains, gains2: Optional[PidGains] = None) -> None:
        self.pids[0].set_gains(gains)
        self.pids[1].set_gains(gains if gains2 is None else gains2)
