"""Gymnasium reach environments of the CTR (registered on import) and the batched SB3 VecEnv."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from . import rewards, tolerance
from .core import ReachConfig, ReachCore
from .reach import CtrReachEnv, CtrReachGoalEnv
from .tolerance import ToleranceSchedule

for _id, _entry in (("CtrReach-v0", "ctr_sim.envs.reach:CtrReachEnv"),
                    ("CtrReachGoal-v0", "ctr_sim.envs.reach:CtrReachGoalEnv")):
    if _id not in registry:
        register(id=_id, entry_point=_entry)


def make_vec_env(n_envs: int, seed: int | None = None, goal_env: bool = False, **kwargs):
    """The batched VecEnv (imported lazily: it needs stable-baselines3)."""
    from .vec import CtrReachVecEnv

    return CtrReachVecEnv(n_envs, seed=seed, goal_env=goal_env, **kwargs)


__all__ = ["CtrReachEnv", "CtrReachGoalEnv", "ReachConfig", "ReachCore", "ToleranceSchedule", "make_vec_env",
           "rewards", "tolerance"]
