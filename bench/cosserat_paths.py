"""Are the [Thesis] circle and line trackable on the rig's exact (Cosserat) mechanics? Measured, with two
paths of the same sizes that are (the presets of `path_node model:=cosserat`).

The presets (`ctr_teleop.paths.thesis_presets`) were placed inside the rig's constant-curvature
workspace. On the Cosserat model the tubes wind up and the workspace is lower. For each path this
prints:
1. where it lies against the Cosserat workspace (z percentiles of the stable tips of `--samples`
   random configurations);
2. pointwise reach: per waypoint (41 along the path) the least final error of damped least squares
   on the Cosserat model from the 16 nearest sampled configurations, over stable solutions;
3. continuous tracking: `ctr_policy.protocols.path_following` (1 mm waypoints) by the guarded,
   feedback-corrected DLS (`dls_feedback` behind `--guard 0.1`: what tracks feasible Cosserat paths to
   0.36-0.46 mm in `ctr-eval --protocol path`), started from each stable IK solution of the path's
   first point: the mean error of each start's run.
Writes docs/cosserat_paths.png (the workspace's tips with the paths). About 5 min on 2 cores.
Run: OMP_NUM_THREADS=2 .venv/bin/python bench/cosserat_paths.py [--samples 200000]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # no ROS here; the project's rule anyway

from ctr_description import constraints, load_robot
from ctr_policy import protocols
from ctr_policy.control_state import ControlLimits, ControlState
from ctr_policy.controllers import DLSController, FeedbackDLSController, GuardedController
from ctr_sim.kinematics import Cosserat
from ctr_teleop.paths import Path3D, thesis_presets

STABLE = 0.3  # least stability measure of a workspace sample / an IK solution kept


def waypoints(path: Path3D, n: int) -> np.ndarray:
    """n points evenly spaced in time (so in length) along the path."""
    return np.asarray(path.at(np.linspace(0.0, path.length / path.speed, n)))


def ik(model: Cosserat, robot, q: np.ndarray, goal: np.ndarray, iters: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Constrained DLS from each row of q (m, 6) to goal (3,): final joints and their stability measure."""
    dls = DLSController(damping=1e-5)
    limits = ControlLimits(robot, np.r_[np.full(3, 2e-3), np.full(3, 0.1)])
    goals = np.tile(goal, (len(q), 1))
    for _ in range(iters):
        q = constraints.project(robot, q + dls.delta(ControlState(q, model.tip_position(q), goals), model, limits))
    sol = model.solve(q, n_points=None)
    ok = sol.converged & (sol.stability > STABLE) & (np.linalg.norm(sol.position - goals, axis=1) < 5e-5)
    return q[ok], np.linalg.norm(sol.position - goals, axis=1)[sol.stability > STABLE]


def measure(name: str, path: Path3D, model: Cosserat, robot, tree: cKDTree, Q: np.ndarray) -> dict:
    pts = waypoints(path, 41)
    reach = []
    for p in pts:
        _, i = tree.query(p, k=16)
        _, err = ik(model, robot, Q[i].copy(), p)
        reach.append(err.min() if err.size else np.inf)
    reach = np.array(reach)
    _, i = tree.query(pts[0], k=16)
    starts, _ = ik(model, robot, Q[i].copy(), pts[0])
    runs = []
    if len(starts):
        wps = waypoints(path, int(np.ceil(path.length / 1e-3)) + 1)
        ctrl = GuardedController(FeedbackDLSController(), 0.1)
        r = protocols.path_following(ctrl, "line", len(starts), 0, env={"model": "cosserat"},
                                     paths=(starts, np.repeat(wps[None], len(starts), axis=0)))
        runs = r["metrics"]["mean_error_per_run_mm"]
    print(f"| {name} | {1e3 * pts[:, 2].min():.1f}-{1e3 * pts[:, 2].max():.1f} | "
          f"{int(np.sum(reach > 1e-3))} of {len(pts)} (max {1e3 * reach.max():.2f} mm) | "
          f"{len(runs)} | {sum(e < 0.5 for e in runs)} | "
          f"{min(runs, default=float('nan')):.2f} / {np.median(runs) if runs else float('nan'):.2f} mm |", flush=True)
    return {"points": pts, "reach": reach, "runs": runs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", default="docs/cosserat_paths.png")
    args = ap.parse_args()
    robot = load_robot("rig_3tube")
    model = Cosserat(robot, warm_start=False)
    q = constraints.sample(robot, args.samples, np.random.default_rng(args.seed))
    sol = model.solve(q, n_points=None)
    ok = sol.converged & (sol.stability > STABLE)
    tips, Q = sol.position[ok], q[ok]
    z = 1e3 * np.percentile(tips[:, 2], [5, 50, 95, 99])
    print(f"Cosserat workspace of rig_3tube: {ok.sum()} stable tips of {args.samples} samples; "
          f"z 5/50/95/99th percentiles {z[0]:.1f} / {z[1]:.1f} / {z[2]:.1f} / {z[3]:.1f} mm\n")
    print("| path | z (mm) | waypoints > 1 mm from any stable IK solution | IK starts | starts tracked "
          "< 0.5 mm mean | best / median start's mean error |")
    print("|---|---|---|---|---|---|")
    tree = cKDTree(tips)
    found = {f"thesis {k}": measure(f"thesis {k}", p, model, robot, tree, Q) for k, p in thesis_presets(robot).items()}
    # the same sizes placed inside the Cosserat workspace (`path_node model:=cosserat`), found by a seeded
    # random search of centres and directions with the tracking check above
    found.update({f"cosserat {k}": measure(f"cosserat {k}", p, model, robot, tree, Q)
                  for k, p in thesis_presets(robot, "cosserat").items()})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    sub = tips[np.random.default_rng(1).choice(len(tips), min(20000, len(tips)), replace=False)] * 1e3
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2)), strict=True):
        ax.scatter(sub[:, i], sub[:, j], s=1, c="0.8", label="stable Cosserat tips (sample)")
        for k, r in found.items():
            p = r["points"] * 1e3
            ax.plot(p[:, i], p[:, j], "--" if k.startswith("thesis") else "-", lw=2, label=k)
            far = r["reach"] > 1e-3
            ax.scatter(p[far, i], p[far, j], marker="x", c="red", zorder=5)
        ax.set_xlabel("xyz"[i] + " (mm)")
        ax.set_ylabel("xyz"[j] + " (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=8, loc="lower left", markerscale=5)
    fig.suptitle("Thesis presets against the rig's Cosserat workspace (x: waypoints no stable solution reaches)")
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=110)
    print(f"\nwrote {args.png}")


if __name__ == "__main__":
    main()
