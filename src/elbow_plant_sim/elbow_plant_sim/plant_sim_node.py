"""plant_sim_node: the simulated hydraulic plant, a stand-in for the hardware driver.

It obeys the hardware-driver contract (docs/hardware_driver.md) and talks to the
graph only through it: duty_cycles (elbow_msgs/DutyCycles) in, piston_lengths
(elbow_msgs/PistonLengths) out at sensor_rate_hz, /diagnostics, and the
~/emergency_stop and ~/reset services. The valves are closed (f = 0, the rods
hold) at start-up until a valid command arrives, whenever no valid command has
arrived for command_timeout_s, on any rejected command, while more than one node
publishes commands, while an emergency stop is latched, and at shutdown.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields

import numpy as np
from elbow_msgs.msg import DutyCycles, ElbowAngles, PistonLengths, Topics
from rclpy.node import Node
from std_srvs.srv import Trigger

from elbow_fk.kinematics import Geometry, check_workspace
from elbow_fk.node_tools import (ERROR, OK, WARN, Diagnostics, LatencyWindow, Param, ParameterCache,
                                 StampGuard, clock_ns, common_params, declare_parameters,
                                 other_publishers, run, set_stamp, stamp_seconds, stream_qos)
from elbow_fk.parameter_files import load_ros_parameters, parameter_comments
from elbow_plant_sim.hydraulics import DEFAULT_PARAMS_FILE, NODE_NAME, HydraulicPlant, PlantParams

RUNTIME_SETTABLE = ('payload_mass_kg', 'payload_distance_m')  # picking up an object is safe

# Admissible ranges [SI] of the model's parameters: wide enough for any prosthesis-sized
# cylinder, narrow enough to catch a unit slip (mm for m, bar for Pa).
RANGES = {
    'supply_pressure_pa': (1.0e5, 5.0e7), 'tank_pressure_pa': (0.0, 1.0e6),
    'bore_diameter_m': (0.002, 0.05), 'rod_diameter_m': (0.001, 0.04),
    'valve_flow_coefficient': (1.0e-12, 1.0e-6), 'viscous_friction_ns_per_m': (0.0, 1.0e5),
    'forearm_mass_kg': (0.1, 10.0), 'forearm_com_distance_m': (0.0, 0.5),
    'forearm_inertia_transverse_kgm2': (0.0, 1.0), 'forearm_inertia_axial_kgm2': (1.0e-6, 1.0),
    'payload_mass_kg': (0.0, 10.0), 'payload_distance_m': (0.0, 0.6), 'gravity_m_s2': (0.0, 20.0),
    'hinge_stop_margin_rad': (0.0, 0.0087), 'sensor_noise_std_m': (0.0, 1.0e-3),
    'sensor_resolution_m': (0.0, 1.0e-3), 'integration_step_s': (1.0e-6, 1.0e-3),
    'initial_theta_rad': (-1.23, 1.23), 'initial_phi_rad': (-0.01, 1.58),
}


def plant_params() -> list[Param]:
    defaults = load_ros_parameters(DEFAULT_PARAMS_FILE, NODE_NAME)
    reasons = parameter_comments(DEFAULT_PARAMS_FILE)
    out = []
    for f in fields(PlantParams):
        value = defaults[f.name]
        description = f'{f.name} (SI): {reasons.get(f.name, "see plant.yaml")}'
        if isinstance(value, list):
            out.append(Param(f.name, [float(v) for v in value], description, read_only=True))
        else:
            out.append(Param(f.name, float(value), description, RANGES[f.name],
                             read_only=f.name not in RUNTIME_SETTABLE))
    return out + [
        Param('sensor_rate_hz', 1000.0, 'rate of the piston-length samples [Hz]', (10.0, 5000.0),
              read_only=True),
        Param('command_timeout_s', 0.05, 'with no valid command for this long, valves close [s]',
              (0.001, 1.0)),
        Param('random_seed', 42, 'seed of the sensor-noise generator', (0, 2 ** 31 - 1),
              read_only=True),
        Param('truth_every_n', 10, 'publish the true pose on ~/true_angles every n-th sample '
              '(0 = never); simulator only, for evaluating the FK in the loop', (0, 100000),
              read_only=True),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one',
              read_only=True),
    ]


class PlantSimNode(Node):
    node_name = 'plant_sim_node'

    def __init__(self):
        super().__init__(self.node_name)
        p = declare_parameters(self, common_params() + plant_params())
        self.geometry = Geometry.from_yaml(p['geometry_file'] or None)
        check_workspace(self.geometry)  # as fk_node and controller_node: one-to-one, reachable
        model_keys = [f.name for f in fields(PlantParams)]
        self.model = PlantParams.from_ros_params({k: p[k] for k in model_keys})
        self.plant = HydraulicPlant(self.model, self.geometry)
        self.rng = np.random.default_rng(p['random_seed'])
        self._period = 1.0 / p['sensor_rate_hz']
        self._truth_every_n = p['truth_every_n']
        # hot path: cached parameters, a cheap clock read, one reused sample message
        self._params = ParameterCache(self, p)
        self._now_ns = clock_ns(self)
        self._msg = PistonLengths()
        self._msg.header.frame_id = 'elbow_base'

        self.command = (0.0, 0.0)  # valves closed until a valid command arrives
        self._last_command = -math.inf
        self._timed_out = False
        self._latched_estop = False
        self._conflict = 0
        self._sources = 0  # nodes publishing duty_cycles, as last counted
        self._stamps = StampGuard(p['max_stamp_age_s'], p['max_stamp_lead_s']).follow(self)
        self.latency = LatencyWindow()
        self._ticks = self._late = 0
        self._commands = self._late_commands = 0  # valid commands; of them, later than one period
        # control cycles that did not close in time, each counted once: the sample's own tick
        # was late, or no valid command answering it (same stamp) came before the next tick
        self._missed_cycles = 0
        self._open_sample: tuple[int, int] | None = None  # (sec, nanosec) of the last sample
        self._open_sample_late = False
        self._answered = False
        self._last_tick: float | None = None
        self._valves_reason = 'waiting for the first valid command'

        qos = stream_qos(p['qos_reliability'])
        self._pub = self.create_publisher(PistonLengths, Topics.PISTON_LENGTHS, qos)
        self._truth_pub = self.create_publisher(ElbowAngles, '~/true_angles', 10)
        self.create_subscription(DutyCycles, Topics.DUTY_CYCLES, self._on_command, qos)
        self.create_service(Trigger, '~/emergency_stop', self._on_estop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.create_timer(self._period, self._tick)
        # 50 Hz: a second commander's messages reach us from the moment DDS matches it,
        # so this period bounds how long its commands can be applied (0.1 s let ~110 ms through)
        self.create_timer(0.02, self._check_command_sources)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(
            valves=lambda: 'open' if self.command != (0.0, 0.0) else f'closed ({self._valves_reason})',
            latency=self.latency.summary, cycles=lambda: self._ticks,
            late_cycles=lambda: self._late, commands=lambda: self._commands,
            missed_cycles=lambda: self._missed_cycles,
            late_commands=lambda: self._late_commands, command_sources=lambda: self._sources,
            at_end_stop=lambda: self.plant.at_end_stop.tolist())
        self.diagnostics.set(WARN, 'valves closed: waiting for the first valid command')

    def _param(self, name):
        return self.get_parameter(name).value

    def _on_parameters_set(self, params):
        changed = {p.name: p.value for p in params if p.name in RUNTIME_SETTABLE}
        if changed:
            pose = self.plant.pose
            self.model = self.model.replace(**changed)
            plant = HydraulicPlant(self.model, self.geometry)
            plant.reset(pose)
            self.plant = plant

    # -- commands -----------------------------------------------------------------
    def _close_valves(self, reason: str, level: int = ERROR):
        self.command = (0.0, 0.0)
        self._valves_reason = reason
        self.diagnostics.set(level, f'valves closed: {reason}')

    def _on_command(self, msg: DutyCycles):
        now = self._now_ns() * 1e-9
        stamp = stamp_seconds(msg.header.stamp)
        reason = self._stamps.check(stamp, now)
        if reason is None and not (math.isfinite(msg.f1) and math.isfinite(msg.f2)):
            reason = 'non_finite_duty'
        if reason is None and not (abs(msg.f1) <= 1.0 and abs(msg.f2) <= 1.0):
            reason = 'duty_out_of_range'
        if reason:
            self.diagnostics.reject(reason, f'f1={msg.f1!r} f2={msg.f2!r}')
            if self._latched_estop or self._conflict > 1:
                return  # closed already; the standing reason stays the one reported
            return self._close_valves(f'rejected command ({reason.replace("_", " ")})')
        self.latency.add(now - stamp)
        self._commands += 1
        if (msg.header.stamp.sec, msg.header.stamp.nanosec) == self._open_sample:
            self._answered = True
        if now - stamp > self._period:  # the next sample went out on the previous duty
            self._late_commands += 1
        self._last_command = time.monotonic()
        self._timed_out = False
        if self._latched_estop or self._conflict > 1:
            return
        self.command = (msg.f1, msg.f2)
        if self.diagnostics.level != OK:
            self._valves_reason = ''
            self.diagnostics.set(OK, 'following valid commands')
        self.diagnostics.end_of_cycle()  # the command closes the cycle: idle until the next tick

    def _check_command_sources(self):
        sources = other_publishers(self, Topics.DUTY_CYCLES)
        self._sources = sources  # before any report below, so that report carries it
        if sources > 1:
            first = self._conflict <= 1
            self._conflict = sources
            if first:
                self._close_valves(f'{sources} nodes publish duty cycles, expected one')
        elif self._conflict > 1:
            self._conflict = 0
            self._close_valves('single commander again: waiting for its next command', WARN)

    # -- the sensor cycle -----------------------------------------------------------
    def _tick(self):
        now = time.monotonic()
        dt = self._period if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self._ticks += 1
        late = dt > 1.5 * self._period
        if late:
            self._late += 1
        if self._open_sample is not None and (self._open_sample_late or not self._answered):
            self._missed_cycles += 1
        silent = now - self._last_command
        if silent > self._params['command_timeout_s'] and not self._timed_out:
            self._timed_out = True
            if math.isfinite(silent):
                self._close_valves(f'no valid command for {silent * 1e3:.0f} ms')
        # A stalled process must not turn into one huge integration step.
        self.plant.step(self.command, min(dt, 0.05))
        l1, l2 = self.plant.measure(self.rng)
        msg = self._msg  # reused: publish() serialises it at once
        msg.l1, msg.l2 = float(l1), float(l2)
        set_stamp(msg.header.stamp, self._now_ns())
        self._pub.publish(msg)
        self._open_sample = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        self._open_sample_late, self._answered = late, False
        if self._truth_every_n and self._ticks % self._truth_every_n == 0:
            theta, phi = self.plant.pose
            self._truth_pub.publish(ElbowAngles(header=msg.header, theta=float(theta), phi=float(phi)))

    # -- services -------------------------------------------------------------------
    def _on_estop(self, request, response):
        self._latched_estop = True
        self._close_valves('emergency stop latched (call ~/reset to release)')
        response.success, response.message = True, 'valves closed, emergency stop latched'
        return response

    def _on_reset(self, request, response):
        if not self._latched_estop:
            response.success, response.message = False, 'no emergency stop latched'
            return response
        self._latched_estop = False
        self._close_valves('emergency stop reset: waiting for the next valid command', WARN)
        response.success, response.message = True, 'emergency stop cleared'
        return response

    def close(self):
        """Shutdown: valves closed (a hardware driver de-energises them here)."""
        self.command = (0.0, 0.0)


def main(argv=None):
    raise SystemExit(run(PlantSimNode, argv))


if __name__ == '__main__':
    main()
