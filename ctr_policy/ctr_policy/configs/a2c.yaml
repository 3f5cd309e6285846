# A2C with the thesis' Table 3.2 hyperparameters on the thesis MDP (eq. 3.5 observation).
algo: a2c
seed: 0
total_timesteps: 1_000_000
n_envs: 8
torch_threads: 1
output_dir: runs/a2c_thesis
env:
  robot: rig_3tube
  model: constant_curvature
  max_steps: 50
  reward: dense
  goal_features: norm
  reset_mode: last_pose
  tolerance: {kind: linear, initial: 0.020, final: 0.001, n_steps: 500_000}
normalize: {obs: false, reward: false}
algo_kwargs: {n_steps: 8, gamma: 0.999, learning_rate: 3.0e-4, gae_lambda: 0.8, max_grad_norm: 0.7, vf_coef: 0.87}
policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}}
eval: {freq: 100_000, n_targets: 200, success_tolerance: 0.001}
checkpoint_freq: 250_000
