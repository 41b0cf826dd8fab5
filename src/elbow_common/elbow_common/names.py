"""Names the whole graph agrees on (topic names are the constants of elbow_msgs/msg/Topics)."""

#: The frame of every stamped elbow message: the base of the mechanism (the humerus side,
#: where B1 and B2 are fixed; geometry.yaml). REP 103 axes, metres.
BASE_FRAME = 'elbow_base'

#: Default names of the nodes of the elbow graph. A parameter-file section for any other
#: name is a typo (``controler_node``): refused at start-up, because rcl would ignore it.
GRAPH_NODE_NAMES = ('reference_node', 'fk_node', 'controller_node', 'plant_sim_node',
                    'elbow_visualizer', 'elbow_container')

#: The two joints, as the URDF (elbow_description) names them, in the project's (theta, phi)
#: order: R = Rx(phi) Rz(theta), so flexion (phi, about the elbow axis x) comes first in the
#: chain from the base and pronation/supination (theta, about the forearm's long axis z) after.
THETA_JOINT = 'forearm_pronation_joint'
PHI_JOINT = 'elbow_flexion_joint'
JOINT_NAMES = (THETA_JOINT, PHI_JOINT)
