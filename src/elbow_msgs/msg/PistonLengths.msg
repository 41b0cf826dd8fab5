# Elongations of the two hydraulic pistons, as measured by their position sensors.
# Published by the plant (simulator or hardware driver); read by the FK node.
# header.stamp: the instant the sensors were sampled; every message derived from
# this sample (angles, duty cycles) carries the same stamp, so latency is measurable.
std_msgs/Header header

float64 l1   # elongation of piston 1 [m]; workspace range about [-0.0059, 0.0700]
float64 l2   # elongation of piston 2 [m]; same range
