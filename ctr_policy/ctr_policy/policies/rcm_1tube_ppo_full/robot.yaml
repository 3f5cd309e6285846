name: rcm_1tube
description: A single pre-curved NiTi tube (radius 40.6 mm, 90 mm curved) on a remote-centre-of-motion
  base (tilts about x and y, roll about z, insertion along z through a surgical port).
  No hardware.
tubes:
- name: inner
  length: 0.34036
  curved_length: 0.09
  inner_diameter: 0.00051
  outer_diameter: 0.00066
  youngs_modulus: 75000000000.0
  shear_modulus: 25000000000.0
  precurvature: 24.61
joint_limits:
  exposed_length:
  - - 0.005
    - 0.1047
  rotation:
  - null
  min_tip_gap: 0.0001
  min_carriage_gap: 0.0
calibration: null
rcm:
  limits:
    rcm_rotation_x:
    - -0.5236
    - 0.5236
    rcm_rotation_y:
    - -0.5236
    - 0.5236
    rcm_rotation_z:
    - -3.1416
    - 3.1416
    rcm_insertion:
    - 0.0
    - 0.1
  max_speed:
    rcm_rotation_x: 0.5
    rcm_rotation_y: 0.5
    rcm_rotation_z: 1.0
    rcm_insertion: 0.01
  home:
    rcm_rotation_x: 0.0
    rcm_rotation_y: 0.0
    rcm_rotation_z: 0.0
    rcm_insertion: 0.02
digest: 8ba7b7d82088f4c32ecc85f6a53347d7966873518772be827f2fda140d2079da
