# PPO search space near the shipped config (ppo.yaml), for a 45-60 minute study on one 2-core machine.
# The first 60-minute study (ppo_budget.yaml, docs/tuning.md) searched wide at 1M steps per trial; its
# winner (γ 0.9, learning rate 4e-4) learned fastest early but was behind the shipped config at the
# full 8M steps. This space keeps what is known to hold up at 8M (γ ≥ 0.95, a linear or exponential
# tolerance schedule, step sizes within 2x of the shipped one) and searches the rest, with trials
# 1.5x longer and the tolerance schedule at the full run's ratio (it ends half-way), and twice the
# evaluation targets (a 100-target success rate is ±4 points of noise). ppo.yaml's values are members
# of every set and range, so the shipped config is a point of this space.
algo: ppo
objective: {metric: success_rate, direction: maximize}
trial:
  total_timesteps: 1_500_000
  env: {tolerance: {n_steps: 750_000}}
  eval: {freq: 375_000, n_targets: 200}
params:
  algo_kwargs.learning_rate: {low: 1.5e-4, high: 6.0e-4, log: true}
  algo_kwargs.gamma: {choices: [0.95, 0.98]}
  algo_kwargs.gae_lambda: {choices: [0.9, 0.95, 0.98]}
  algo_kwargs.n_epochs: {choices: [5, 8, 10]}
  algo_kwargs.clip_range: {choices: [0.2, 0.3]}
  algo_kwargs.vf_coef: {low: 0.3, high: 0.8}
  algo_kwargs.max_grad_norm: {choices: [0.5, 1.0]}
  policy_kwargs.log_std_init: {low: -1.0, high: -0.3}
  env.success_bonus: {low: 5.0, high: 20.0}
  env.action_scale_distance: {choices: [0.002, 0.004]}
  env.tolerance.kind: {choices: [linear, exponential]}
