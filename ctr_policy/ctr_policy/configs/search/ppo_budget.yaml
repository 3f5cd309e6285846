# PPO search space for a fixed wall-clock budget (issue 13's 60-minute study on one 2-core machine):
# the shipped config's throughput structure (64 environments, horizon 128, batch 2048, (256, 256)
# networks) is kept, so that every trial costs about the same and the winner retrains with the
# shipped 8M-step budget in the same ~12 minutes; what is searched is what changes the learning, not
# its cost: step size, discounting, clipping, epochs, value weight, exploration, and our options
# (success depth bonus, adaptive action scale distance, tolerance schedule). ppo.yaml's own values
# are members of every set and range, so the shipped config is a point of this space.
# Objective: targeting success (< 1 mm, 100 targets, 50 steps) at the end of a 1M-step trial; the
# median pruner sees it every 250k steps.
algo: ppo
objective: {metric: success_rate, direction: maximize}
trial:
  total_timesteps: 1_000_000
  env: {tolerance: {n_steps: 500_000}}
  eval: {freq: 250_000, n_targets: 100}
params:
  algo_kwargs.learning_rate: {low: 1.0e-4, high: 2.0e-3, log: true}
  algo_kwargs.gamma: {choices: [0.9, 0.95, 0.98, 0.99]}
  algo_kwargs.gae_lambda: {choices: [0.8, 0.9, 0.95, 0.98, 1.0]}
  algo_kwargs.n_epochs: {choices: [3, 5, 8, 10]}
  algo_kwargs.clip_range: {choices: [0.1, 0.2, 0.3]}
  algo_kwargs.vf_coef: {low: 0.2, high: 1.0}
  algo_kwargs.max_grad_norm: {choices: [0.3, 0.5, 1.0, 2.0]}
  policy_kwargs.log_std_init: {low: -1.5, high: 0.0}
  env.success_bonus: {low: 0.0, high: 20.0}
  env.action_scale_distance: {choices: [0.001, 0.002, 0.004]}
  env.tolerance.kind: {choices: [constant, linear, exponential]}
