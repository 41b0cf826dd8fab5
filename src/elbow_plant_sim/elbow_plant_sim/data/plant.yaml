# Hydraulic plant of the elbow prosthesis (paper Eq. 6-10) and plant_sim_node settings.
# SI units, gauge pressures. The paper gives no physical values: each one below is sized
# for a prosthesis-scale cylinder and justified in its comment. Floats are written with a
# dot and a signed exponent (7.0e+6): YAML 1.1 (PyYAML) reads 7.0e6 or 1e-4 as strings.
plant_sim_node:
  ros__parameters:
    # --- hydraulics (Eq. 8-10) ---
    supply_pressure_pa: 7.0e+6            # p_ext: micro gear pump + small accumulator, 5-10 MPa class; holds ~4 kg at the hand at the worst pose
    tank_pressure_pa: 1.0e+5              # bladder reservoir preloaded to ~1 bar so the return line never cavitates or draws air
    bore_diameter_m: 0.010                # 10 mm bore: A_sup = 78.5 mm^2, 550 N push at p_ext, fits inside a forearm shell
    rod_diameter_m: 0.005                 # 5 mm rod (buckling-safe over 80 mm): A_inf = 58.9 mm^2, area ratio 1.33
    valve_flow_coefficient: 1.8e-9        # k [m^3 s^-1 Pa^-0.5]: 0.29 L/min at 7 MPa drop -> no-load 60 mm/s out, 79 mm/s in; 90 deg flexion in ~0.7 s
    viscous_friction_ns_per_m: 150.0      # c: O-ring rod + piston seals, ~10 N at 70 mm/s (about 2% of the stall force)
    # --- forearm, payload, gravity (load force F of Eq. 10 via F = J^-T tau) ---
    forearm_mass_kg: 1.2                  # forearm + hand + valves of a powered prosthesis (about a human forearm's 1.5 kg, lighter)
    forearm_com_distance_m: 0.15          # CoM half way along a 0.30 m forearm, on its long axis
    forearm_inertia_transverse_kgm2: 0.009  # about the CoM, flexion direction: slender rod m L^2 / 12 = 1.2 * 0.30^2 / 12
    forearm_inertia_axial_kgm2: 0.0008    # about the long axis (pronation): cylinder m r^2 / 2 with r = 0.036 m
    payload_mass_kg: 0.5                  # an everyday object held in the hand (full water bottle)
    payload_distance_m: 0.32              # grip centre: 0.30 m forearm + palm, from the elbow axis
    gravity_m_s2: 9.81                    # standard gravity, along -z of the humerus frame (upper arm hanging vertical)
    # --- end stops ---
    stroke_min_m: [-0.007, -0.007]        # per piston: 1.2 mm below the workspace IK minimum (-5.84 mm), a mechanical margin
    stroke_max_m: [0.071, 0.071]          # per piston: 1.0 mm beyond the workspace IK maximum (69.97 mm)
    hinge_stop_margin_rad: 0.0035         # hinge stops 0.2 deg outside +-70 / 0..90 deg: room for overshoot, inside the FK's 0.5 deg tolerance
    # --- position sensors (one per rod) ---
    sensor_noise_std_m: 5.0e-6            # 5 um rms: linear potentiometer/magnetostrictive sensor with a filtered 16-bit ADC
    sensor_resolution_m: 2.0e-6           # 2 um quantum: ~15 effective bits over the 78 mm stroke
    # --- simulation ---
    integration_step_s: 1.0e-4            # 0.1 ms fixed substep: 10 per 1 ms control period, well below the ~2 ms acceleration time
    initial_theta_rad: 0.0                # rest pose: neutral pronation
    initial_phi_rad: 0.0                  # rest pose: forearm hanging straight (full extension)
    # --- node-level (plant_sim_node) ---
    sensor_rate_hz: 1000.0                # publish piston lengths at the 1 kHz control rate
    command_timeout_s: 0.05               # no duty command for 50 ms (50 control periods) -> valves closed, rods hold
    random_seed: 42                       # sensor-noise generator seed: reproducible runs
    geometry_file: ''                     # mechanism geometry YAML; empty = the one shipped with elbow_fk
