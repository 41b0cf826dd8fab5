"""plant_sim_node: the simulated hydraulic arm, a stand-in for the hardware driver.

It is ``elbow_driver.DriverNode`` (the contract of docs/hardware_driver.md: piston_lengths
out, duty_cycles in through the command guard, ~/emergency_stop, ~/reset, /diagnostics)
around ``SimulatedArm``, the paper's plant (Eq. 6-10, ``hydraulics.HydraulicPlant``) with
noisy, quantised position sensors. Simulator only: ``~/true_angles``, the true pose, to
judge the forward kinematics in the loop.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from elbow_msgs.msg import ElbowAngles

from elbow_common.node_main import run
from elbow_common.params import Param
from elbow_common.names import BASE_FRAME
from elbow_common.stamps import Decimator
from elbow_common.wire import Encoder
from elbow_driver.driver_node import DriverNode
from elbow_fk.kinematics import Geometry, check_workspace
from elbow_plant_sim.hydraulics import MODEL_PARAMS, HydraulicPlant, PlantParams

RUNTIME_SETTABLE = tuple(p.name for p in MODEL_PARAMS if not p.read_only)


def sim_params() -> list[Param]:
    return MODEL_PARAMS + [
        Param('random_seed', 42, 'seed of the sensor-noise generator: reproducible runs',
              (0, 2 ** 31 - 1), read_only=True),
        Param('truth_rate_hz', 100.0, 'publish the true pose on ~/true_angles at this rate (the '
              'first sample of each 1/rate interval of stamps, as controller_state picks its '
              'cycles: the two pair up by stamp) [Hz]; 0 = never. Simulator only, for judging '
              'the FK in the loop', (0.0, 10000.0), read_only=True),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one',
              read_only=True),
    ]


class SimulatedArm:
    """``ArmInterface`` of the simulated arm: ``write`` sets the valves, ``read`` advances the
    plant by the period under them and samples the sensors."""

    def __init__(self, params: dict):
        self.geometry = Geometry.from_yaml(params['geometry_file'] or None)
        check_workspace(self.geometry)  # as fk_node and controller_node: one-to-one, reachable
        self.model = PlantParams(**{f.name: params[f.name] for f in fields(PlantParams)})
        self.plant = HydraulicPlant(self.model, self.geometry)
        self.rng = np.random.default_rng(params['random_seed'])
        self.duty = (0.0, 0.0)

    def write(self, duty: tuple[float, float]) -> None:
        self.duty = duty

    def read(self, period_s: float) -> tuple[float, float]:
        self.plant.step(self.duty, period_s)
        return self.plant.read_sensors(self.rng)

    def close(self) -> None:
        self.duty = (0.0, 0.0)

    def status(self) -> dict:
        return {'at_end_stop': self.plant.at_end_stop.tolist()}

    def set_payload(self, changed: dict) -> None:
        """New payload while running (the only model parameters settable at run time): the
        plant keeps its whole state (pose, velocities), only the load changes."""
        model = self.model.replace(**changed)  # validated before anything changes
        self.plant.set_payload(model.payload_mass_kg, model.payload_distance_m)
        self.model = model


class PlantSimNode(DriverNode):
    node_name = 'plant_sim_node'

    def __init__(self, *, standalone: bool = True, **node_options):
        super().__init__(self.node_name, sim_params(), SimulatedArm, standalone=standalone,
                         **node_options)
        rate = self.params['truth_rate_hz']
        self._truth_due = Decimator(rate) if rate > 0 else None
        self._truth_pub = self.create_publisher(ElbowAngles, '~/true_angles', 10)
        self._truth_encoder = Encoder(BASE_FRAME)
        self.params.on_change(self._on_change)

    def _on_change(self, name, old, new):
        if name in RUNTIME_SETTABLE:
            self.arm.set_payload({name: new})

    def after_sample(self, sec: int, nanosec: int) -> None:
        if self._truth_due is not None and self._truth_due.due(sec, nanosec):
            theta, phi = self.arm.plant.exact_pose()  # the pose the sample was read at
            self._truth_pub.publish(self._truth_encoder.encode(sec, nanosec, theta, phi))


def main(argv=None):
    raise SystemExit(run(PlantSimNode, argv))


if __name__ == '__main__':
    main()
