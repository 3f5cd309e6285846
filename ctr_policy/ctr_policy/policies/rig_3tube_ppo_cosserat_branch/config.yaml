algo: ppo
seed: 0
total_timesteps: 10000000
n_envs: 64
torch_threads: 1
output_dir: runs/ppo_cosserat_branch
policy_name: rig_3tube_ppo_cosserat_branch
init_from: rig_3tube_ppo_cosserat
env:
  robot: rig_3tube
  model: cosserat
  max_steps: 100
  reward: dense
  reward_scale: 1000.0
  goal_features: vector
  joint_representation: proprioceptive
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.002
  success_bonus: 10.0
  domain_randomisation: 0.2
  stability_margin: 0.1
  snap_penalty: 500.0
  branch_features: true
  tolerance:
    kind: constant
    initial: 0.0005
    final: 0.0005
    n_steps: 0
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
algo_kwargs:
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  gamma: 0.95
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
  n_targets: 100
  success_tolerance: 0.001
  max_steps: 100
checkpoint_freq: 1000000
