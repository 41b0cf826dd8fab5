# Everything the dual-PID controller used and produced in one cycle, for tuning and plotting.
# Index 0 is piston 1, index 1 is piston 2. Only a MODE_RUNNING cycle acted on a measurement:
# in every other mode the valves are closed (duty 0), the length, error and PID fields are 0,
# and the angles are the reference held and the sample refused where there are any, else 0
# (a timeout has no measurement: measured 0, 0). Never NaN.
std_msgs/Header header   # stamp of the measurement this cycle acted on

uint8 MODE_WAITING = 0   # no reference or no measurement yet, or just released (reset): valves closed
uint8 MODE_RUNNING = 1   # tracking the reference
uint8 MODE_TIMEOUT = 2   # measurements or references stopped: valves closed
uint8 MODE_ESTOP = 3     # emergency stop latched: valves closed until reset
uint8 MODE_FAULT = 4     # two sources of measurements or references: valves closed, latched
uint8 mode

float64 reference_theta   # [rad] the reference tracked (after a fault: the gentle return's)
float64 reference_phi     # [rad]
float64 measured_theta    # [rad]
float64 measured_phi      # [rad]
float64[2] reference_length   # l_i* from the inverse kinematics of the reference [m]
float64[2] measured_length    # l_i from the inverse kinematics of the measured angles [m]
float64[2] error              # errorl_i = l_i - l_i* (paper Eq. 5) [m]
float64[2] p_term             # proportional contribution to the duty cycle [-]
float64[2] i_term             # integral contribution [-]
float64[2] d_term             # derivative contribution [-]
float64[2] duty               # duty cycle commanded, after clamping, [-1, 1]
bool[2] saturated             # true where the PID output was clamped to [-1, 1]
