# Reference generator: (theta*, phi*) [rad] published at publish_rate_hz.
# Angles in rad, times in s, frequencies in Hz. Joint ranges: theta [-1.2217, 1.2217]
# (+-70 deg), phi [0, 1.5708] (0..90 deg); a profile leaving them is refused at start-up.
# Defaults = elbow_control.references.PROFILE_DEFAULTS (a test keeps the two equal).
reference_node:
  ros__parameters:
    profile: 'trapezoid'            # trapezoid | step | sine | csv | constant
    publish_rate_hz: 100.0           # controller_node's first-order hold fills the 1 kHz cycles in between: offline, 100 Hz tracks as 1 kHz does (RMS 0.042/0.061 vs 0.037/0.052 deg; holding each sample instead: 0.135/0.203) at a tenth of the messages

    # trapezoid (paper Fig. 12): simultaneous on both axes; theta 0 -> 40 deg,
    # phi 10 -> 70 deg; 1 s rest, 1.5 s ramps, 3 s plateau, 3 s rest (10 s in all)
    trapezoid_theta_start_rad: 0.0
    trapezoid_phi_start_rad: 0.17453292519943295      # 10 deg
    trapezoid_theta_plateau_rad: 0.6981317007977318   # 40 deg
    trapezoid_phi_plateau_rad: 1.2217304763960306     # 70 deg
    trapezoid_delay_s: 1.0
    trapezoid_rise_time_s: 1.5
    trapezoid_hold_time_s: 3.0
    trapezoid_fall_time_s: 1.5
    trapezoid_rest_time_s: 3.0
    trapezoid_repeats: 1                              # 0 = repeat forever

    # step: initial before step_time_s, final after
    step_theta_initial_rad: 0.0
    step_phi_initial_rad: 0.17453292519943295         # 10 deg
    step_theta_final_rad: 0.5235987755982988          # 30 deg
    step_phi_final_rad: 0.8726646259971648            # 50 deg
    step_time_s: 1.0

    # sine: offset + amplitude * sin(2 pi f t + phase), per axis
    sine_theta_amplitude_rad: 0.5235987755982988      # 30 deg
    sine_phi_amplitude_rad: 0.5235987755982988        # 30 deg
    sine_theta_frequency_hz: 0.2
    sine_phi_frequency_hz: 0.2
    sine_theta_offset_rad: 0.0
    sine_phi_offset_rad: 0.7853981633974483           # 45 deg
    sine_theta_phase_rad: 0.0
    sine_phi_phase_rad: 0.0

    # csv: columns t_s,theta_rad,phi_rad; relative paths are tried against the working
    # directory, then this package's data directory (e.g. 'waypoints_example.csv')
    csv_file: ''

    # constant
    constant_theta_rad: 0.0
    constant_phi_rad: 0.7853981633974483              # 45 deg
