# fk_node: neural forward kinematics on piston_lengths -> elbow_angles.
fk_node:
  ros__parameters:
    model_path: ''                 # '' = models/fk_cascade30_zscore.onnx shipped with elbow_fk (the paper's Table 3 network)
    geometry_file: ''              # '' = the geometry.yaml shipped with elbow_fk; the model must have been trained for it
    refinement_steps: 1            # exact Newton steps after the network: 0 = the paper (worst case ~0.37 deg), 1 = ~0.004 deg for ~4 us more
    workspace_tolerance_m: 0.0005  # lengths more than 0.5 mm outside the workspace's range are rejected
    angle_tolerance_rad: 0.0087    # answers more than 0.5 deg outside the joint ranges are rejected
    onnx_threads: 1                # one thread: no pool wake-ups on the 1 kHz path
