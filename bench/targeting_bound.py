"""How many steps the thesis targeting protocol needs at the very least, for any controller.

With the thesis action limits (|Δβ| <= 1 mm, |Δα| <= 5° per step) and start poses resampled each
episode, a controller cannot do better than moving every joint at full speed along a straight
line in joint space to the goal configuration that is quickest to reach. This script estimates
that optimum: for random (start, goal) pairs, the goal's alternative configurations come from a
dense sample of feasible configurations whose tip lies within `--radius` of the goal (plus the
configuration the goal was generated from), and the fastest of them is taken. The result is an
optimistic bound (the true optimum over all solutions can only be a little lower, by at most the
`--radius` of the neighbourhood at full speed).

With --protocol-seed S it measures instead the optimum on the targeting protocol's own targets
(`ctr-eval --targets N --seed S`: the same starts and goals), with the goal configurations within
the 1 mm tolerance polished by a local optimisation (`ctr_sim.time_optimal`), and runs a policy
on them beside it: its share of the targets it reaches within 50 steps against the optimum's.
Run: .venv/bin/python bench/targeting_bound.py [--robot rig_3tube] [--pairs 2000]
     .venv/bin/python bench/targeting_bound.py --protocol-seed 0 [--targets 500] [--policy DIR]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.spatial import cKDTree

from ctr_description import DEFAULT_ROBOT, constraints, load_robot
from ctr_sim.kinematics import make_model
from ctr_sim.time_optimal import chebyshev_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robot", default=DEFAULT_ROBOT)
    ap.add_argument("--model", default="constant_curvature")
    ap.add_argument("--pairs", type=int, default=2000)
    ap.add_argument("--samples", type=int, default=3_000_000)
    ap.add_argument("--radius", type=float, default=0.002, help="m; neighbourhood of alternative solutions")
    ap.add_argument("--max-translation", type=float, default=1e-3)
    ap.add_argument("--max-rotation", type=float, default=math.radians(5))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocol-seed", type=int, default=None,
                    help="the optimum on ctr-eval's own targets of this seed, beside a policy")
    ap.add_argument("--targets", type=int, default=500, help="with --protocol-seed: how many")
    ap.add_argument("--policy", default=None, help="with --protocol-seed: a policy folder (default: shipped)")
    args = ap.parse_args()
    if args.protocol_seed is not None:
        protocol_optimum(args)
        return
    robot = load_robot(args.robot)
    model = make_model(args.model, robot)
    rng = np.random.default_rng(args.seed)
    n = robot.n_tubes
    Q = constraints.sample(robot, args.samples, rng)
    tree = cKDTree(model.tip_position(Q))
    q0 = constraints.sample(robot, args.pairs, rng)
    qg = constraints.sample(robot, args.pairs, rng)
    goals = model.tip_position(qg)
    step = np.r_[np.full(n, args.max_translation), np.full(n, args.max_rotation)]
    steps = np.empty(args.pairs)
    for k in range(args.pairs):
        cand = np.vstack([Q[tree.query_ball_point(goals[k], args.radius)], qg[k : k + 1]])
        steps[k] = np.ceil(chebyshev_steps(q0[k], cand, step, n)[1].min())
    print(f"bench/targeting_bound.py — {robot.name}, {args.pairs} random start/goal pairs, limits "
          f"{args.max_translation * 1e3:g} mm and {math.degrees(args.max_rotation):g}° per step")
    print(f"  fewest steps any controller needs: mean {steps.mean():.1f}, median {np.median(steps):.0f}, "
          f"p95 {np.percentile(steps, 95):.0f}, max {steps.max():.0f}")
    for limit in (50, 100, 200):
        print(f"  reachable within {limit:>3} steps: at most {100 * (steps <= limit).mean():.1f} % of targets")


def protocol_optimum(args: argparse.Namespace, limits: tuple[int, ...] = (50, 100)) -> None:
    """The optimum on the protocol's own starts and goals, polished, and a policy's steps beside it."""
    import time

    from ctr_policy import protocols
    from ctr_policy.controllers import make_controller
    from ctr_sim.time_optimal import GoalConfigurations

    ctrl = make_controller("policy", args.policy)
    core = protocols.make_core(ctrl, args.targets, args.protocol_seed, {"robot": args.robot, "model": args.model},
                               max(limits))
    core.reset_envs(np.arange(args.targets))
    q0, goals = core.q.copy(), core.goal.copy()
    step = np.r_[np.full(core.robot.n_tubes, args.max_translation), np.full(core.robot.n_tubes, args.max_rotation)]
    run = protocols.run_episodes(ctrl, core, 1e-3, max(limits))
    steps = np.where(run["errors"] < 1e-3, run["lengths"], np.inf)
    reached = core.q.copy()  # where the policy ended: one more candidate goal configuration
    t0 = time.perf_counter()
    configs = GoalConfigurations(core.robot, core.model, step, args.samples, args.seed)
    opt = np.empty(args.targets)
    for k in range(args.targets):
        opt[k] = np.ceil(configs.quickest(q0[k], goals[k], 1e-3, also=reached[k], polish=3)[1] - 1e-9)
        if (k + 1) % 50 == 0:
            print(f"  optimum: {k + 1}/{args.targets} targets, {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"bench/targeting_bound.py — {core.robot.name}, ctr-eval's {args.targets} targets of seed "
          f"{args.protocol_seed}, limits {args.max_translation * 1e3:g} mm and "
          f"{math.degrees(args.max_rotation):g}° per step; policy {args.policy or 'shipped'}")
    for limit in limits:
        o, p = opt <= limit, steps <= limit
        both = o & p
        print(f"  within {limit:>3} steps: optimum {100 * o.mean():.1f} %, policy {100 * p.mean():.1f} % "
              f"({100 * p.mean() / max(o.mean(), 1e-12):.1f} % of the optimum's share); mean steps where both "
              f"reach: policy {steps[both].mean():.1f}, optimum {opt[both].mean():.1f} (+"
              f"{100 * (steps[both].mean() / opt[both].mean() - 1):.0f} %); reachable but missed: "
              f"{int((o & ~p).sum())}")
        print(f"      mean episode length as ctr-eval counts it (a miss counts its {limit} steps): optimum "
              f"{np.minimum(opt, limit).mean():.1f}, policy {np.minimum(steps, limit).mean():.1f}")


if __name__ == "__main__":
    main()
