"""Reference profiles (theta*(t), phi*(t)) for the elbow (paper Sec. 4.3, Fig. 12). No ROS import.

Every profile is a callable ``profile(t) -> (theta, phi)`` [rad] of the time t [s] since the
profile started, with a vectorised ``profile.sample(t_array) -> array (..., 2)`` (column 0
theta, column 1 phi) and a ``duration`` [s]: for t >= duration the reference is constant
(``inf`` for ``Sine`` and ``Constant``, and for a trapezoid repeated forever). Before t = 0
every profile except ``Sine`` holds its t = 0 value.

Each profile checks at construction that the WHOLE reference stays inside the joint ranges
(theta in [-70, 70] deg, phi in [0, 90] deg by default) and raises ``ReferenceError``
(a ValueError) naming the axis, the time and the value in degrees; nothing is clipped.
Evaluating at a non-finite t raises ``ReferenceError`` too.

Parameters given "per axis" accept a (theta, phi) pair; time-like parameters (ramp and hold
times, frequencies, ...) may also be one number shared by both axes. Angle values must be
pairs, so a single number is never silently applied to both joints.

``make_profile(kind, params)`` builds any of them from a flat mapping of ROS-style keys
(``PROFILE_DEFAULTS`` lists them with their defaults; ``reference_params`` declares them,
with reference_node's own, as the node's parameters).

Note: ``ReferenceError`` here shadows Python's builtin of the same name (a weakref error)
in any module that imports it by name; ``import elbow_control.references as refs`` and
``refs.ReferenceError`` avoids the confusion.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, NamedTuple

import numpy as np

from elbow_common.params import Param

DATA_DIR = Path(__file__).resolve().parent / 'data'
EXAMPLE_CSV = DATA_DIR / 'waypoints_example.csv'

# Tolerance on the joint ranges [rad]: rounding level only (a value converted from degrees
# a different way than the limits may differ by an ulp); anything beyond is refused.
RANGE_TOL = 1e-12


class ReferenceError(ValueError):  # noqa: A001 (name fixed by the interface)
    """A reference profile that is malformed or leaves the joint ranges."""


class JointLimits(NamedTuple):
    theta: tuple[float, float]  # [rad]
    phi: tuple[float, float]  # [rad]

    @classmethod
    def from_geometry(cls, geometry) -> JointLimits:
        """From an ``elbow_fk.kinematics.Geometry`` (its theta_limits / phi_limits)."""
        return cls(tuple(geometry.theta_limits), tuple(geometry.phi_limits))


# Same values as elbow_fk.kinematics.Geometry's defaults and geometry.yaml (a test checks).
DEFAULT_LIMITS = JointLimits((math.radians(-70.0), math.radians(70.0)), (0.0, math.radians(90.0)))

AXES = ('theta', 'phi')


def _deg(x: float) -> str:
    return f'{math.degrees(x):.3f}'


def _number(owner: str, name: str, value, *, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ReferenceError(f'{owner}: {name} must be a number; got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ReferenceError(f'{owner}: {name} must be finite; got {value}')
    if minimum is not None and value < minimum:
        raise ReferenceError(f'{owner}: {name} must be >= {minimum:g}; got {value:g}')
    return value


def _pair(owner: str, name: str, value, *, scalar_ok: bool, minimum: float | None = None):
    """(theta, phi) pair of finite floats; a single number is allowed only if scalar_ok."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        if not scalar_ok:
            raise ReferenceError(f'{owner}: {name} must be a (theta, phi) pair; got {value!r}')
        value = (value, value)
    try:
        items = tuple(value)
    except TypeError:
        raise ReferenceError(f'{owner}: {name} must be a (theta, phi) pair; got {value!r}') from None
    if len(items) != 2:
        raise ReferenceError(f'{owner}: {name} must be a (theta, phi) pair; got {value!r}')
    return tuple(_number(owner, f'{name}[{axis}]', v, minimum=minimum)
                 for axis, v in zip(AXES, items))


def _limits(owner: str, limits) -> JointLimits:
    try:
        (tlo, thi), (plo, phi) = limits
    except (TypeError, ValueError):
        raise ReferenceError(f'{owner}: limits must be ((theta_lo, theta_hi), (phi_lo, phi_hi))') from None
    out = JointLimits((_number(owner, 'theta limit', tlo), _number(owner, 'theta limit', thi)),
                      (_number(owner, 'phi limit', plo), _number(owner, 'phi limit', phi)))
    for axis, (lo, hi) in zip(AXES, out):
        if not lo < hi:
            raise ReferenceError(f'{owner}: {axis} limits must be low < high; got {lo}, {hi}')
    return out


class Profile:
    """Base class: ``__call__``, ``sample``, ``duration``; subclasses implement ``_eval``."""

    name = 'profile'

    def __init__(self, limits=DEFAULT_LIMITS):
        self.limits = _limits(type(self).__name__, limits)

    # --- to implement -----------------------------------------------------------------
    def _eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    @property
    def duration(self) -> float:
        raise NotImplementedError

    # --- shared -----------------------------------------------------------------------
    def _check(self, axis: str, value: float, t: float, where: str = '') -> None:
        lo, hi = getattr(self.limits, axis)
        if not (lo - RANGE_TOL <= value <= hi + RANGE_TOL):
            raise ReferenceError(
                f'{where or type(self).__name__}: {axis} reference {_deg(value)} deg at t = {t:.3f} s '
                f'is outside the joint range [{_deg(lo)}, {_deg(hi)}] deg')

    def sample(self, t) -> np.ndarray:
        """Vectorised evaluation: array of shape t.shape + (2,), [..., 0] theta, [..., 1] phi [rad]."""
        try:
            t = np.asarray(t, dtype=float)
        except (TypeError, ValueError):
            raise ReferenceError(f'{type(self).__name__}: t must be numeric; got {t!r}') from None
        if not np.all(np.isfinite(t)):
            bad = t[~np.isfinite(t)].flat[0] if t.ndim else t
            raise ReferenceError(f'{type(self).__name__}: t must be finite; got {float(bad)}')
        theta, phi = self._eval(t)
        return np.stack(np.broadcast_arrays(theta, phi), axis=-1)

    def __call__(self, t: float) -> tuple[float, float]:
        if type(t) is float or type(t) is int:  # the node's path: one stamp, no numpy
            if not math.isfinite(t):
                raise ReferenceError(f'{type(self).__name__}: t must be finite; got {float(t)}')
            return self._at(float(t))
        if np.ndim(t) != 0:
            raise ReferenceError(f'{type(self).__name__}: call with one time; use sample() for arrays')
        return self._at(t)

    def _at(self, t) -> tuple[float, float]:
        """(theta, phi) at one finite time; a subclass may give a scalar twin of ``_eval``
        (numpy on one element costs ~70 us, a 1 kHz budget's worth)."""
        theta, phi = self.sample(t)
        return float(theta), float(phi)

    @classmethod
    def from_ros_params(cls, params: Mapping, **kwargs) -> Profile:
        """The profile named by ``params['profile']`` (default 'trapezoid'); see make_profile."""
        return make_profile(params.get('profile', 'trapezoid'), params, **kwargs)


# ------------------------------------------------------------------------------- trapezoid
@dataclass(frozen=True)
class _TrapAxis:
    start: float
    plateau: float
    delay: float
    rise: float
    hold: float
    fall: float
    rest: float
    repeats: int  # 0 = forever

    @property
    def period(self) -> float:
        return self.rise + self.hold + self.fall + self.rest

    @property
    def duration(self) -> float:
        return math.inf if self.repeats == 0 else self.delay + self.repeats * self.period

    def eval(self, t: np.ndarray) -> np.ndarray:
        u = t - self.delay
        period = self.period
        if period > 0.0:
            k = np.floor(u / period)
            tau = np.clip(u - k * period, 0.0, period)  # rounding could step just outside
        else:
            k = np.zeros_like(u)
            tau = np.full_like(u, np.inf)
        active = (u >= 0.0) & ((k < self.repeats) if self.repeats else True)
        a, p = self.start, self.plateau
        r, h, f = self.rise, self.hold, self.fall
        with np.errstate(divide='ignore', invalid='ignore'):
            rising = a + (p - a) * (tau / r) if r > 0 else np.full_like(u, p)
            falling = p + (a - p) * ((tau - r - h) / f) if f > 0 else np.full_like(u, a)
        value = np.select([tau < r, tau < r + h, tau < r + h + f], [rising, p, falling], a)
        # Never past the end points by rounding (they are what the range check verified).
        value = np.clip(value, min(a, p), max(a, p))
        return np.where(active, value, a)

    def at(self, t: float) -> float:
        """``eval`` at one time, in plain floats: the same operations in the same order, so
        the same value to the last bit (tested against ``eval``)."""
        u = t - self.delay
        period = self.period
        if period > 0.0:
            k = math.floor(u / period)
            tau = min(max(u - k * period, 0.0), period)
        else:
            k, tau = 0, math.inf
        a, p = self.start, self.plateau
        if u < 0.0 or (self.repeats and k >= self.repeats):
            return a
        r, h, f = self.rise, self.hold, self.fall
        if tau < r:  # then r > 0
            value = a + (p - a) * (tau / r)
        elif tau < r + h:
            value = p
        elif tau < r + h + f:  # then f > 0
            value = p + (a - p) * ((tau - r - h) / f)
        else:
            value = a
        return min(max(value, min(a, p)), max(a, p))


class Trapezoid(Profile):
    """Trapezoids on both axes: rest at ``start`` for ``delay``, ramp to ``plateau`` in
    ``rise_time``, hold ``hold_time``, ramp back in ``fall_time``, rest ``rest_time``; the
    cycle after the delay runs ``repeats`` times (0 = forever), then ``start`` is held.

    start, plateau: (theta, phi) [rad]. Times [s] and repeats: one value or a pair.
    Zero ramp times give steps.
    """

    name = 'trapezoid'

    def __init__(self, start, plateau, rise_time, hold_time, fall_time, rest_time,
                 delay=0.0, repeats=1, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        own = 'Trapezoid'
        start = _pair(own, 'start', start, scalar_ok=False)
        plateau = _pair(own, 'plateau', plateau, scalar_ok=False)
        times = {name: _pair(own, name, value, scalar_ok=True, minimum=0.0)
                 for name, value in (('delay', delay), ('rise_time', rise_time),
                                     ('hold_time', hold_time), ('fall_time', fall_time),
                                     ('rest_time', rest_time))}
        reps = _pair(own, 'repeats', repeats, scalar_ok=True, minimum=0.0)
        if any(r != int(r) for r in reps):
            raise ReferenceError(f'{own}: repeats must be whole numbers (0 = forever); got {repeats!r}')
        self.axes = []
        for j, axis in enumerate(AXES):
            ax = _TrapAxis(start[j], plateau[j], times['delay'][j], times['rise_time'][j],
                           times['hold_time'][j], times['fall_time'][j], times['rest_time'][j],
                           int(reps[j]))
            if ax.repeats == 0 and ax.period <= 0.0:
                raise ReferenceError(f'{own}: {axis} repeats forever (repeats=0) but its period '
                                     f'rise+hold+fall+rest is 0 s')
            self._check(axis, ax.start, 0.0, own)
            self._check(axis, ax.plateau, ax.delay + ax.rise, own)
            self.axes.append(ax)
        self.start, self.plateau = start, plateau

    def _eval(self, t):
        return self.axes[0].eval(t), self.axes[1].eval(t)

    def _at(self, t):
        if type(t) is not float:
            return super()._at(t)
        return self.axes[0].at(t), self.axes[1].at(t)

    @property
    def duration(self) -> float:
        return max(ax.duration for ax in self.axes)


# Fig. 12 defaults: simultaneous trapezoids on theta and phi (see paper_trapezoids()).
PAPER_TRAPEZOID = dict(
    start=(0.0, math.radians(10.0)),
    plateau=(math.radians(40.0), math.radians(70.0)),
    delay=1.0, rise_time=1.5, hold_time=3.0, fall_time=1.5, rest_time=3.0, repeats=1,
)


def paper_trapezoids(limits=DEFAULT_LIMITS) -> Trapezoid:
    """Default profile after the paper's Fig. 12: simultaneous trapezoids on both rotations.

    theta 0 -> 40 deg and phi 10 -> 70 deg, together: 1 s at rest, 1.5 s ramps, 3 s plateau,
    1.5 s ramp back, 3 s at rest (10 s in all). The paper gives no numbers; these stay clear
    of the joint limits (room for overshoot) and need at most ~34 mm/s of piston speed
    on the ramps (piston 2, by the Jacobian of the shipped geometry), i.e. ~55 % of the
    ~60 mm/s of a fully open valve, leaving duty headroom for the feedback to correct.
    Both plateaux and rests are long enough to show the steady-state error.
    """
    return Trapezoid(limits=limits, **PAPER_TRAPEZOID)


# ------------------------------------------------------------------------ step / constant
class Step(Profile):
    """``initial`` (theta, phi) before ``step_time`` [s] (one value or per axis), ``final`` from then on."""

    name = 'step'

    def __init__(self, initial, final, step_time=1.0, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        own = 'Step'
        self.initial = _pair(own, 'initial', initial, scalar_ok=False)
        self.final = _pair(own, 'final', final, scalar_ok=False)
        self.step_time = _pair(own, 'step_time', step_time, scalar_ok=True, minimum=0.0)
        for j, axis in enumerate(AXES):
            self._check(axis, self.initial[j], 0.0, own)
            self._check(axis, self.final[j], self.step_time[j], own)

    def _eval(self, t):
        return tuple(np.where(t < self.step_time[j], self.initial[j], self.final[j]) for j in range(2))

    @property
    def duration(self) -> float:
        return max(self.step_time)


class Constant(Profile):
    """The same (theta, phi) [rad] at every t."""

    name = 'constant'

    def __init__(self, value, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        self.value = _pair('Constant', 'value', value, scalar_ok=False)
        for j, axis in enumerate(AXES):
            self._check(axis, self.value[j], 0.0, 'Constant')

    def _eval(self, t):
        return np.full_like(t, self.value[0]), np.full_like(t, self.value[1])

    @property
    def duration(self) -> float:
        return math.inf


# ----------------------------------------------------------------------------------- sine
class Sine(Profile):
    """offset + amplitude * sin(2 pi frequency t + phase), per axis.

    amplitude, offset: (theta, phi) [rad], amplitude >= 0; frequency [Hz] >= 0 and phase
    [rad]: one value or a pair. The whole band offset +- amplitude must be in range (with
    frequency 0 the single value offset + amplitude sin(phase) is checked).
    """

    name = 'sine'

    def __init__(self, amplitude, frequency, offset, phase=0.0, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        own = 'Sine'
        self.amplitude = _pair(own, 'amplitude', amplitude, scalar_ok=False, minimum=0.0)
        self.frequency = _pair(own, 'frequency', frequency, scalar_ok=True, minimum=0.0)
        self.offset = _pair(own, 'offset', offset, scalar_ok=False)
        self.phase = _pair(own, 'phase', phase, scalar_ok=True)
        for j, axis in enumerate(AXES):
            a, f, o, ph = self.amplitude[j], self.frequency[j], self.offset[j], self.phase[j]
            if f == 0.0 or a == 0.0:
                self._check(axis, o + a * math.sin(ph), 0.0, own)
                continue
            # First time of the maximum (argument pi/2) and minimum (3 pi/2) for t >= 0.
            t_max = ((math.pi / 2 - ph) % (2 * math.pi)) / (2 * math.pi * f)
            t_min = ((3 * math.pi / 2 - ph) % (2 * math.pi)) / (2 * math.pi * f)
            self._check(axis, o + a, t_max, own)
            self._check(axis, o - a, t_min, own)

    def _eval(self, t):
        return tuple(self.offset[j] + self.amplitude[j]
                     * np.sin(2 * np.pi * self.frequency[j] * t + self.phase[j]) for j in range(2))

    @property
    def duration(self) -> float:
        return math.inf


# ------------------------------------------------------------------------------------ csv
CSV_COLUMNS = ('t_s', 'theta_rad', 'phi_rad')


class CsvWaypoints(Profile):
    """Waypoints from a CSV file with header ``t_s,theta_rad,phi_rad`` (any column order).

    Linear interpolation between waypoints; the first value is held before the first
    time and the last value after the last (``duration`` = last time). Times must be
    >= 0 and strictly increasing. Blank lines and lines starting with '#' are skipped.
    Every problem raises ReferenceError naming the file and the line.
    """

    name = 'csv'

    def __init__(self, path, limits=DEFAULT_LIMITS):
        super().__init__(limits)
        self.path = Path(path)
        where = str(self.path)
        try:
            text = self.path.read_text(encoding='utf-8-sig')  # tolerate a BOM
        except OSError as exc:
            raise ReferenceError(f'{where}: cannot read waypoint file ({exc.strerror or exc})') from None
        except UnicodeDecodeError:
            raise ReferenceError(f'{where}: not a UTF-8 text file') from None
        lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
                 if line.strip() and not line.lstrip().startswith('#')]
        if not lines:
            raise ReferenceError(f'{where}: empty waypoint file (expected header {",".join(CSV_COLUMNS)})')
        rows = list(csv.reader(line for _, line in lines))
        header_line = lines[0][0]
        header = [h.strip() for h in rows[0]]
        missing = [c for c in CSV_COLUMNS if c not in header]
        if missing:
            raise ReferenceError(f'{where}:{header_line}: missing column(s) {", ".join(missing)} '
                                 f'in header {",".join(header)} (expected {",".join(CSV_COLUMNS)})')
        extra = [h for h in header if h not in CSV_COLUMNS]
        dupes = len(header) != len(set(header))
        if extra or dupes:
            raise ReferenceError(f'{where}:{header_line}: header must be exactly the columns '
                                 f'{",".join(CSV_COLUMNS)}; got {",".join(header)}')
        col = [header.index(c) for c in CSV_COLUMNS]
        if len(rows) == 1:
            raise ReferenceError(f'{where}: no waypoints after the header (line {header_line})')
        data = []
        for (lineno, _), row in zip(lines[1:], rows[1:]):
            if len(row) != len(header):
                raise ReferenceError(f'{where}:{lineno}: expected {len(header)} values, got {len(row)}')
            values = []
            for name, j in zip(CSV_COLUMNS, col):
                cell = row[j].strip()
                try:
                    v = float(cell)
                except ValueError:
                    raise ReferenceError(f'{where}:{lineno}: {name} is not a number: {cell!r}') from None
                if not math.isfinite(v):
                    raise ReferenceError(f'{where}:{lineno}: {name} must be finite; got {cell!r}')
                values.append(v)
            t, theta, phi = values
            if t < 0.0:
                raise ReferenceError(f'{where}:{lineno}: t_s must be >= 0; got {t:g}')
            if data and not t > data[-1][0]:
                raise ReferenceError(f'{where}:{lineno}: t_s must increase strictly; '
                                     f'{t:g} follows {data[-1][0]:g}')
            self._check('theta', theta, t, f'{where}:{lineno}')
            self._check('phi', phi, t, f'{where}:{lineno}')
            data.append(values)
        arr = np.array(data, dtype=float)
        arr.setflags(write=False)
        self.waypoints = arr  # (n, 3): t_s, theta_rad, phi_rad

    def _eval(self, t):
        w = self.waypoints
        return np.interp(t, w[:, 0], w[:, 1]), np.interp(t, w[:, 0], w[:, 2])

    @property
    def duration(self) -> float:
        return float(self.waypoints[-1, 0])


# -------------------------------------------------------------------------------- factory
_T = PAPER_TRAPEZOID
PROFILE_DEFAULTS: dict[str, dict] = {
    'trapezoid': {
        'trapezoid_theta_start_rad': _T['start'][0],
        'trapezoid_phi_start_rad': _T['start'][1],
        'trapezoid_theta_plateau_rad': _T['plateau'][0],
        'trapezoid_phi_plateau_rad': _T['plateau'][1],
        'trapezoid_delay_s': _T['delay'],
        'trapezoid_rise_time_s': _T['rise_time'],
        'trapezoid_hold_time_s': _T['hold_time'],
        'trapezoid_fall_time_s': _T['fall_time'],
        'trapezoid_rest_time_s': _T['rest_time'],
        'trapezoid_repeats': _T['repeats'],
    },
    'step': {
        'step_theta_initial_rad': 0.0,
        'step_phi_initial_rad': math.radians(10.0),
        'step_theta_final_rad': math.radians(30.0),
        'step_phi_final_rad': math.radians(50.0),
        'step_time_s': 1.0,
    },
    'sine': {
        'sine_theta_amplitude_rad': math.radians(30.0),
        'sine_phi_amplitude_rad': math.radians(30.0),
        'sine_theta_frequency_hz': 0.2,
        'sine_phi_frequency_hz': 0.2,
        'sine_theta_offset_rad': 0.0,
        'sine_phi_offset_rad': math.radians(45.0),
        'sine_theta_phase_rad': 0.0,
        'sine_phi_phase_rad': 0.0,
    },
    'csv': {
        'csv_file': '',
    },
    'constant': {
        'constant_theta_rad': 0.0,
        'constant_phi_rad': math.radians(45.0),
    },
}
del _T
PROFILE_KINDS = tuple(PROFILE_DEFAULTS)
_PREFIXES = tuple(f'{kind}_' for kind in PROFILE_KINDS)
_ALL_KEYS = {k for keys in PROFILE_DEFAULTS.values() for k in keys}


def resolve_csv_path(value: str, base_dir=None) -> Path:
    """Absolute paths as given; relative ones against ``base_dir`` (default: the current
    directory), falling back to the package's data directory (so 'waypoints_example.csv'
    finds the shipped example)."""
    path = Path(value).expanduser()
    if path.is_absolute():
        return path
    first = Path(base_dir or Path.cwd()) / path
    if not first.exists() and (DATA_DIR / path).exists():
        return DATA_DIR / path
    return first


def make_profile(kind: str, params: Mapping | None = None, *, limits=DEFAULT_LIMITS,
                 base_dir=None) -> Profile:
    """Build a profile from flat ROS-style parameters (see PROFILE_DEFAULTS for keys and units).

    Keys of ``kind`` missing from ``params`` take their defaults; keys of other kinds are
    ignored, as are keys without a profile prefix (the node's own, e.g. publish_rate_hz).
    A key with a profile prefix that is not a known key (a typo) raises ReferenceError.
    """
    params = dict(params or {})
    if kind not in PROFILE_DEFAULTS:
        raise ReferenceError(f'unknown profile kind {kind!r}; expected one of {", ".join(PROFILE_KINDS)}')
    unknown = sorted(k for k in params if k.startswith(_PREFIXES) and k not in _ALL_KEYS)
    if unknown:
        raise ReferenceError(f'unknown reference parameter(s) {", ".join(unknown)}')
    p = {**PROFILE_DEFAULTS[kind], **{k: v for k, v in params.items() if k in PROFILE_DEFAULTS[kind]}}
    for key, value in p.items():
        default = PROFILE_DEFAULTS[kind][key]
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ReferenceError(f'parameter {key} must be a string; got {value!r}')
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ReferenceError(f'parameter {key} must be a number; got {value!r}')

    if kind == 'trapezoid':
        return Trapezoid(
            start=(p['trapezoid_theta_start_rad'], p['trapezoid_phi_start_rad']),
            plateau=(p['trapezoid_theta_plateau_rad'], p['trapezoid_phi_plateau_rad']),
            delay=p['trapezoid_delay_s'], rise_time=p['trapezoid_rise_time_s'],
            hold_time=p['trapezoid_hold_time_s'], fall_time=p['trapezoid_fall_time_s'],
            rest_time=p['trapezoid_rest_time_s'], repeats=p['trapezoid_repeats'], limits=limits)
    if kind == 'step':
        return Step(initial=(p['step_theta_initial_rad'], p['step_phi_initial_rad']),
                    final=(p['step_theta_final_rad'], p['step_phi_final_rad']),
                    step_time=p['step_time_s'], limits=limits)
    if kind == 'sine':
        return Sine(amplitude=(p['sine_theta_amplitude_rad'], p['sine_phi_amplitude_rad']),
                    frequency=(p['sine_theta_frequency_hz'], p['sine_phi_frequency_hz']),
                    offset=(p['sine_theta_offset_rad'], p['sine_phi_offset_rad']),
                    phase=(p['sine_theta_phase_rad'], p['sine_phi_phase_rad']), limits=limits)
    if kind == 'csv':
        if not p['csv_file'].strip():
            raise ReferenceError("profile 'csv' needs the parameter csv_file (a path to a "
                                 f"{','.join(CSV_COLUMNS)} file)")
        return CsvWaypoints(resolve_csv_path(p['csv_file'], base_dir), limits=limits)
    return Constant((p['constant_theta_rad'], p['constant_phi_rad']), limits=limits)


_UNITS = {'_rad': 'angle [rad]', '_s': 'time [s]', '_hz': 'frequency [Hz]',
          'repeats': 'number of repetitions (0 = forever)'}


def reference_params() -> list[Param]:
    """reference_node's parameters: the profile and its shape, the rate, when to start."""
    params = [Param('profile', 'trapezoid', 'reference profile', choices=PROFILE_KINDS)]
    for keys in PROFILE_DEFAULTS.values():
        for key, default in keys.items():
            unit = next((d for suffix, d in _UNITS.items() if key.endswith(suffix)), key)
            if isinstance(default, str):
                params.append(Param(key, default, f'{key}: waypoint file (columns '
                                    f'{", ".join(CSV_COLUMNS)}); relative paths are tried against '
                                    'the working directory, then this package\'s data directory'))
            elif isinstance(default, int):
                params.append(Param(key, default, f'{key}: {unit}', (0, 1000000)))
            elif key.endswith('_rad'):
                # the joint ranges themselves are checked on the whole profile by
                # make_profile; this range only catches gross typos
                params.append(Param(key, float(default), f'{key}: {unit}', (-2 * math.pi, 2 * math.pi)))
            else:
                params.append(Param(key, float(default), f'{key}: {unit}', (0.0, 3600.0)))
    return params + [
        Param('publish_rate_hz', 100.0, 'reference publishing rate [Hz]; controller_node '
              'continues the slope between samples (its reference_extrapolation_s): offline, '
              '100 Hz tracks as 1 kHz does at a tenth of the messages', (1.0, 2000.0),
              read_only=True),
        Param('start', 'on_subscriber', 'when the profile clock starts: on_subscriber (when '
              'the first subscriber appears), immediately, or on_request (the ~/start '
              'service); until then the t = 0 value is published',
              choices=('on_subscriber', 'immediately', 'on_request'), read_only=True),
        Param('geometry_file', '', 'geometry whose joint ranges bound the references; empty = '
              'the shipped one', read_only=True),
    ]


PROFILE_KEYS = tuple(k for keys in PROFILE_DEFAULTS.values() for k in keys) + ('profile',)
