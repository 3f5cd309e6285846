"""The demo's Cosserat paths offline, tick by tick: does tracking drift into a fold of the tubes' branch?

Over DDS the circle's last 1.5 s fell up to 5 mm behind (docs/plant_and_model.md, "Every node in its own
process"). This replays that loop without ROS, as the nodes run it: the plant moves its joints on the
straight line to each command at the rig's joint speeds (ctr_sim.joint_motion.step_toward, sim_node's
motion) and follows its equilibrium branch (the Cosserat model's warm start, sim_node's model); the
policy node's controller (the shipped Cosserat policy in the hybrid, plans in the step) and its stability
guard (check_path, then slide when held) give each 100 Hz command; the targets are path_node's preset,
after --settle s at its first point. For each value of the refinement's `raise_stability` (the
stability measure under which it also moves up the measure's gradient in the Jacobian's null space;
0: off) it prints the mean / max error along the path (|target - tip| at each tick), the least
stability measure, the guard's limited ticks, the controller's and guard's time per tick along the path
(mean / p99) and the longest tick (a plan, before the path), and the snaps, and writes a
PNG of error and stability against time (--png).
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/fold_tracking.py [--paths circle,line] [--raise-stability 0,3]
[--null-step 0.5] [--png runs/fold_tracking.png]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # no ROS here; the project's rule anyway

from ctr_description import load_robot
from ctr_description.constraints import project
from ctr_policy.closed_loop import Tracker, make_tracker_controller
from ctr_sim.joint_motion import step_toward
from ctr_sim.kinematics import Cosserat
from ctr_sim.stability_guard import SNAP_JUMP, GuardResult, StabilityGuard
from ctr_teleop.paths import thesis_presets

RATE = 100.0


def run(path_name: str, raise_stability: float, settle: float, hold: float, null_step: float | None = None) -> dict:
    """One path from the rig's home pose with the refinement's raise_stability (and null_step, None: its
    default); per-tick arrays."""
    robot = load_robot("rig_3tube")
    plant = Cosserat(robot)  # warm start: each solve continues the branch the tubes are on (sim_node)
    ctrl = make_tracker_controller("shipped", "hybrid", robot.name, "cosserat")
    ctrl.dls.raise_stability = raise_stability
    if null_step is not None:
        ctrl.dls.null_step = null_step
    tracker = Tracker(ctrl, "hybrid", robot=robot, model="cosserat", period=1.0 / RATE)
    guard = StabilityGuard(robot, 0.1)
    path = thesis_presets(model="cosserat")[path_name]
    duration = path.length / path.speed
    q = project(robot, robot.home_configuration)
    tip = plant.tip_position(q[None])[0]
    guard.adopt(q)
    rows, snaps = [], 0
    for k in range(int((settle + duration + hold) * RATE)):
        t = k / RATE - settle
        goal = np.asarray(path.at(float(np.clip(t, 0.0, duration))))
        t0 = time.perf_counter()
        res = tracker.step(q, tip, goal)
        g = guard.check_path(q, res.command)
        if g.fraction == 0.0 and np.any(res.command != q):  # policy_node: offer the move along the fold
            slid = guard.check_path(q, guard.slide(q, res.command)[0])
            if slid.fraction > 0.0:
                g = GuardResult(slid.command, 0.0, slid.stability, g.reason)
        spent = time.perf_counter() - t0
        q, _ = step_toward(q, project(robot, g.command), robot.velocity_limits, 1.0 / RATE)
        new_tip = plant.tip_position(q[None])[0]
        snaps += int(np.linalg.norm(new_tip - tip) > SNAP_JUMP)
        tip = new_tip
        rows.append((t, np.linalg.norm(goal - tip), guard.stability, g.limited, spent))
    a = np.array(rows, dtype=float)
    on = (a[:, 0] >= 0.0) & (a[:, 0] <= duration)
    return {"t": a[:, 0], "error": a[:, 1], "stability": a[:, 2], "on": on, "duration": duration,
            "mean_mm": 1e3 * a[on, 1].mean(), "max_mm": 1e3 * a[on, 1].max(),
            "last_mm": 1e3 * a[on & (a[:, 0] > duration - 1.5), 1].mean(),
            "min_stability": float(np.nanmin(a[on, 2])), "limited": int(a[on, 3].sum()),
            "longest_ms": 1e3 * a[:, 4].max(), "tick_ms": 1e3 * a[on, 4].mean(),
            "tick_p99_ms": 1e3 * np.percentile(a[on, 4], 99), "snaps": snaps}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", default="circle,line")
    ap.add_argument("--raise-stability", default="0,3", help="comma-separated values to compare (0: off)")
    ap.add_argument("--settle", type=float, default=5.0, help="s at the path's first point before it runs")
    ap.add_argument("--hold", type=float, default=1.0, help="s at its end")
    ap.add_argument("--null-step", type=float, default=None, help="the refinement's null_step (default: its own)")
    ap.add_argument("--png", default="runs/fold_tracking.png")
    args = ap.parse_args()
    paths = args.paths.split(",")
    values = [float(v) for v in args.raise_stability.split(",")]
    results = {}
    print("| path | raise_stability | mean (mm) | max (mm) | last 1.5 s (mm) | least stability | guard-limited "
          "ticks | tick mean / p99 on the path (ms) | longest tick (ms) | snaps |\n"
          "|---|---|---|---|---|---|---|---|---|---|", flush=True)
    for p in paths:
        for v in values:
            r = results[(p, v)] = run(p, v, args.settle, args.hold, args.null_step)
            print(f"| {p} | {v:g} | {r['mean_mm']:.3f} | {r['max_mm']:.3f} | {r['last_mm']:.3f} | "
                  f"{r['min_stability']:.2f} | {r['limited']} | {r['tick_ms']:.2f} / {r['tick_p99_ms']:.2f} | "
                  f"{r['longest_ms']:.0f} | {r['snaps']} |", flush=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(paths), figsize=(6 * len(paths), 6), squeeze=False, sharex="col")
    for j, p in enumerate(paths):
        for v in values:
            r = results[(p, v)]
            axes[0, j].semilogy(r["t"][r["on"]], np.maximum(1e3 * r["error"][r["on"]], 1e-4),
                                label=f"raise_stability {v:g}")
            axes[1, j].plot(r["t"][r["on"]], r["stability"][r["on"]], label=f"raise_stability {v:g}")
        axes[0, j].set_title(f"{p}: |target - tip| (mm, floored at 1e-4)")
        axes[1, j].axhline(0.1, color="k", lw=0.8, ls="--", label="guard margin")
        axes[1, j].set_title(f"{p}: stability measure of the commanded branch")
        axes[1, j].set_xlabel("time along the path (s)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.png) or ".", exist_ok=True)
    fig.savefig(args.png, dpi=110)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
