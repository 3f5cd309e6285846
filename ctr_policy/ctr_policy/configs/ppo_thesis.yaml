# PPO exactly as the thesis (Table 3.2 hyperparameters, eq. 3.5 observation with |e| only, fixed ±1 mm/±5°
# actions, dense reward, linear tolerance 20 -> 1 mm, 8 environments, 1M steps, last-pose starts).
algo: ppo
seed: 0
total_timesteps: 1_000_000
n_envs: 8
torch_threads: 1
output_dir: runs/ppo_thesis
env:
  robot: rig_3tube
  model: constant_curvature
  max_steps: 50
  reward: dense
  goal_features: norm
  joint_representation: proprioceptive
  reset_mode: last_pose
  action_scaling: fixed
  tolerance: {kind: linear, initial: 0.020, final: 0.001, n_steps: 500_000}
normalize: {obs: false, reward: false}
algo_kwargs: {n_steps: 512, batch_size: 32, gamma: 0.9, learning_rate: 3.0e-4, n_epochs: 4, vf_coef: 0.45}
policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}}
eval: {freq: 100_000, n_targets: 200, success_tolerance: 0.001}
checkpoint_freq: 250_000
