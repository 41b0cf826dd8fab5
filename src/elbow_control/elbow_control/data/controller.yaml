# Dual-PID controller (paper Fig. 4b): one PID per piston, same gains for both.
# SI units. The PID input is the elongation error in metres, error = l* - l = -errorl
# (paper Eq. 5 defines errorl = l - l*); the output is the valve duty cycle in [-1, 1]
# (a full duty moves a piston ~60 mm/s out, ~79 mm/s in). Derivative acts on the measured
# elongation.
# Gains tuned with the offline closed loop (elbow_control.offline_loop; docs/tuning.md):
# grid search over kp x ki/kp, then kd x tau_d and the anti-windup Tt, on the default
# trapezoid (reference.yaml) and plant (plant.yaml: 0.5 kg payload, 5 um sensor noise),
# 1 kHz, seed 42, true-pose errors. Criteria: steady-state error < 0.1 deg and RMS error
# during motion < 1 deg on theta and phi, no sustained saturation, no oscillation, at 0-3
# cycles of extra latency and 0-2 kg payload. Every kp >= 600 with ki/kp >= 10 1/s meets
# them; the pick is the best tracking that keeps a latency margin >= 3x the requirement:
# kp = 1500, ki/kp = 20 1/s gives 0.037/0.052 deg RMS (theta/phi, ~20x inside the target),
# ~0.004 deg steady state (fk_node refinement_steps = 1) and stays clean up to 10 cycles
# (10 ms) of extra latency, limit cycle from 11-12 (kp >= 3000: only 3). kd adds nothing on
# this integrating plant (closed valve = rod holds) but noise, so kd = 0 (a PI).
# Back-calculation with Tt = 10 ms (= Ti/5) removes the overshoot after a saturating step.
controller_node:
  ros__parameters:
    kp: 1500.0                       # [1/m]      tuned (docs/tuning.md): 1 mm error -> duty 1.5 (saturates)
    ki: 30000.0                      # [1/(m s)]  tuned: ki/kp = 20 1/s (integral time 50 ms)
    kd: 0.0                          # [s/m]      tuned: 0, the derivative only adds noise here
    derivative_filter_tau_s: 0.02    # [s] first-order filter on the derivative; 0 = none
    antiwindup: 'back_calculation'   # back_calculation | conditional_integration | none
    tracking_time_constant_s: 0.01   # [s] back-calculation Tt (0 = sqrt(kd/ki), kp/ki if kd = 0); tuned: 0.01 = Ti/5 (automatic 0.05 s overshoots a 30 deg step by 1.1 deg, 0.01 s by 0.014 deg)
    measurement_timeout_s: 0.05      # [s] no measured angles for this long: valves closed
    reference_timeout_s: 0.5         # [s] no reference for this long: valves closed
    reference_extrapolation_s: 0.02  # [s] first-order hold between reference samples (2 periods of the 100 Hz reference); 0 = hold each sample
    reference_max_rate_rad_s: 3.0    # [rad/s] steeper than this = a step: held, not continued (the trapezoids ramp at 0.47-0.70 rad/s)
    geometry_file: ''                # '' = the geometry.yaml shipped with elbow_fk
