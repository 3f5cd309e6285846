# ctr-tune study 'ppo-local-45min', trial 3: success_rate = 0.86 at the trial budget.
# Train with: ctr-train runs/tune/ppo-local-45min/best_config.yaml
algo: ppo
seed: 0
total_timesteps: 8000000
n_envs: 64
torch_threads: 2
output_dir: runs/ppo_rig_3tube_tuned
env:
  robot: rig_3tube
  model: constant_curvature
  max_steps: 50
  reward: dense
  reward_scale: 1000.0
  goal_features: vector
  joint_representation: proprioceptive
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.004
  success_bonus: 9.732734465090944
  tolerance:
    kind: exponential
    initial: 0.02
    final: 0.0005
    n_steps: 4000000
normalize:
  obs: true
  reward: true
  clip_obs: 10.0
algo_kwargs:
  n_steps: 128
  batch_size: 2048
  n_epochs: 10
  gamma: 0.95
  gae_lambda: 0.98
  learning_rate: 0.0004551845651290616
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5105538125025261
  max_grad_norm: 0.5
policy_kwargs:
  net_arch:
    pi:
    - 256
    - 256
    vf:
    - 256
    - 256
  log_std_init: -0.5156860202346687
eval:
  freq: 500000
  n_targets: 200
  success_tolerance: 0.001
checkpoint_freq: 1000000
