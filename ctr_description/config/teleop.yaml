# Teleop sources; each publishes `target` (geometry_msgs/PointStamped, ctr_base, metres).
ctr_haptic:
  ros__parameters:
    robot: rig_3tube
    pose_topic: phantom/pose        # Geomagic Touch ROS 2 driver
    button_topic: phantom/button    # sensor_msgs/Joy; button `clutch_button` is the clutch
    clutch_button: 0
    scale: 0.5                      # robot metres per device metre
    axis_map: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]   # device -> ctr_base, row-major
    max_speed: 0.02                 # m/s of the target
    rate: 100.0
    device_timeout: 0.5
    clamp_to_workspace: true
ctr_spacemouse:
  ros__parameters:
    robot: rig_3tube
    twist_topic: spacenav/twist
    scale: 0.01                     # m/s per unit of the device's twist
    deadband: 0.05
    max_speed: 0.02
    rate: 100.0
    input_timeout: 0.3
    clamp_to_workspace: true
ctr_keyboard:
  ros__parameters:
    robot: rig_3tube
    rate: 20.0
    clamp_to_workspace: true
ctr_path:
  ros__parameters:
    robot: rig_3tube
    path: circle                    # line | circle | path to a CSV/YAML waypoint file
    model: constant_curvature       # presets placed in this model's workspace (cosserat: the rig's exact mechanics)
    speed: 0.005                    # m/s
    loop: false
    rate: 100.0
    start_delay: 1.0               # s, from the first tick with wait_for_subscribers matched
    wait_for_subscribers: 1        # hold the first point until `target` has this many subscribers
    units: m                        # units of waypoint files: m | mm
