"""Why a policy misses Cosserat targets: a fold in the way, or the policy itself?

Runs a policy alone on seeded targets of the Cosserat plant (the targeting protocol: starts resampled,
goals tips of stable equilibria, --max-steps steps) and, from where each missed episode stopped, lets a
greedy local descent on the same branch (`dls_feedback`: damped least squares on the measured tip, with
the model following the branch) go on for --rescue steps. A miss the descent then reaches *without a
snap* is the policy's own: a local method gets there. A miss it reaches only by snapping, or not at all,
has a fold of the tubes' equilibrium between the policy's pose and the goal: a reactive controller that
keeps the tubes from snapping must take a detour (the stable planner's routes, ctr_policy.stable_planner)
that no gradient shows. Prints the counts and, per miss, the final error, the closest approach, the
stability measure where it stopped and which tube joints sat at a translation limit.
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/policy_misses.py [--policy FOLDER] [--targets 200]
[--max-steps 100] [--rescue 200] [--perturb 0.2 --perturb-seed 1000]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # no ROS here; the project's rule anyway

from ctr_description.constraints import translation_bounds
from ctr_policy import protocols
from ctr_policy.evaluate import make_controller
from ctr_sim.plant import PlantSpec

BRANCH_POLICY = "ctr_policy/ctr_policy/policies/rig_3tube_ppo_cosserat_branch"


def run(policy: str, targets: int, seed: int, max_steps: int, rescue: int, plant: PlantSpec | None) -> dict:
    """The policy's episodes, then the descent from each miss; per-episode arrays."""
    ctrl = make_controller("policy", policy)
    core = protocols.make_core(ctrl, targets, seed, {"model": "cosserat"}, max_steps, plant=plant)
    core.reset_envs(np.arange(targets))
    closest = np.full(targets, np.inf)
    for _ in range(max_steps):
        err = np.linalg.norm(core.goal - core.tip, axis=1)
        closest = np.minimum(closest, err)
        if not (err >= 1e-3).any():
            break
        protocols.apply(ctrl, core, err >= 1e-3)
    final = np.linalg.norm(core.goal - core.tip, axis=1)
    miss = final >= 1e-3
    stability, q = core.stability.copy(), core.q.copy()
    policy_snaps = core.snaps.copy()
    descent = make_controller("dls_feedback", policy)
    for _ in range(rescue):
        err = np.linalg.norm(core.goal - core.tip, axis=1)
        active = (err >= 1e-3) & miss
        if not active.any():
            break
        protocols.apply(descent, core, active)
    rescued = np.linalg.norm(core.goal - core.tip, axis=1) < 1e-3
    snapped = core.snaps > policy_snaps
    return {"final": final, "closest": closest, "miss": miss, "rescued": rescued, "rescue_snapped": snapped,
            "stability": stability, "q": q, "policy_snaps": policy_snaps, "robot": core.robot}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=BRANCH_POLICY)
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=100)
    ap.add_argument("--rescue", type=int, default=200, help="steps of the local descent from each miss")
    ap.add_argument("--perturb", type=float, default=0.0)
    ap.add_argument("--perturb-seed", type=int, default=0)
    a = ap.parse_args()
    plant = PlantSpec(perturb=a.perturb, perturb_seed=a.perturb_seed) if a.perturb else None
    r = run(a.policy, a.targets, a.seed, a.max_steps, a.rescue, plant)
    miss = r["miss"]
    own = miss & r["rescued"] & ~r["rescue_snapped"]
    fold = miss & ~own
    print(f"{a.policy}: {a.targets} Cosserat targets, {a.max_steps} steps: {1 - miss.mean():.1%} < 1 mm, "
          f"{int(r['policy_snaps'].sum())} snaps; {int(miss.sum())} misses")
    print(f"  the local descent from the miss reaches the goal without a snap: {int(own.sum())} (the policy's own)")
    print(f"  only by snapping, or not in {a.rescue} steps: {int(fold.sum())} (a fold in the way: a detour)")
    lo, hi, _, _ = translation_bounds(r["robot"])
    ell = r["q"][:, :r["robot"].n_tubes] + r["robot"].lengths
    at_limit = (ell - lo < 1e-4) | (hi - ell < 1e-4)
    print("| target | final (mm) | closest (mm) | stability | tubes at a travel limit | descent |")
    print("|---|---|---|---|---|---|")
    for i in np.flatnonzero(miss):
        tubes = ",".join(str(k + 1) for k in np.flatnonzero(at_limit[i])) or "-"
        how = ("reached, snapped" if r["rescue_snapped"][i] else "reached") if r["rescued"][i] else "not reached"
        print(f"| {i} | {1e3 * r['final'][i]:.2f} | {1e3 * r['closest'][i]:.2f} | {r['stability'][i]:.2f} | "
              f"{tubes} | {how} |")
    print(f"misses with a tube at a travel limit: {int(at_limit[miss].any(axis=1).sum())} of {int(miss.sum())}; "
          f"reached episodes: {int(at_limit[~miss].any(axis=1).sum())} of {int((~miss).sum())}")


if __name__ == "__main__":
    main()
