# SAC on the flat environment with the error-vector observation and adaptive action scale (as ppo.yaml).
algo: sac
seed: 0
total_timesteps: 500_000
n_envs: 16
torch_threads: 2
output_dir: runs/sac
env:
  robot: rig_3tube
  model: constant_curvature
  max_steps: 50
  reward: dense
  reward_scale: 1000.0
  goal_features: vector
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.005
  tolerance: {kind: linear, initial: 0.020, final: 0.0005, n_steps: 250_000}
normalize: {obs: true, reward: false, clip_obs: 10.0}
algo_kwargs: {buffer_size: 1_000_000, batch_size: 512, gamma: 0.95, learning_rate: 3.0e-4, learning_starts: 10000,
              train_freq: 1, gradient_steps: 2}
policy_kwargs: {net_arch: [256, 256]}
eval: {freq: 50_000, n_targets: 200, success_tolerance: 0.001}
checkpoint_freq: 100_000
