# Policy node (ros2 run ctr_policy policy_node --ros-args --params-file policy.yaml).
ctr_policy:
  ros__parameters:
    robot: rig_3tube
    model: constant_curvature       # model of the reachable-workspace check
    policy: shipped                 # a training output folder, 'shipped', or 'dls' (model-based, no learning)
    mode: closed_loop               # closed_loop | hybrid | model_ik
    rate: 100.0                     # Hz
    tolerance: 0.001                # m: "reached" below this
    step_limit: 3000                # ticks without reaching before "unreachable"
    stale_timeout: 0.5              # s: joint_states / tip_pose older than this stop the commanding
    out_of_workspace: clamp         # clamp | reject
    frame_id: ctr_base
