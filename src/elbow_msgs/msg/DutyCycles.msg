# Commanded duty cycles of the two PWM valves (paper Eq. 5, 8).
# Sign selects the chamber that is filled: f > 0 fills the upper chamber (piston
# extends), f < 0 the lower one (piston retracts), f = 0 closes the valve (holds).
# header.stamp: stamp of the piston-length sample this command was computed from.
std_msgs/Header header

float64 f1   # duty cycle of valve 1, dimensionless, [-1, 1]
float64 f2   # duty cycle of valve 2, dimensionless, [-1, 1]
