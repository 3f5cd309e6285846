# Simulation robot of the goal-curriculum paper (seed 003, Table 1). SI units, tubes inner -> outer.
name: curriculum_3tube
description: >-
  Three-tube simulation set of the goal-based curriculum DDPG+HER paper (trained on the
  torsionally compliant model). No hardware; the full range beta_i in [-L_i, 0] is allowed.
tubes:
  - name: inner
    length: 0.2150
    curved_length: 0.0149
    inner_diameter: 0.0010
    outer_diameter: 0.0024
    youngs_modulus: 5.0e+9
    shear_modulus: 2.3e+9
    precurvature: 15.82
  - name: middle
    length: 0.1202
    curved_length: 0.0216
    inner_diameter: 0.0030
    outer_diameter: 0.0038
    youngs_modulus: 5.0e+9
    shear_modulus: 2.3e+9
    precurvature: 11.8
  - name: outer
    length: 0.0485
    curved_length: 0.0088
    inner_diameter: 0.0044
    outer_diameter: 0.0054
    youngs_modulus: 5.0e+9
    shear_modulus: 2.3e+9
    precurvature: 20.04
joint_limits:
  exposed_length: [[0.0, 0.2150], [0.0, 0.1202], [0.0, 0.0485]]
  rotation: [null, null, null]
  min_tip_gap: 0.0001
  min_carriage_gap: 0.0
calibration: null
rcm: null
