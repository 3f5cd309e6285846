# Parameters of the simulated robot (ros2 run ctr_sim sim_node --ros-args --params-file sim.yaml).
ctr_sim:
  ros__parameters:
    robot: rig_3tube            # built-in name or path to a robot YAML
    model: constant_curvature   # constant_curvature | dominant_stiffness
    rate: 100.0                 # Hz
    motion: elapsed             # elapsed: joints move for the time since the last tick | period: one period per tick
    backbone_points: 50
    backbone_rate: 20.0         # Hz
ctr_fk:
  ros__parameters:
    robot: rig_3tube
    model: constant_curvature
