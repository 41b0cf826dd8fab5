"""Hydraulic plant of the elbow prosthesis (paper Section 3, Eq. 6-10). No ROS import.

Two identical double-acting cylinders, each fed by a PWM valve with duty cycle
f in [-1, 1] (f > 0 fills the full-bore chamber, A_sup, and extends the rod;
f < 0 fills the annulus, A_inf, and retracts it; f = 0 closes the valve).
The rods drive the forearm through the parallel mechanism of ``elbow_fk.kinematics``.

Model, per piston i (pressures are gauge pressures, Pa):

* Eq. 8-9: v_i = f_i Q_i / A,  Q_i = k sqrt(p_ext - p_fill,i),  A = A_sup if f_i > 0
  else A_inf. The return chamber is at tank pressure p_tank.
* Eq. 10: p_sup A_sup - p_inf A_inf - c v + F = 0, with F the load force on the rod
  (positive = pushing it out): gravity on forearm + payload and the forearm's inertia,
  mapped from joint torques with the kinematic Jacobian J = d(l1, l2)/d(theta, phi)
  by virtual work, tau = J^T F_rod, so F = J^-T tau.

Joint dynamics. With theta about the forearm's long axis and phi about the elbow axis
(R = Rx(phi) Rz(theta)) the two axes stay orthogonal, so for a forearm symmetric about
its long axis, with its centre of mass and the payload on that axis, the mass matrix is
constant and diagonal, M = diag(I_axial, I_cm + m d^2 + m_p L_p^2), with no Coriolis
terms. Gravity (along -z of the humerus frame, upper arm vertical) gives
tau_g = (0, -g (m d + m_p L_p) sin(phi)): it pulls the forearm towards extension,
i.e. it pushes both rods out (J[:, phi] < 0).

The algebraic loop (flow <-> pressure <-> load) is resolved implicitly, once per substep
h = ``integration_step_s``: the inertia force uses the backward-Euler acceleration
(qdot_new - qdot_prev) / h with qdot_new = J^-1 v_new. The filled-chamber pressure is
then affine in the new velocities, p_fill = p_0 + B v, and Eq. 9 becomes, with
y_i = sqrt(p_ext - p_fill,i) and v_i = s_i (|f_i| k / A_i) y_i,
    y_i^2 + sum_j b_ij y_j = x_i,
two coupled quadratics. Each one is solved in closed form for y_i given y_j; the
remaining scalar equation in y_1 is monotone and is solved by bracketed Newton
(usually one or two iterations from the previous substep's value). This is stable
for any h. An explicit scheme that reuses the previous substep's acceleration is
not: the load-to-velocity loop gain is about m_eff / h * dv/dF, roughly 2-250 here,
so it diverges; see ``HydraulicPlant`` for the numbers.

Consequences, all documented choices:

* f = 0: the valve is closed and the oil incompressible, so the rod holds exactly
  (paper point 3), whatever the load. The stopping impulse is taken by the oil.
* Acceleration is limited by the supply pressure; deceleration (f reduced or reversed)
  is immediate: a rod can never move faster than its valve's flow allows in the
  direction f selects (incompressible oil, the excess kinetic energy goes into the
  metering/check valves).
* Overrunning load (the load pushes the rod the way f drives it, e.g. lowering the
  forearm): the filled chamber cannot fall below tank pressure (no cavitation), so the
  flow is the full k sqrt(p_ext - p_tank) and the return chamber's pressure rises to
  hold the load back (meter-out / counterbalance action). Speed is continuous across
  the resistive/overrunning boundary.
* Overload (the filled chamber would need p >= p_ext): the rod stalls and holds
  (a check valve in the supply line stops back-flow); it never back-drives.
* Stroke end stops: a rod never goes past [stroke_min_m, stroke_max_m]; its velocity
  into the stop is zeroed (flag ``at_end_stop``).
* Hinge end stops: the joints stop at the geometry's workspace limits widened by
  ``hinge_stop_margin_rad``. They are needed because the stroke box alone lets the
  mechanism reach singular poses (det J changes sign inside it); they keep the pose
  where ``forward_kinematics`` (0.5 deg tolerance) and the network are valid.
  At a stop, the rods that drive the joint into it are slowed just enough (the stop's
  reaction loads them), the others keep their speed: the forearm slides along the stop
  when the duties allow it; a rod is never sped up or reversed by a stop, and a rod
  whose valve is closed never moves. The stops act on the tracked pose: the exact pose
  can lead it by a few 1e-4 rad within a block (0.02 deg, far inside the FK's 0.5 deg)
  and is brought back onto the stop.
* Kinematics per block of at most 1 ms of simulated time (10 substeps): the pose is
  tracked by integrating qdot = J^-1 v over the block and corrected at its start by one
  Newton step on the exact inverse kinematics (``kinematics.ScalarKinematics``), so the
  tracked pose is exact to ~1e-10 rad at block starts and within a few 1e-4 rad inside
  a block; ``pose`` always returns the exact FK. The Jacobian (hence J^-1 and the mass
  matrix in rod coordinates) is re-evaluated with the same exact Jacobian when the pose
  has moved 1e-3 rad since the last evaluation, and at every block near a hinge stop;
  the gravity load at every block. Holding (f = 0) costs no kinematics at all.

Pressures reported (``pressures``, per piston (p_sup, p_inf)) come from Eq. 10 at the
last substep: the chamber that has to push carries the load, the other is at tank
(so a holding or stalled rod may show more than p_ext: the closed valve holds it).
A rod slowed by an end stop with its valve open shows its filled chamber at
p_ext - (A v / (|f| k))^2 (Eq. 9 inverted; p_ext when blocked).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from elbow_fk.kinematics import Geometry, ScalarKinematics, inverse_kinematics, jacobian
from elbow_common.parameter_files import load_ros_parameters
from elbow_common.params import ConfigError, Param, overlay
from elbow_common.params import defaults as params_defaults

# Every physical parameter with its shipped value and why (the paper gives none: each is
# sized for a prosthesis-scale cylinder), and its admissible range [SI]: wide enough for any
# prosthesis-sized cylinder, narrow enough to catch a unit slip (mm for m, bar for Pa).
# plant_sim_node declares exactly these (``ros2 param describe`` shows the reasons); only
# the payload may change while running (picking up an object is safe).
MODEL_PARAMS = [
    # --- hydraulics (Eq. 8-10) ---
    Param('supply_pressure_pa', 7.0e6, 'p_ext [Pa, gauge]: micro gear pump + small accumulator, '
          '5-10 MPa class; holds ~4 kg at the hand at the worst pose', (1.0e5, 5.0e7), read_only=True),
    Param('tank_pressure_pa', 1.0e5, '[Pa, gauge] bladder reservoir preloaded to ~1 bar so the '
          'return line never cavitates or draws air', (0.0, 1.0e6), read_only=True),
    Param('bore_diameter_m', 0.010, '[m] 10 mm bore: A_sup = 78.5 mm^2, 550 N push at p_ext, '
          'fits inside a forearm shell', (0.002, 0.05), read_only=True),
    Param('rod_diameter_m', 0.005, '[m] 5 mm rod (buckling-safe over 80 mm): A_inf = 58.9 mm^2, '
          'area ratio 1.33', (0.001, 0.04), read_only=True),
    Param('valve_flow_coefficient', 1.8e-9, 'k [m^3 s^-1 Pa^-0.5]: 0.29 L/min at 7 MPa drop -> '
          'no-load 60 mm/s out, 79 mm/s in (80 mm/s at most: full flow, a load pulling the rod in); '
          '90 deg flexion in ~0.7 s', (1.0e-12, 1.0e-6),
          read_only=True),
    Param('viscous_friction_ns_per_m', 150.0, 'c [N s/m]: O-ring rod + piston seals, ~10 N at '
          '70 mm/s (about 2% of the stall force)', (0.0, 1.0e5), read_only=True),
    # --- forearm, payload, gravity (load force F of Eq. 10 via F = J^-T tau) ---
    Param('forearm_mass_kg', 1.2, '[kg] forearm + hand + valves of a powered prosthesis (about a '
          "human forearm's 1.5 kg, lighter)", (0.1, 10.0), read_only=True),
    Param('forearm_com_distance_m', 0.15, '[m] centre of mass half way along a 0.30 m forearm, '
          'on its long axis', (0.0, 0.5), read_only=True),
    Param('forearm_inertia_transverse_kgm2', 0.009, '[kg m^2] about the centre of mass, flexion '
          'direction: slender rod m L^2 / 12 = 1.2 * 0.30^2 / 12', (0.0, 1.0), read_only=True),
    Param('forearm_inertia_axial_kgm2', 0.0008, '[kg m^2] about the long axis (pronation): '
          'cylinder m r^2 / 2 with r = 0.036 m', (1.0e-6, 1.0), read_only=True),
    Param('payload_mass_kg', 0.5, '[kg] an everyday object held in the hand (full water bottle); '
          'settable while running', (0.0, 10.0)),
    Param('payload_distance_m', 0.32, '[m] grip centre: 0.30 m forearm + palm, from the elbow '
          'axis; settable while running', (0.0, 0.6)),
    Param('gravity_m_s2', 9.81, '[m/s^2] standard gravity, along -z of the humerus frame (upper '
          'arm hanging vertical)', (0.0, 20.0), read_only=True),
    # --- end stops ---
    Param('stroke_min_m', [-0.007, -0.007], '[m] per piston: 1.2 mm below the workspace IK '
          'minimum (-5.84 mm), a mechanical margin', read_only=True),
    Param('stroke_max_m', [0.071, 0.071], '[m] per piston: 1.0 mm beyond the workspace IK '
          'maximum (69.97 mm)', read_only=True),
    Param('hinge_stop_margin_rad', 0.0035, '[rad] hinge stops 0.2 deg outside +-70 / 0..90 deg: '
          "room for overshoot, inside the FK's 0.5 deg tolerance", (0.0, 0.0087), read_only=True),
    # --- position sensors (one per rod) ---
    Param('sensor_noise_std_m', 5.0e-6, '[m] 5 um rms: linear potentiometer/magnetostrictive '
          'sensor with a filtered 16-bit ADC', (0.0, 1.0e-3), read_only=True),
    Param('sensor_resolution_m', 2.0e-6, '[m] 2 um quantum: ~15 effective bits over the 78 mm '
          'stroke; 0 = no quantisation', (0.0, 1.0e-3), read_only=True),
    # --- simulation ---
    Param('integration_step_s', 2.0e-4, '[s] 0.2 ms fixed substep: 5 per 1 ms control period, '
          'well below the ~2 ms acceleration time; on the paper\'s trapezoids the true pose '
          'stays within 0.005 deg of 0.1 ms substeps, at 3/4 of the CPU (docs/performance.md)',
          (1.0e-6, 1.0e-3), read_only=True),
    Param('initial_theta_rad', 0.0, '[rad] rest pose: neutral pronation', (-1.23, 1.23),
          read_only=True),
    Param('initial_phi_rad', 0.0, '[rad] rest pose: forearm hanging straight (full extension)',
          (-0.01, 1.58), read_only=True),
]

# Validation kinds for the fields below.
_POSITIVE, _NONNEG, _FINITE, _PAIR = 'positive', 'non-negative', 'finite', 'pair'
_MAX_HINGE_MARGIN = math.radians(0.5)  # forward_kinematics' default workspace tolerance
_NOISE_BLOCK = 512  # sensor-noise pairs drawn at once (HydraulicPlant.measure)
_REFRESH_PERIOD_S = 1e-3  # block length: pose correction and loads at least every 1 ms
_JACOBIAN_REFRESH_RAD = 1e-3  # re-evaluate J once the pose has moved this far (0.06 deg)
_HINGE_PULL_S = 1e-3  # a pose found past a hinge stop is brought back onto it over ~1 ms


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the plant, SI units. Field names are the ROS parameter names."""

    supply_pressure_pa: float  # p_ext, Eq. 9 (gauge)
    tank_pressure_pa: float  # return-line / reservoir pressure (gauge)
    bore_diameter_m: float  # -> A_sup, full-bore area (Eq. 8)
    rod_diameter_m: float  # -> A_inf = A_sup - rod area, annulus (Eq. 8)
    valve_flow_coefficient: float  # k of Eq. 9, Q = k sqrt(dp) [m^3 s^-1 Pa^-1/2]
    viscous_friction_ns_per_m: float  # c of Eq. 10 [N s/m]
    forearm_mass_kg: float
    forearm_com_distance_m: float  # centre of mass from the elbow axis, on the forearm axis
    forearm_inertia_transverse_kgm2: float  # about the CoM, axis parallel to the elbow axis
    forearm_inertia_axial_kgm2: float  # about the forearm's long axis (pronation)
    payload_mass_kg: float  # point mass held in the hand
    payload_distance_m: float  # lever arm of the payload from the elbow axis
    gravity_m_s2: float  # along -z of the humerus frame (upper arm vertical)
    stroke_min_m: tuple[float, float]  # per piston
    stroke_max_m: tuple[float, float]  # per piston
    hinge_stop_margin_rad: float  # hinge stops = workspace limits widened by this
    sensor_noise_std_m: float
    sensor_resolution_m: float  # quantisation step; 0 = none
    integration_step_s: float  # fixed internal substep
    initial_theta_rad: float
    initial_phi_rad: float

    def __post_init__(self):
        for f in fields(self):
            kind = _KINDS[f.name]
            value = getattr(self, f.name)
            if kind == _PAIR:
                object.__setattr__(self, f.name, _pair(f.name, value))
                continue
            value = _number(f.name, value)
            if kind == _POSITIVE and not value > 0.0:
                raise ValueError(f'{f.name} must be > 0; got {value!r}')
            if kind == _NONNEG and not value >= 0.0:
                raise ValueError(f'{f.name} must be >= 0; got {value!r}')
            object.__setattr__(self, f.name, value)
        if not self.supply_pressure_pa > self.tank_pressure_pa:
            raise ValueError(f'supply_pressure_pa ({self.supply_pressure_pa!r}) must be greater '
                             f'than tank_pressure_pa ({self.tank_pressure_pa!r})')
        if not self.rod_diameter_m < self.bore_diameter_m:
            raise ValueError(f'rod_diameter_m ({self.rod_diameter_m!r}) must be smaller than '
                             f'bore_diameter_m ({self.bore_diameter_m!r}): no annulus left')
        for i in range(2):
            if not self.stroke_min_m[i] < self.stroke_max_m[i]:
                raise ValueError(f'stroke_min_m[{i}] ({self.stroke_min_m[i]!r}) must be smaller '
                                 f'than stroke_max_m[{i}] ({self.stroke_max_m[i]!r})')
        if not self.hinge_stop_margin_rad < _MAX_HINGE_MARGIN:
            raise ValueError(f'hinge_stop_margin_rad must be < {_MAX_HINGE_MARGIN:.6f} rad '
                             f'(0.5 deg, the forward kinematics workspace tolerance); '
                             f'got {self.hinge_stop_margin_rad!r}')
        if not self.integration_step_s <= _REFRESH_PERIOD_S:
            raise ValueError(f'integration_step_s must be <= {_REFRESH_PERIOD_S} s (well below the '
                             f'1 ms control period); got {self.integration_step_s!r}')

    # -- construction ---------------------------------------------------------------
    @classmethod
    def defaults(cls) -> PlantParams:
        """The shipped plant (``MODEL_PARAMS``)."""
        return cls(**params_defaults(MODEL_PARAMS))

    @classmethod
    def from_ros_params(cls, mapping: Mapping[str, Any], ignore=(), where: str = 'parameters') -> PlantParams:
        """The shipped plant with the model keys of ``mapping`` (a ``ros__parameters``
        mapping) on top; keys in ``ignore`` belong to someone else (the node); any other key
        is an error naming ``where`` (most likely a typo)."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f'ros__parameters must be a mapping; got {type(mapping).__name__}')
        mine = {k: v for k, v in mapping.items() if k not in set(ignore)}
        try:
            return cls(**overlay(MODEL_PARAMS, mine, where))
        except ConfigError as exc:
            raise ValueError(str(exc)) from None

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = 'plant_sim_node', ignore=()) -> PlantParams:
        """The shipped plant with the section for ``node_name`` of a ROS parameters file on top."""
        return cls.from_ros_params(load_ros_parameters(path, node_name), ignore, str(path))

    def to_ros_params(self) -> dict[str, Any]:
        """The ``ros__parameters`` mapping (floats, lists); inverse of ``from_ros_params``."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    def replace(self, **changes) -> PlantParams:
        """Copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- derived quantities ---------------------------------------------------------
    @property
    def area_sup(self) -> float:
        """Full-bore area A_sup [m^2] (filled when f > 0)."""
        return math.pi / 4.0 * self.bore_diameter_m ** 2

    @property
    def area_inf(self) -> float:
        """Annulus area A_inf [m^2] (filled when f < 0)."""
        return math.pi / 4.0 * (self.bore_diameter_m ** 2 - self.rod_diameter_m ** 2)

    def no_load_speeds(self) -> tuple[float, float]:
        """Steady full-duty speeds [m/s] with no external load: (extending, retracting).

        Solves v = k sqrt(p_ext - p_fill(v)) / A with p_fill = (tank force on the return
        side + c v) / A (Eq. 8-10 with F = 0), in closed form.
        """
        a_s, a_i, p_t = self.area_sup, self.area_inf, self.tank_pressure_pa
        out = []
        for area, p0 in ((a_s, p_t * a_i / a_s), (a_i, p_t * a_s / a_i)):
            beta = self.valve_flow_coefficient / area
            b = self.viscous_friction_ns_per_m / area * beta  # in y = sqrt(margin) units
            x = self.supply_pressure_pa - p0
            y = 2.0 * x / (b + math.sqrt(b * b + 4.0 * x))
            out.append(beta * y)
        return out[0], out[1]


_KINDS = {
    'supply_pressure_pa': _POSITIVE, 'tank_pressure_pa': _NONNEG,
    'bore_diameter_m': _POSITIVE, 'rod_diameter_m': _POSITIVE,
    'valve_flow_coefficient': _POSITIVE, 'viscous_friction_ns_per_m': _NONNEG,
    'forearm_mass_kg': _POSITIVE, 'forearm_com_distance_m': _NONNEG,
    'forearm_inertia_transverse_kgm2': _NONNEG, 'forearm_inertia_axial_kgm2': _POSITIVE,
    'payload_mass_kg': _NONNEG, 'payload_distance_m': _NONNEG, 'gravity_m_s2': _NONNEG,
    'stroke_min_m': _PAIR, 'stroke_max_m': _PAIR, 'hinge_stop_margin_rad': _NONNEG,
    'sensor_noise_std_m': _NONNEG, 'sensor_resolution_m': _NONNEG,
    'integration_step_s': _POSITIVE, 'initial_theta_rad': _FINITE, 'initial_phi_rad': _FINITE,
}
assert set(_KINDS) == {f.name for f in fields(PlantParams)}


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        hint = ''
        if isinstance(value, str):
            hint = (' (a string: YAML 1.1 reads 1e-4 or 7.0e6 as text; write 1.0e-4, 7.0e+6)')
        raise ValueError(f'{name} must be a number; got {value!r}{hint}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite; got {value!r}')
    return value


def _pair(name: str, value) -> tuple[float, float]:
    """One value for both pistons, or one per piston."""
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, (str, bytes)):
        if len(value) != 2:
            raise ValueError(f'{name} must be a number or a list of two numbers '
                             f'(piston 1, piston 2); '
                             f'got {list(value)!r}')
        return (_number(f'{name}[0]', value[0]), _number(f'{name}[1]', value[1]))
    v = _number(name, value)
    return (v, v)


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the plant (SI). Index 0 is piston 1 / theta, index 1 piston 2 / phi."""

    time_s: float
    lengths: np.ndarray  # (2,) l1, l2 [m]
    velocities: np.ndarray  # (2,) dl/dt [m/s]
    pose: np.ndarray  # (2,) theta, phi [rad], exact FK of ``lengths``
    joint_velocity: np.ndarray  # (2,) dtheta/dt, dphi/dt [rad/s]
    pressures: np.ndarray  # (2, 2) per piston (p_sup, p_inf) [Pa, gauge]
    at_end_stop: np.ndarray  # (2,) bool: rod at a stroke limit
    at_joint_limit: np.ndarray  # (2,) bool: theta / phi at a hinge stop
    stalled: np.ndarray  # (2,) bool: valve open but the load exceeds what p_ext can move


def _root(x: float, b: float, ymax: float) -> tuple[float, float]:
    """Root y in [0, ymax] of y^2 + b y = x (b > 0), and dy/dx (0 where clipped)."""
    if x <= 0.0:
        return 0.0, 0.0
    s = math.sqrt(b * b + 4.0 * x)
    y = 2.0 * x / (b + s)  # = (-b + s) / 2 without cancellation
    if y >= ymax:
        return ymax, 0.0
    return y, 1.0 / s


class HydraulicPlant:
    """Two valve-controlled cylinders driving the elbow mechanism (see module docstring).

    ``step(duty, dt)`` advances the simulation; ``measure(rng)`` samples the position
    sensors. Internal state is kept in Python floats: at two pistons numpy's per-call
    overhead would dominate (a 1 ms step costs a few tens of microseconds).

    Why not an explicit inertia term (previous substep's acceleration)? With the shipped
    numbers the forearm's mass matrix seen at the rods, J^-T M J^-1, has eigenvalues of
    about 2-240 kg over the workspace, and dv/dF ~ v / (2 A (p_ext - p_fill)) ~ 1e-4 m/s/N,
    so the delayed loop v_n = V(F(v_{n-1} - v_{n-2})) has gain m_eff / h * dv/dF ~ 2-250
    at h = 0.1 ms (growing as h shrinks): it oscillates between 0 and many times the
    valve-limited speed. The implicit solve has no such limit.
    """

    def __init__(self, params: PlantParams, geometry: Geometry | None = None):
        if not isinstance(params, PlantParams):
            raise TypeError(f'params must be PlantParams; got {type(params).__name__}')
        self.params = params
        self.geometry = geometry if geometry is not None else Geometry.from_yaml()
        self._kinematics = ScalarKinematics(self.geometry)  # plain floats for the 1 ms blocks
        p = params
        self._h = p.integration_step_s
        self._noise, self._noise_rng, self._noise_next = [], None, 0
        self._substeps_per_block = max(1, int(round(_REFRESH_PERIOD_S / self._h)))
        self._a_sup, self._a_inf = p.area_sup, p.area_inf
        self._p_ext, self._p_t = p.supply_pressure_pa, p.tank_pressure_pa
        self._n0 = p.tank_pressure_pa * (self._a_sup - self._a_inf)  # rod force, both at tank
        self._ymax = math.sqrt(p.supply_pressure_pa - p.tank_pressure_pa)
        self._k, self._c = p.valve_flow_coefficient, p.viscous_friction_ns_per_m
        self._set_mass_properties(p)
        (self._lmin1, self._lmin2), (self._lmax1, self._lmax2) = p.stroke_min_m, p.stroke_max_m
        g = self.geometry
        margin = p.hinge_stop_margin_rad
        self._tmin, self._tmax = g.theta_limits[0] - margin, g.theta_limits[1] + margin
        self._pmin, self._pmax = g.phi_limits[0] - margin, g.phi_limits[1] + margin
        self.reset((p.initial_theta_rad, p.initial_phi_rad))

    def _set_mass_properties(self, p: PlantParams) -> None:
        m, d = p.forearm_mass_kg, p.forearm_com_distance_m
        mp, lp = p.payload_mass_kg, p.payload_distance_m
        self._m_axial = p.forearm_inertia_axial_kgm2
        self._m_flex = p.forearm_inertia_transverse_kgm2 + m * d * d + mp * lp * lp
        self._weight_moment = p.gravity_m_s2 * (m * d + mp * lp)  # [N m] at phi = 90 deg

    def set_payload(self, mass_kg: float, distance_m: float | None = None) -> None:
        """Change the payload in the hand (picking up / putting down) keeping the state."""
        changes = {'payload_mass_kg': mass_kg}
        if distance_m is not None:
            changes['payload_distance_m'] = distance_m
        self.params = self.params.replace(**changes)  # validated
        self._set_mass_properties(self.params)
        self._refresh(force_jacobian=True)  # the rod-space mass matrix and the gravity load

    # -- state management -----------------------------------------------------------
    def reset(self, pose=None) -> None:
        """Put the plant at rest at ``pose`` (theta, phi) [rad]; default: the initial pose.

        A pose up to 1e-3 rad past a hinge stop (e.g. this plant's own ``pose`` at a stop)
        is put on the stop; further out is a ValueError.
        """
        if pose is None:
            pose = (self.params.initial_theta_rad, self.params.initial_phi_rad)
        theta, phi = (float(v) for v in pose)
        if not (math.isfinite(theta) and math.isfinite(phi)):
            raise ValueError(f'pose must be finite; got ({theta!r}, {phi!r})')
        tol = 1e-3
        if (self._tmin - tol <= theta <= self._tmax + tol
                and self._pmin - tol <= phi <= self._pmax + tol):
            theta = min(max(theta, self._tmin), self._tmax)
            phi = min(max(phi, self._pmin), self._pmax)
        if not (self._tmin <= theta <= self._tmax and self._pmin <= phi <= self._pmax):
            raise ValueError(
                f'pose (theta={math.degrees(theta):.3f} deg, phi={math.degrees(phi):.3f} deg) is '
                f'outside the hinge range theta [{math.degrees(self._tmin):.2f}, '
                f'{math.degrees(self._tmax):.2f}] deg, phi [{math.degrees(self._pmin):.2f}, '
                f'{math.degrees(self._pmax):.2f}] deg (initial_theta_rad / initial_phi_rad)')
        l1, l2 = inverse_kinematics(self.geometry, theta, phi).tolist()
        for i, (li, lo, hi) in enumerate(((l1, self._lmin1, self._lmax1),
                                          (l2, self._lmin2, self._lmax2))):
            if not lo <= li <= hi:
                raise ValueError(f'pose needs piston {i + 1} at {li * 1e3:.3f} mm, outside its '
                                 f'stroke [{lo * 1e3:.3f}, {hi * 1e3:.3f}] mm (stroke_min_m / '
                                 f'stroke_max_m vs initial pose)')
        det = np.linalg.det(jacobian(self.geometry, theta, phi))
        if not abs(det) > 1e-12:
            raise ValueError(f'the mechanism is singular at pose ({theta!r}, {phi!r})')
        self._l1, self._l2 = l1, l2
        self._q_t, self._q_p = theta, phi
        self._v1 = self._v2 = 0.0
        self._qd_t = self._qd_p = 0.0
        self._qd_t_prev = self._qd_p_prev = 0.0  # joint velocity before the last substep
        self._y1 = self._y2 = 0.0  # warm starts of the flow solve
        self._time = 0.0
        self._debt = 0.0  # simulated time requested but not yet integrated (< one substep)
        self._duty = (0.0, 0.0)
        self._stalled = (False, False)
        self._stop_limited = (False, False)
        self._moved = False
        self._jac_pose = (theta, phi)
        self._pose_cache = None
        self._refresh(force_jacobian=True)

    def _refresh(self, force_jacobian: bool = False, valves_open: bool = False) -> None:
        """Start of a block: correct the tracked pose, update the rod-space dynamics.

        The pose integrated over the last block is corrected by one Newton step on the
        exact IK (plain floats: ``ScalarKinematics``); the Jacobian (and with it J^-1, the mass
        matrix in rod coordinates) is re-evaluated when the pose has moved more than
        ``_JACOBIAN_REFRESH_RAD`` since it was last evaluated, and at every block near a
        hinge stop (where the projection onto the stop needs the exact tangent); the
        gravity load always.
        """
        kin = self._kinematics
        if self._moved:  # one Newton step of the exact IK, in plain floats
            f1, f2, a, b, c, d = kin.lengths_and_jacobian(self._q_t, self._q_p)
            r1, r2, det = f1 - self._l1, f2 - self._l2, a * d - b * c
            try:
                self._q_t, self._q_p = (self._q_t - (d * r1 - b * r2) / det,
                                        self._q_p - (a * r2 - c * r1) / det)
            except ZeroDivisionError:
                self._q_t = self._q_p = math.nan
            if not (math.isfinite(self._q_t) and math.isfinite(self._q_p)):
                raise FloatingPointError('pose tracking failed: singular mechanism')
            self._moved = False
            self._pose_cache = None
        q_t, q_p, tol = self._q_t, self._q_p, _JACOBIAN_REFRESH_RAD
        near_stop = (q_t > self._tmax - tol or q_t < self._tmin + tol
                     or q_p > self._pmax - tol or q_p < self._pmin + tol)
        if (force_jacobian or (near_stop and valves_open)
                or abs(q_t - self._jac_pose[0]) > tol or abs(q_p - self._jac_pose[1]) > tol):
            _, _, j11, j12, j21, j22 = kin.lengths_and_jacobian(self._q_t, self._q_p)
            det = j11 * j22 - j12 * j21
            if not (math.isfinite(det) and abs(det) > 1e-12):
                raise FloatingPointError(
                    f'singular mechanism at pose ({self._q_t!r}, {self._q_p!r})')
            inv = 1.0 / det
            a11, a12, a21, a22 = j22 * inv, -j12 * inv, -j21 * inv, j11 * inv  # J^-1
            self._Jinv = (a11, a12, a21, a22)
            self._jac_pose = (self._q_t, self._q_p)
            h, ma, mf, c = self._h, self._m_axial, self._m_flex, self._c
            # P = J^-T M / h (acts on the previous joint velocity); S = c I + J^-T M J^-1 / h.
            p11, p12 = a11 * ma / h, a21 * mf / h
            p21, p22 = a12 * ma / h, a22 * mf / h
            self._P = (p11, p12, p21, p22)
            self._S = (c + p11 * a11 + p12 * a21, p11 * a12 + p12 * a22,
                       p21 * a11 + p22 * a21, c + p21 * a12 + p22 * a22)
        # Gravity load on the rods, F_g = J^-T tau_g with tau_g = (0, -W sin(phi)).
        _, _, a21, a22 = self._Jinv
        tau_phi = -self._weight_moment * math.sin(self._q_p)
        self._G = (a21 * tau_phi, a22 * tau_phi)

    # -- simulation -------------------------------------------------------------------
    def step(self, duty, dt: float) -> None:
        """Advance by ``dt`` seconds with valve duty cycles ``duty = (f1, f2)``, each in [-1, 1].

        Integrates with fixed substeps of ``integration_step_s``; a remainder shorter than
        one substep is carried over to the next call, so the simulated time is exact over
        many calls. Raises ValueError for non-finite or out-of-range duty or dt.
        """
        try:
            n = len(duty)
            f1, f2 = float(duty[0]), float(duty[1])
        except (TypeError, ValueError, IndexError):
            raise ValueError(f'duty must be two numbers (f1, f2); got {duty!r}') from None
        if n != 2:
            raise ValueError(f'duty must be two numbers (f1, f2); got {n} values')
        if not (-1.0 <= f1 <= 1.0 and -1.0 <= f2 <= 1.0):  # also rejects NaN
            raise ValueError(f'duty cycles must be finite and in [-1, 1]; got ({f1!r}, {f2!r})')
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f'dt must be a number of seconds; got {dt!r}') from None
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and >= 0; got {dt!r}')
        self._duty = (f1, f2)
        h = self._h
        total = self._debt + dt
        n_sub = int(total / h + 1e-9)
        self._debt = max(0.0, total - n_sub * h)
        per_block = self._substeps_per_block
        while n_sub > 0:
            n_block = per_block if n_sub > per_block else n_sub
            self._run_block(f1, f2, n_block)
            n_sub -= n_block

    def _run_block(self, f1: float, f2: float, n: int) -> None:
        self._refresh(valves_open=f1 != 0.0 or f2 != 0.0)
        h = self._h
        if f1 == 0.0 and f2 == 0.0:  # both valves closed: the rods hold exactly
            self._qd_t_prev, self._qd_p_prev = (self._qd_t, self._qd_p) if n == 1 else (0.0, 0.0)
            self._v1 = self._v2 = self._qd_t = self._qd_p = 0.0
            self._y1 = self._y2 = 0.0
            self._stalled = self._stop_limited = (False, False)
            self._time += n * h
            return
        k, p_range = self._k, self._ymax * self._ymax
        s1 = -1.0 if f1 < 0.0 else 1.0  # f = 0 -> +1: v = s beta y stays +0.0
        s2 = -1.0 if f2 < 0.0 else 1.0
        a1 = self._a_sup if f1 > 0.0 else self._a_inf
        a2 = self._a_sup if f2 > 0.0 else self._a_inf
        beta1, beta2 = abs(f1) * k / a1, abs(f2) * k / a2  # v_i = s_i beta_i y_i
        S11, S12, S21, S22 = self._S
        P11, P12, P21, P22 = self._P
        G1, G2 = self._G
        a11, a12, a21, a22 = self._Jinv
        n0 = self._n0
        # Eq. 9 margin x_i = p_ext - p_fill,i = xc_i + s_i (P qd_prev)_i / A_i - sum_j b_ij y_j
        xc1 = p_range + s1 * (G1 + n0) / a1
        xc2 = p_range + s2 * (G2 + n0) / a2
        c1, c2 = s1 / a1, s2 / a2
        b11, b12 = S11 * beta1 / a1, s1 * s2 * S12 * beta2 / a1
        b21, b22 = s1 * s2 * S21 * beta1 / a2, S22 * beta2 / a2
        ym = self._ymax
        active1, active2 = f1 != 0.0, f2 != 0.0
        tol = 1e-5 * ym  # Newton step size at which _solve_pair stops (error ~1e-10 ym)
        lmin1, lmax1, lmin2, lmax2 = self._lmin1, self._lmax1, self._lmin2, self._lmax2
        tmin, tmax, pmin, pmax = self._tmin, self._tmax, self._pmin, self._pmax
        pull = 1.0 / _HINGE_PULL_S
        l1, l2, q_t, q_p = self._l1, self._l2, self._q_t, self._q_p
        qd_t, qd_p = self._qd_t, self._qd_p
        y1, y2 = self._y1, self._y2
        qd_t_prev = qd_p_prev = 0.0
        stop1 = stop2 = False
        for _ in range(n):
            qd_t_prev, qd_p_prev = qd_t, qd_p
            x1 = xc1 + c1 * (P11 * qd_t + P12 * qd_p)
            x2 = xc2 + c2 * (P21 * qd_t + P22 * qd_p)
            if active1 and active2:
                y1, y2 = _solve_pair(x1, x2, b11, b12, b21, b22, ym, y1, tol)
            elif active1:
                y1, y2 = _root(x1, b11, ym)[0], 0.0
            else:
                y1, y2 = 0.0, _root(x2, b22, ym)[0]
            v1, v2 = s1 * beta1 * y1, s2 * beta2 * y2
            # Stroke end stops: no velocity into a stop.
            stop1 = (v1 > 0.0 and l1 >= lmax1) or (v1 < 0.0 and l1 <= lmin1)
            stop2 = (v2 > 0.0 and l2 >= lmax2) or (v2 < 0.0 and l2 <= lmin2)
            if stop1:
                v1 = 0.0
            if stop2:
                v2 = 0.0
            qd_t = a11 * v1 + a12 * v2
            qd_p = a21 * v1 + a22 * v2
            # Hinge stops: at (or, after the pose correction, just past) a stop, the joint
            # may move at most back onto it within _HINGE_PULL_S (0 when exactly on it).
            if ((q_t >= tmax and qd_t > (tmax - q_t) * pull)
                    or (q_t <= tmin and qd_t < (tmin - q_t) * pull)
                    or (q_p >= pmax and qd_p > (pmax - q_p) * pull)
                    or (q_p <= pmin and qd_p < (pmin - q_p) * pull)):
                v1n, v2n = self._hinge_project(v1, v2, q_t, q_p)
                stop1, stop2 = stop1 or v1n != v1, stop2 or v2n != v2
                v1, v2 = v1n, v2n
                qd_t = a11 * v1 + a12 * v2
                qd_p = a21 * v1 + a22 * v2
            # Integrate, stopping exactly on a limit reached within the substep.
            n1, n2 = l1 + v1 * h, l2 + v2 * h
            nt, np_ = q_t + qd_t * h, q_p + qd_p * h
            if (n1 > lmax1 or n1 < lmin1 or n2 > lmax2 or n2 < lmin2
                    or nt > tmax or nt < tmin or np_ > pmax or np_ < pmin):
                frac = 1.0
                for pos, vel, lo, hi in ((l1, v1, lmin1, lmax1), (l2, v2, lmin2, lmax2),
                                         (q_t, qd_t, tmin, tmax), (q_p, qd_p, pmin, pmax)):
                    dx = vel * h
                    if dx > 0.0 and pos + dx > hi:
                        frac = min(frac, max(0.0, (hi - pos) / dx))
                    elif dx < 0.0 and pos + dx < lo:
                        frac = min(frac, max(0.0, (lo - pos) / dx))
                n1, n2 = l1 + frac * v1 * h, l2 + frac * v2 * h
                nt, np_ = q_t + frac * qd_t * h, q_p + frac * qd_p * h
                n1 = lmin1 if n1 < lmin1 else lmax1 if n1 > lmax1 else n1
                n2 = lmin2 if n2 < lmin2 else lmax2 if n2 > lmax2 else n2
            l1, l2, q_t, q_p = n1, n2, nt, np_
        if l1 != self._l1 or l2 != self._l2:
            self._moved = True
            self._pose_cache = None
        self._l1, self._l2, self._q_t, self._q_p = l1, l2, q_t, q_p
        self._v1, self._v2 = v1, v2
        self._qd_t, self._qd_p = qd_t, qd_p
        self._qd_t_prev, self._qd_p_prev = qd_t_prev, qd_p_prev
        self._y1, self._y2 = y1, y2
        self._stalled = (active1 and y1 == 0.0, active2 and y2 == 0.0)
        self._stop_limited = (stop1, stop2)
        self._time += n * h

    def _hinge_project(self, v1, v2, q_t, q_p):
        """Rod velocities that respect the active hinge stops (rare path).

        A joint k at or past its stop may move outwards at most at (limit - q_k) /
        _HINGE_PULL_S: not at all when exactly on it, slowly back onto it once past it
        (straight substeps in rod space leave a curved stop by O(h^2); the pose correction
        reveals it at the next block). The stop's reaction loads the rods that drive the
        joint into it: those are slowed by a common factor d in [0, 1], just enough; the
        others keep their valve-limited speed. So the forearm slides along the stop when the
        duties allow it, a rod is never sped up or reversed, and a rod with zero velocity
        (closed valve, stalled, on its stroke stop) never moves. At a corner the two stops
        are applied in turn; if that does not settle, both rods stop.
        """
        a11, a12, a21, a22 = self._Jinv
        pull = 1.0 / _HINGE_PULL_S
        stops = []
        if q_t >= self._tmax:
            stops.append((a11, a12, 1.0, (self._tmax - q_t) * pull))
        elif q_t <= self._tmin:
            stops.append((a11, a12, -1.0, (self._tmin - q_t) * pull))
        if q_p >= self._pmax:
            stops.append((a21, a22, 1.0, (self._pmax - q_p) * pull))
        elif q_p <= self._pmin:
            stops.append((a21, a22, -1.0, (self._pmin - q_p) * pull))
        for _ in range(3):
            settled = True
            for c1, c2, sigma, target in stops:
                # outward contributions of each rod to sigma * qdot_k, and the bound
                u1, u2, bound = sigma * c1 * v1, sigma * c2 * v2, sigma * target
                push = (u1 if u1 > 0.0 else 0.0) + (u2 if u2 > 0.0 else 0.0)
                if push <= 0.0 or u1 + u2 <= bound + 1e-15:
                    continue  # nothing drives it out (it may return slower than pulled)
                settled = False
                rest = (u1 if u1 <= 0.0 else 0.0) + (u2 if u2 <= 0.0 else 0.0)
                d = (bound - rest) / push
                d = 0.0 if d < 0.0 else 1.0 if d > 1.0 else d
                if u1 > 0.0:
                    v1 = v1 * d if d > 0.0 else 0.0
                if u2 > 0.0:
                    v2 = v2 * d if d > 0.0 else 0.0
            if settled:
                return v1, v2
        return 0.0, 0.0

    # -- sensors ----------------------------------------------------------------------
    def measure(self, rng: np.random.Generator) -> np.ndarray:
        """Position-sensor readings (l1, l2) [m] as an array: ``read_sensors``."""
        return np.array(self.read_sensors(rng))

    def read_sensors(self, rng: np.random.Generator) -> tuple[float, float]:
        """Position-sensor readings (l1, l2) [m]: true lengths + Gaussian noise, quantised.

        The noise is ``rng``'s standard normals in their order, drawn 512 pairs at a time (the
        same numbers as two per call, without numpy's per-call cost at 1 kHz). Plain floats:
        the simulator's 1 kHz call (an array and its two scalars cost ~12 us a sample from
        the cold caches of the 1 ms idle between them, docs/performance.md)."""
        p = self.params
        l1, l2 = self._l1, self._l2
        std, quantum = p.sensor_noise_std_m, p.sensor_resolution_m
        if std > 0.0:
            if rng is not self._noise_rng or self._noise_next >= len(self._noise):
                self._noise = rng.standard_normal((_NOISE_BLOCK, 2)).tolist()
                self._noise_rng, self._noise_next = rng, 0
            z1, z2 = self._noise[self._noise_next]
            self._noise_next += 1
            l1, l2 = l1 + std * z1, l2 + std * z2
        if quantum > 0.0:  # round half to even, as numpy does
            l1, l2 = round(l1 / quantum) * quantum, round(l2 / quantum) * quantum
        return l1, l2

    # -- state ------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._time

    @property
    def duty(self) -> tuple[float, float]:
        """Duty cycles applied in the last ``step``."""
        return self._duty

    @property
    def lengths(self) -> np.ndarray:
        return np.array((self._l1, self._l2))

    @property
    def velocities(self) -> np.ndarray:
        return np.array((self._v1, self._v2))

    @property
    def joint_velocity(self) -> np.ndarray:
        """(dtheta/dt, dphi/dt) [rad/s] = J^-1 v."""
        return np.array((self._qd_t, self._qd_p))

    @property
    def at_end_stop(self) -> np.ndarray:
        """Per piston: the rod is at a stroke limit."""
        return np.array((self._l1 <= self._lmin1 or self._l1 >= self._lmax1,
                         self._l2 <= self._lmin2 or self._l2 >= self._lmax2))

    @property
    def at_joint_limit(self) -> np.ndarray:
        """Per joint (theta, phi): at a hinge stop."""
        return np.array((self._q_t <= self._tmin or self._q_t >= self._tmax,
                         self._q_p <= self._pmin or self._q_p >= self._pmax))

    @property
    def stalled(self) -> np.ndarray:
        """Per piston: the valve is open but the load needs more than p_ext (rod holds)."""
        return np.array(self._stalled)

    @property
    def hinge_limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Hinge stop positions ((theta_min, theta_max), (phi_min, phi_max)) [rad]."""
        return (self._tmin, self._tmax), (self._pmin, self._pmax)

    @property
    def pose(self) -> np.ndarray:
        """(theta, phi) [rad]: the exact forward kinematics of the current lengths
        (``exact_pose`` as an array)."""
        return np.array(self.exact_pose())

    def exact_pose(self) -> tuple[float, float]:
        """(theta, phi) [rad] in plain floats: the exact forward kinematics of the current
        lengths, the pose a sensor reading is taken at (the simulator's true pose).

        The tracked pose refined by Newton steps on the exact IK (``ScalarKinematics``: the
        same arithmetic as ``newton_step``) until the step is below 1e-14 rad (one to three
        steps); NaN if the Jacobian is singular. No workspace check, as the hinge stops
        already bound it. Cached until the rods move. Plain floats because the simulator
        publishes it at 100 Hz beside the 1 kHz loop: through numpy it cost 94 us a call
        after the loop's 1 ms idle, in floats 21 us (docs/performance.md).
        """
        if self._pose_cache is None:
            l1, l2 = self._l1, self._l2
            theta, phi = self._q_t, self._q_p
            kin = self._kinematics
            try:
                for _ in range(8):
                    f1, f2, a, b, c, d = kin.lengths_and_jacobian(theta, phi)
                    r1, r2 = f1 - l1, f2 - l2
                    det = a * d - b * c
                    new_theta = theta - (d * r1 - b * r2) / det
                    new_phi = phi - (a * r2 - c * r1) / det
                    done = abs(new_theta - theta) < 1e-14 and abs(new_phi - phi) < 1e-14
                    theta, phi = new_theta, new_phi
                    if done:
                        break
            except (ZeroDivisionError, ValueError, OverflowError):  # singular, or not finite
                theta = phi = math.nan
            self._pose_cache = (theta, phi)
        return self._pose_cache

    @property
    def pressures(self) -> np.ndarray:
        """Per piston (p_sup, p_inf) [Pa, gauge] at the last substep; shape (2, 2)."""
        S11, S12, S21, S22 = self._S
        P11, P12, P21, P22 = self._P
        v1, v2 = self._v1, self._v2
        qt, qp = self._qd_t_prev, self._qd_p_prev
        # Eq. 10: p_sup A_sup - p_inf A_inf = c v - F, F = F_g - J^-T M (qd - qd_prev) / h.
        rod_force = (S11 * v1 + S12 * v2 - self._G[0] - (P11 * qt + P12 * qp),
                     S21 * v1 + S22 * v2 - self._G[1] - (P21 * qt + P22 * qp))
        out = np.empty((2, 2))
        p_t, n0 = self._p_t, self._n0
        for i in range(2):
            n = rod_force[i]
            if n >= n0:
                out[i] = (p_t + (n - n0) / self._a_sup, p_t)
            else:
                out[i] = (p_t, p_t + (n0 - n) / self._a_inf)
            f = self._duty[i]
            if self._stop_limited[i] and f != 0.0:
                area = self._a_sup if f > 0.0 else self._a_inf
                v = (v1, v2)[i]
                fill = self._p_ext - (area * v / (abs(f) * self._k)) ** 2
                out[i] = (fill, p_t) if f > 0.0 else (p_t, fill)
        return out

    @property
    def state(self) -> PlantState:
        return PlantState(time_s=self._time, lengths=self.lengths, velocities=self.velocities,
                          pose=self.pose, joint_velocity=self.joint_velocity,
                          pressures=self.pressures, at_end_stop=self.at_end_stop,
                          at_joint_limit=self.at_joint_limit, stalled=self.stalled)


def _solve_pair(x1, x2, b11, b12, b21, b22, ymax, y1, tol):
    """Solve y_i^2 + b_ii y_i + b_ij y_j = x_i, y in [0, ymax]^2, both valves open.

    y2 = Y2(y1) and y1 = Y1(y2) in closed form (as ``_root``, inlined for speed);
    g(y1) = y1 - Y1(Y2(y1)) is increasing (g' = 1 - b12 b21 Y1' Y2' > 0 because the
    rod-space mass matrix is positive definite: b12 b21 < b11 b22) with
    g(0) <= 0 <= g(ymax), so bracketed Newton from the warm start y1 converges; it stops
    once a step is below ``tol`` (the error after it is then ~tol^2 / ymax).
    """
    sqrt = math.sqrt
    lo, hi = 0.0, ymax
    if y1 < 0.0:
        y1 = 0.0
    elif y1 > ymax:
        y1 = ymax
    for _ in range(60):
        x = x2 - b21 * y1
        if x <= 0.0:
            y2 = d2 = 0.0
        else:
            r = sqrt(b22 * b22 + 4.0 * x)
            y2 = 2.0 * x / (b22 + r)
            if y2 >= ymax:
                y2, d2 = ymax, 0.0
            else:
                d2 = 1.0 / r
        x = x1 - b12 * y2
        if x <= 0.0:
            z1 = d1 = 0.0
        else:
            r = sqrt(b11 * b11 + 4.0 * x)
            z1 = 2.0 * x / (b11 + r)
            if z1 >= ymax:
                z1, d1 = ymax, 0.0
            else:
                d1 = 1.0 / r
        g = y1 - z1
        if g > 0.0:
            hi = y1
        elif g < 0.0:
            lo = y1
        else:
            return y1, y2
        # g' = 1 - (dY1/dy2)(dY2/dy1), dY2/dy1 = -b21 d2, dY1/dy2 = -b12 d1
        y_new = y1 - g / (1.0 - b12 * b21 * d1 * d2)
        if not lo < y_new < hi:
            y_new = 0.5 * (lo + hi)
        if abs(y_new - y1) <= tol:
            y1 = y_new
            break
        y1 = y_new
    return y1, _root(x2 - b21 * y1, b22, ymax)[0]
