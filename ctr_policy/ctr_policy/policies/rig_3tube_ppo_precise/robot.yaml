name: rig_3tube
description: Three-tube NiTi set of the KCL/thesis stepper rig (two Arduino Uno +
  GRBL 1.1 boards). Exposed-length limits follow the rig's limit switches (home offsets)
  and maximum retraction.
tubes:
- name: inner
  length: 0.34036
  curved_length: 0.09
  inner_diameter: 0.00051
  outer_diameter: 0.00066
  youngs_modulus: 75000000000.0
  shear_modulus: 25000000000.0
  precurvature: 24.61
- name: middle
  length: 0.16969
  curved_length: 0.0875
  inner_diameter: 0.0007
  outer_diameter: 0.001
  youngs_modulus: 75000000000.0
  shear_modulus: 25000000000.0
  precurvature: 19.12
- name: outer
  length: 0.07275
  curved_length: 0.06103
  inner_diameter: 0.00115
  outer_diameter: 0.00163
  youngs_modulus: 75000000000.0
  shear_modulus: 25000000000.0
  precurvature: 14.04
joint_limits:
  exposed_length:
  - - 0.0077
    - 0.1047
  - - 0.0
    - 0.05
  - - 0.0
    - 0.022
  rotation:
  - null
  - null
  - null
  min_tip_gap: 0.0001
  min_carriage_gap: 0.0
calibration:
  home_offset:
  - 0.23566
  - 0.11969
  - 0.05075
  max_retraction:
  - 0.097
  - 0.05
  - 0.022
  steps_per_metre:
  - 800000.0
  - 800000.0
  - 800000.0
  steps_per_radian:
  - 509.2958
  - 509.2958
  - 509.2958
  max_translation_speed:
  - 0.01
  - 0.01
  - 0.01
  max_rotation_speed:
  - 3.1416
  - 3.1416
  - 3.1416
  translation_acceleration:
  - 0.05
  - 0.05
  - 0.05
  rotation_acceleration:
  - 12.566
  - 12.566
  - 12.566
  axes:
  - joint: tube1_translation
    board: translation
    axis: X
    sign: 1
  - joint: tube2_translation
    board: translation
    axis: Y
    sign: 1
  - joint: tube3_translation
    board: translation
    axis: Z
    sign: 1
  - joint: tube1_rotation
    board: rotation
    axis: X
    sign: 1
  - joint: tube2_rotation
    board: rotation
    axis: Y
    sign: 1
  - joint: tube3_rotation
    board: rotation
    axis: Z
    sign: 1
rcm: null
digest: 6801181b2ef787a0af55804b70fca4e2449bed7c5f9ab4dbd0836521ea5fbc93
