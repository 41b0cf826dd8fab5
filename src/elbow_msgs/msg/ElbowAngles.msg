# Pose of the forearm (paper Eq. 1: R = Rx(phi) Rz(theta)).
# Used both for references (reference_node) and for measured angles (fk_node).
std_msgs/Header header

float64 theta   # pronation/supination [rad]; joint range [-1.2217, 1.2217] (+-70 deg)
float64 phi     # flexion/extension [rad]; joint range [0, 1.5708] (0..90 deg)
