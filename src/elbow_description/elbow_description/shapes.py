"""What the parts of the drawn arm look like: sizes and colours, one home for the URDF's
visuals (``urdf``) and the markers (``scene``). No ROS import.

The mechanism's points (B_i, P_i, rest length) come from the geometry file; the sizes of
the solid parts come from the shipped plant (``elbow_plant_sim.hydraulics.MODEL_PARAMS``),
so the picture is the arm the simulator moves. Only the stub of the upper arm and the
thickness of plates and shafts are drawing choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from elbow_plant_sim.hydraulics import PlantParams

Colour = tuple[float, float, float, float]  # r, g, b, alpha in [0, 1]
Vector = tuple[float, float, float]

ARM: Colour = (0.87, 0.72, 0.60, 0.45)         # forearm and upper-arm shells, see-through
STRUCTURE: Colour = (0.30, 0.32, 0.36, 1.0)    # base plate, hinge, pronation shaft, platform
ROD: Colour = (0.80, 0.81, 0.84, 1.0)          # piston rods (URDF)
PISTON_CLOSED: Colour = (0.55, 0.55, 0.55, 1.0)  # duty 0: valve closed
PISTON_EXTENDING = (0.92, 0.12, 0.08)           # duty +1: full bore filled, rod going out
PISTON_RETRACTING = (0.10, 0.35, 0.95)          # duty -1: annulus filled, rod going in
PISTON_UNKNOWN_ALPHA = 0.3                      # no recent duty: grey and see-through

#: piston wall outside the bore, drawn [m]
CYLINDER_WALL_M = 0.0015


@dataclass(frozen=True)
class ArmShapes:
    """Sizes of the drawn parts [m]."""

    forearm_length: float   # elbow axis to the end of the forearm shell (along -z of the forearm)
    forearm_radius: float
    cylinder_radius: float  # piston body (bore + wall)
    rod_radius: float
    upper_arm_length: float = 0.12  # stub of the humerus above the base plate: orientation only
    plate_thickness: float = 0.004
    shaft_radius: float = 0.006      # elbow hinge pin and pronation shaft

    @property
    def hinge_length(self) -> float:
        """The elbow's hinge pin (along x, at the origin) spans the upper arm."""
        return 2.0 * self.forearm_radius + 2.0 * self.shaft_radius

    def plate(self, points) -> tuple[Vector, Vector]:
        """(centre, edge lengths) of the plate holding the two pistons' ``points`` (B_i on
        the base, P_i on the platform): a thin box around them, as wide as two pistons."""
        (x1, y1, z1), (x2, y2, z2) = (tuple(map(float, p)) for p in points)
        width = 4.0 * self.cylinder_radius
        return ((x1 + x2) / 2.0, (y1 + y2) / 2.0, (z1 + z2) / 2.0), \
            (abs(x1 - x2) + width, width, self.plate_thickness)

    def forearm_shell(self, platform_z: float) -> tuple[float, float]:
        """(centre z, length) of the forearm shell, from the platform down to its end, in
        the forearm frame. ValueError unless the platform lies between the two."""
        if not -self.forearm_length < platform_z < 0.0:
            raise ValueError(f'the platform (z = {platform_z:.4f} m) must lie below the elbow '
                             f'axis and above the forearm end (z = {-self.forearm_length:.4f} m)')
        return (platform_z - self.forearm_length) / 2.0, self.forearm_length + platform_z

    @classmethod
    def of(cls, plant: PlantParams | None = None) -> ArmShapes:
        """The shapes of ``plant`` (default: the shipped one): the forearm is twice as long
        as its centre of mass is far from the elbow axis (a uniform forearm), and as thick as
        its axial inertia says for a solid cylinder (I = m r^2 / 2)."""
        plant = plant or PlantParams.defaults()
        return cls(forearm_length=2.0 * plant.forearm_com_distance_m,
                   forearm_radius=math.sqrt(2.0 * plant.forearm_inertia_axial_kgm2
                                            / plant.forearm_mass_kg),
                   cylinder_radius=plant.bore_diameter_m / 2.0 + CYLINDER_WALL_M,
                   rod_radius=plant.rod_diameter_m / 2.0)
