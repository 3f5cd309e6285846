# make train, first stage: PPO on rig_3tube, constant-curvature model (rig_3tube_ppo; the second stage,
# ppo_precise.yaml, continues it into the shipped default rig_3tube_ppo_precise).
# Differences from the thesis recipe (Table 3.2) and why: the observation carries the Cartesian error
# vector (scaled, unit direction, log-norm) instead of only its norm; the per-step action limits
# (±1 mm, ±5°) shrink linearly within 2 mm of the goal so that fine corrections are easy to express
# (5 mm made the policy creep in and stop just under 1 mm); a depth bonus 10·(1 - e/δ) on success
# pays for landing deep inside the tolerance; many batched environments and large PPO batches for
# throughput on 2 CPU cores.
algo: ppo
seed: 0
total_timesteps: 8_000_000
n_envs: 64
torch_threads: 2
output_dir: runs/ppo_rig_3tube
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
  freq: 500_000        # environment steps between evaluations
  n_targets: 200
  success_tolerance: 0.001
checkpoint_freq: 1_000_000
