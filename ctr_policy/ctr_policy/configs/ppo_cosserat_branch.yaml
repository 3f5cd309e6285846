# The rig's Cosserat policy that sees its equilibrium (issue 12): ppo_cosserat's recipe continued for 10M
# steps from its shipped policy (init_from: rig_3tube_ppo_cosserat) with the observation's branch features
# (the stability measure and base twists of the equilibrium the tubes are on; the new inputs start with
# zero weights) and a snap penalty of 500. `ctr-train ppo_cosserat_branch`: 21.8 min on this 2-core
# machine (7,660 steps/s). On 200 nominal Cosserat targets in 100 steps: 85.5 % < 1 mm with 30 snaps,
# against the first policy's 83.0 % with 1,361; behind the stability guard 79.0 % (52.0 %), 0 snaps
# (docs/plant_and_model.md, "A policy that sees its branch"). Deployed, the policy's own model follows
# the branch to give the features (one Cosserat solve per tick).
algo: ppo
seed: 0
total_timesteps: 10_000_000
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
  snap_penalty: 500.0  # reward units: 5x the first run's (100 did not stop the snapping)
  branch_features: true  # observe the equilibrium: its stability measure and base twists
  tolerance: {kind: constant, initial: 0.0005, final: 0.0005, n_steps: 0}  # where the first run ended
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
