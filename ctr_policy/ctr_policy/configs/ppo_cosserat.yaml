# The rig's policy on its exact mechanics (issue 12): PPO on rig_3tube with the torsionally compliant
# Cosserat model, fine-tuned from ppo.yaml's constant-curvature policy (init_from: rig_3tube_ppo), so one run of
# `make train` stays within 30 minutes on 2 cores. The plant follows its equilibrium branch step by
# step (snapping included), goals are tips of stable equilibria (det >= stability_margin), and the
# tubes' precurvature, curved length, E and G are randomised ±20 % per episode so the policy holds
# on tubes that differ from their description. A snap costs 100 reward units: the constant-curvature
# policy snaps the rig's tubes 27 times per target on this plant (ctr-eval, 40 targets). Otherwise
# the recipe of ppo.yaml.
algo: ppo
seed: 0
total_timesteps: 4_000_000
n_envs: 64
torch_threads: 1
output_dir: runs/ppo_cosserat_rig_3tube
policy_name: rig_3tube_ppo_cosserat
init_from: rig_3tube_ppo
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
  snap_penalty: 100.0  # reward units (mm of error for one step): learn to go around snaps
  tolerance: {kind: linear, initial: 0.002, final: 0.0005, n_steps: 2_000_000}
normalize: {obs: true, reward: true, clip_obs: 10.0}
algo_kwargs:
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  gamma: 0.95
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.45
  max_grad_norm: 0.5
policy_kwargs:
  net_arch: {pi: [256, 256], vf: [256, 256]}
  log_std_init: -0.5
eval:
  freq: 500_000
  n_targets: 100
  success_tolerance: 0.001
  max_steps: 100
checkpoint_freq: 1_000_000
