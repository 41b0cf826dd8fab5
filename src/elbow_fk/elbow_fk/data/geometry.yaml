# Mechanism geometry (SI units: metres). The paper (Eq. 1-3) gives the structure but
# not the coordinates; this mirror-symmetric set reproduces its Table 4 elongations
# to within the table's 0.01 mm rounding.
platform_points:      # P_i, forearm frame, before rotation R(phi, theta)
  - [-0.025, 0.005, -0.080]
  - [ 0.025, 0.005, -0.080]
base_points:          # B_i, humerus frame
  - [ 0.025, 0.040, 0.022]
  - [-0.025, 0.040, 0.022]
rest_length: 0.0552643   # c: elongation l_i = |R P_i - B_i| - c
theta_limits: [-1.2217304763960306, 1.2217304763960306]   # +-70 deg, pronation/supination
phi_limits: [0.0, 1.5707963267948966]                     # 0..90 deg, flexion
