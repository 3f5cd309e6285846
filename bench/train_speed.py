"""Training throughput on this machine: environment-only and end-to-end PPO env steps/s.

Compares the batched CtrReachVecEnv with N single CtrReach-v0 in a DummyVecEnv, and end-to-end PPO
(ppo.yaml settings) for a few numbers of environments and torch threads. Prints a table and writes
bench/results/train_speed.json. Usage: python bench/train_speed.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def env_only(n_envs: int, batched: bool, steps: int = 300) -> float:
    """Random-action env steps/s of the batched VecEnv or a DummyVecEnv of single envs."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ctr_sim.envs import CtrReachEnv
    from ctr_sim.envs.vec import CtrReachVecEnv

    kw = {"goal_features": "vector", "action_scaling": "adaptive", "reset_mode": "resample"}
    if batched:
        venv = CtrReachVecEnv(n_envs, seed=0, **kw)
    else:
        venv = DummyVecEnv([lambda: CtrReachEnv(**kw) for _ in range(n_envs)])
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, n_envs, 6)).astype(np.float32)
    venv.step(acts[0])
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    return steps * n_envs / (time.perf_counter() - t0)


def end_to_end(n_envs: int, threads: int, timesteps: int) -> float:
    """End-to-end PPO (ppo.yaml hyperparameters, rollout + update) env steps/s."""
    import torch

    from ctr_policy.train import build_model, load_config, make_training_env

    torch.set_num_threads(threads)
    cfg = load_config("ppo")
    cfg["n_envs"] = n_envs
    cfg["algo_kwargs"]["n_steps"] = max(8192 // n_envs, 16)
    venv = make_training_env(cfg)
    model = build_model(cfg, venv, Path("/tmp/ctr_bench"))
    model.tensorboard_log = None
    model.learn(total_timesteps=8192)  # warm-up (JIT, allocator)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - t0)


def main() -> None:
    """Run the benchmark and print/write the results."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer settings, shorter runs")
    args = ap.parse_args()
    res: dict = {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "env_only": [], "ppo": []}
    for n in (1, 16, 64, 256) if not args.quick else (16, 64):
        for batched in (True, False):
            r = env_only(n, batched)
            res["env_only"].append({"n_envs": n, "batched": batched, "steps_per_s": r})
            print(f"env only  n_envs={n:4d} {'batched' if batched else 'dummy  '}  {r:10.0f} steps/s", flush=True)
    settings = [(64, 1), (64, 2), (32, 2), (128, 2)] if not args.quick else [(64, 2)]
    for n, th in settings:
        r = end_to_end(n, th, 16384 if args.quick else 65536)
        res["ppo"].append({"n_envs": n, "torch_threads": th, "steps_per_s": r})
        print(f"PPO end-to-end n_envs={n:4d} threads={th}  {r:8.0f} env steps/s", flush=True)
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "train_speed.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
