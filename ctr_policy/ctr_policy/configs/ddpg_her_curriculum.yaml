# Seed 003 (goal-based curriculum): DDPG + HER on its Table-1 robot with the geometrically exact
# (torsionally compliant Cosserat) model, 300k steps, 19 workers; the tolerance schedule is the
# experiment (constant / linear / exponential, 20 -> 1 mm over the first 150k steps).
# bench/curriculum_repro.py runs all three and compares with the paper's 1.4 / 4.8 / 2.9 mm.
# Protocol as the authors ran it: the paper's sparse reward (0 inside the tolerance, else -1), and the
# 150-step episodes with resampled start joints of their published environment (gym-ctr-reach:
# max_steps_per_episode 150, resample_joints True). Its inner tube travels 215 mm at 1 mm per step, so
# the thesis' 50-step limit would leave a third of the targets out of reach (bench/targeting_bound.py).
algo: ddpg
seed: 0
total_timesteps: 300_000
n_envs: 19
torch_threads: 1
output_dir: runs/ddpg_her_curriculum
her: {n_sampled_goal: 4, goal_selection_strategy: future}
env:
  robot: curriculum_3tube
  model: cosserat
  max_steps: 150
  reward: sparse
  reset_mode: resample
  tolerance: {kind: linear, initial: 0.020, final: 0.001, n_steps: 150_000}
normalize: {obs: true, reward: false, clip_obs: 10.0}
algo_kwargs: {buffer_size: 1_000_000, batch_size: 256, gamma: 0.95, learning_rate: 1.0e-3, learning_starts: 5000,
              tau: 0.05, train_freq: 1, gradient_steps: 1, action_noise_sd: 0.2}
policy_kwargs: {net_arch: [256, 256, 256]}
eval: {freq: 50_000, n_targets: 200, success_tolerance: 0.001, max_steps: 150}
checkpoint_freq: 100_000
