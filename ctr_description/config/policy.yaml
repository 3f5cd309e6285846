# Policy node (ros2 run ctr_policy policy_node --ros-args --params-file policy.yaml).
ctr_policy:
  ros__parameters:
    robot: rig_3tube
    model: constant_curvature       # model of the reachable-workspace check
    policy: shipped                 # 'shipped' (the robot's shipped policy), a training output folder, or 'dls'
    mode: auto                      # auto (hybrid on the Cosserat model, else closed_loop) | closed_loop | hybrid | model_ik
    rate: 100.0                     # Hz
    tolerance: 0.001                # m: "reached" below this
    step_limit: 3000                # ticks without reaching before "unreachable"
    stale_timeout: 0.5              # s: joint_states / tip_pose older than this stop the commanding
    out_of_workspace: clamp         # clamp | reject
    frame_id: ctr_base              # the robot's tip frame: rcm on a robot with an RCM base
    stability_guard: true           # check every command on the Cosserat model (snaps)
    stability_margin: 0.1           # least Cosserat stability measure of a command
    stability_ensemble: 1           # plants every move is checked on (> 1: and tubes ±20 %, robust)
    plan_in_background: true        # a hybrid's Cosserat plans on a worker thread (the tick goes on)
    raise_stability: 3.0            # moving targets on the Cosserat model: keep the refinement off folds (0: off)
    tip_input: model_offset         # model_offset | measured | latest (ctr_policy/tip_estimator.py)
    tip_time_constant: 0.2          # s: low-pass of the measured-minus-model tip offset
    tip_delay: 0.0                  # s: a tip sample's joints are looked up at its stamp minus this
    online_calibration: false       # fit the tubes to the tracked tip while moving (ctr_policy/online_calibration.py)
    calibration_min_samples: 150    # poses before the first fit
    calibration_period: 20.0        # s between fits (three at most)
