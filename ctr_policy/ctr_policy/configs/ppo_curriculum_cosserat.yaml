# Our PPO recipe (ppo.yaml) on seed 003's robot and the Cosserat model, with the authors' 150-step
# episodes: the comparison run next to bench/curriculum_repro.py (DDPG+HER, ddpg_her_curriculum.yaml).
# 2M steps, about 8 min on 2 cores; the curriculum ends at 0.5 mm half-way.
algo: ppo
seed: 0
total_timesteps: 2_000_000
n_envs: 64
torch_threads: 2
output_dir: runs/ppo_curriculum_cosserat
env:
  robot: curriculum_3tube
  model: cosserat
  max_steps: 150
  reward: dense
  reward_scale: 1000.0
  goal_features: vector
  joint_representation: proprioceptive
  reset_mode: resample
  action_scaling: adaptive
  action_scale_distance: 0.005
  tolerance: {kind: linear, initial: 0.020, final: 0.0005, n_steps: 1_000_000}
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
  freq: 250_000        # environment steps between evaluations
  n_targets: 200
  success_tolerance: 0.001
  max_steps: 150
checkpoint_freq: 1_000_000
