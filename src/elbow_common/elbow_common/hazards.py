"""What the safety limits bound: how far the rods can travel while a limit runs out. No ROS.

A limit on how long a stale or missing command or measurement may act (a timeout, a stamp
age) is a limit on how far the rods may travel meanwhile: the fastest rod speed x that
limit. docs/safety.md ("Safety limits") tabulates it; each limit's description states it.
"""

#: The fastest a rod of the shipped arm can move at full duty: the valve's full flow
#: k sqrt(p_ext - p_tank) into the annulus, 80.3 mm/s (retracting under a load that pulls
#: the rod in; 79 mm/s with no load, 60 mm/s extending; elbow_plant_sim.hydraulics.MODEL_PARAMS,
#: checked by elbow_plant_sim/test). A driver for another arm states its own figure.
MAX_ROD_SPEED_M_S = 0.0803


def travel_mm(seconds: float) -> float:
    """How far a rod can travel at full duty in ``seconds`` [mm]."""
    return MAX_ROD_SPEED_M_S * seconds * 1e3
