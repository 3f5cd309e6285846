algo: ppo
seed: 0
total_timesteps: 8000000
n_envs: 64
torch_threads: 1
output_dir: runs/ppo_precise_fixed
policy_name: rig_3tube_ppo_precise
init_from: rig_3tube_ppo
env:
  robot: rig_3tube
  model: constant_curvature
  max_steps: 100
  reward: sparse
  reward_scale: 1000.0
  goal_features: vector
  joint_representation: proprioceptive
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.002
  success_bonus: 0.0
  tolerance:
    kind: constant
    initial: 0.0005
  replay_missed: 0.5
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
algo_kwargs:
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0001
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.45
  max_grad_norm: 0.5
policy_kwargs:
  net_arch:
    pi:
    - 256
    - 256
    vf:
    - 256
    - 256
  log_std_init: -0.5
eval:
  freq: 500000
  n_targets: 200
  success_tolerance: 0.001
checkpoint_freq: 1000000
