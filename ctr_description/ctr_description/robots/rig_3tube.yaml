# The thesis rig (thesis Table 3.1, as corrected in shared/REFERENCE.md). SI units.
# Tubes are listed inner -> outer. Joint vector q = [beta_1..beta_n, alpha_1..alpha_n].
name: rig_3tube
description: >-
  Three-tube NiTi set of the KCL/thesis stepper rig (two Arduino Uno + GRBL 1.1 boards).
  Exposed-length limits follow the rig's limit switches (home offsets) and maximum retraction.
tubes:
  - name: inner
    length: 0.34036          # 96.41 mm steel + 153.95 mm NiTi straight, then 90 mm curved
    curved_length: 0.09000
    inner_diameter: 0.00051
    outer_diameter: 0.00066
    youngs_modulus: 7.5e+10
    shear_modulus: 2.5e+10
    precurvature: 24.61      # 1/m (radius 40.63 mm)
  - name: middle
    length: 0.16969
    curved_length: 0.08750
    inner_diameter: 0.00070
    outer_diameter: 0.00100
    youngs_modulus: 7.5e+10
    shear_modulus: 2.5e+10
    precurvature: 19.12
  - name: outer
    length: 0.07275
    curved_length: 0.06103
    inner_diameter: 0.00115
    outer_diameter: 0.00163
    youngs_modulus: 7.5e+10
    shear_modulus: 2.5e+10
    precurvature: 14.04
joint_limits:
  # Exposed length L_i + beta_i that the carriages allow, [min, max] per tube (m).
  exposed_length: [[0.0077, 0.1047], [0.0, 0.0500], [0.0, 0.0220]]
  # Rotation limits per tube [min, max] (rad); null = unbounded (the rig's rotation stages are).
  rotation: [null, null, null]
  min_tip_gap: 0.0001        # L_i + beta_i - (L_{i+1} + beta_{i+1}) >= this (m)
  min_carriage_gap: 0.0      # beta_{i+1} - beta_i >= this (m)
calibration:
  # Base plane to each translation limit switch (m); the homed exposed length is length - home_offset.
  home_offset: [0.23566, 0.11969, 0.05075]
  max_retraction: [0.0970, 0.0500, 0.0220]   # from home (m)
  steps_per_metre: [800000.0, 800000.0, 800000.0]      # 4 microsteps, 1 mm/rev lead screws
  steps_per_radian: [509.2958, 509.2958, 509.2958]     # 16 microsteps, 3200 steps/rev
  max_translation_speed: [0.010, 0.010, 0.010]         # m/s   (GRBL $110-$112 = 600 mm/min)
  max_rotation_speed: [3.1416, 3.1416, 3.1416]         # rad/s (GRBL $110-$112 = 10800 deg/min)
  translation_acceleration: [0.050, 0.050, 0.050]      # m/s^2
  rotation_acceleration: [12.566, 12.566, 12.566]      # rad/s^2
  # Which GRBL board and axis drives each joint, in joint order q = [beta_1..beta_n, alpha_1..alpha_n].
  axes:
    - {joint: tube1_translation, board: translation, axis: X, sign: 1}
    - {joint: tube2_translation, board: translation, axis: Y, sign: 1}
    - {joint: tube3_translation, board: translation, axis: Z, sign: 1}
    - {joint: tube1_rotation, board: rotation, axis: X, sign: 1}
    - {joint: tube2_rotation, board: rotation, axis: Y, sign: 1}
    - {joint: tube3_rotation, board: rotation, axis: Z, sign: 1}
# Optional remote-centre-of-motion base (seed 000, proximal configuration); none on this rig.
rcm: null
