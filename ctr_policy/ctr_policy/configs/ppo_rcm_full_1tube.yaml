# Our recipe (ppo.yaml's) for seed 000's full configuration with n = 1 ([DDPG-IK], README "Sources"):
# rcm_1tube (the rig's inner tube on an RCM base), every joint acts. Changes from ppo.yaml
# and why: the robot and active_joints; 100-step episodes and evaluation (issue 14's protocol: 500
# targets, 100 steps); the base's step limits are ReachConfig's defaults (1° tilt, 5° roll, 1 mm
# insertion; see core.py for why); torch_threads 1 (this 2-core machine is shared). The rest, the
# error-vector observation, the adaptive action scale within 2 mm, the depth bonus and the
# tolerance curriculum 20 -> 0.5 mm, is ppo.yaml's.
algo: ppo
seed: 0
total_timesteps: 20_000_000   # the cap; max_wall_s ends it first on this machine
max_wall_s: 1500              # 25 min of wall time (issue 14: trained in <= 30 min), evaluations included
n_envs: 64
torch_threads: 1
output_dir: runs/ppo_rcm_full_1tube
policy_name: rcm_1tube_ppo_full          # ctr-train --install copies the run to policies/rcm_1tube_ppo_full
env:
  robot: rcm_1tube
  active_joints: all
  model: constant_curvature
  max_steps: 100
  reward: dense
  reward_scale: 1000.0
  goal_features: vector
  roll_limit_feature: true   # the bounded roll observed linearly too (see ppo_rcm_proximal.yaml)
  joint_representation: proprioceptive
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.002
  success_bonus: 10.0
  tolerance: {kind: linear, initial: 0.020, final: 0.0005, n_steps: 4_000_000}
normalize: {obs: true, reward: true, clip_obs: 10.0}
algo_kwargs:
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.45
  max_grad_norm: 0.5
policy_kwargs:
  net_arch: {pi: [256, 256], vf: [256, 256]}
  log_std_init: -0.5
eval:
  freq: 500_000
  n_targets: 200
  success_tolerance: 0.001
  max_steps: 100
checkpoint_freq: 1_000_000
