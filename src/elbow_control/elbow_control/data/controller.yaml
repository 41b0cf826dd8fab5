# Dual-PID controller (paper Fig. 4b): one PID per piston, same gains for both.
# SI units. The PID input is the elongation error in metres, error = l* - l = -errorl
# (paper Eq. 5 defines errorl = l - l*); the output is the valve duty cycle in [-1, 1]
# (a full duty moves a piston ~60 mm/s). Derivative acts on the measured elongation.
controller_node:
  ros__parameters:
    kp: 100.0                        # [1/m]      placeholder, tuned in offline_loop
    ki: 50.0                         # [1/(m s)]  placeholder, tuned in offline_loop
    kd: 0.5                          # [s/m]      placeholder, tuned in offline_loop
    derivative_filter_tau_s: 0.02    # [s] first-order filter on the derivative; 0 = none
    antiwindup: 'back_calculation'   # back_calculation | conditional_integration | none
    tracking_time_constant_s: 0.0    # [s] back-calculation Tt; 0 = sqrt(kd/ki) (kp/ki if kd = 0)
    measurement_timeout_s: 0.05      # [s] no measured angles for this long: valves closed
    reference_timeout_s: 0.5         # [s] no reference for this long: valves closed
    geometry_file: ''                # '' = the geometry.yaml shipped with elbow_fk
