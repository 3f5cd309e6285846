# The rig: GRBL bridge + forward kinematics (feeding tip_pose to the policy when no tracker is used).
ctr_hw_bridge:
  ros__parameters:
    robot: rig_3tube
    translation_port: /dev/ttyACM0  # device path or pyserial URL (socket://, rfc2217://, loop://)
    rotation_port: /dev/ttyACM1
    baud_rate: 115200
    status_rate: 10.0               # Hz of '?' polling
    watchdog_timeout: 0.5           # s without commands while moving -> feed hold
    dry_run: false                  # true: log G-code, open no serial port
ctr_fk:
  ros__parameters:
    robot: rig_3tube
    model: constant_curvature
