"""The demo's Cosserat paths offline, tick by tick: does tracking drift into a fold of the tubes' branch?

Over DDS the circle's last 1.5 s fell up to 5 mm behind (docs/plant_and_model.md, "Every node in its own
process"). This replays that loop without ROS, as the nodes run it: the plant moves its joints on the
straight line to each command at the rig's joint speeds (ctr_sim.joint_motion.step_toward, sim_node's
motion) and follows its equilibrium branch (the Cosserat model's warm start, sim_node's model); the
policy node's controller (the shipped Cosserat policy in the hybrid, plans in the step) and its stability
guard (check_path, then slide when held) give each 100 Hz command; the targets are path_node's preset,
after --settle s at its first point. On a plant that differs (--perturb P --perturb-seed S: tubes ±P off
the description, which the controller keeps), with the tip measured under Gaussian noise (--tip-noise σ
per axis, given to the controller as policy_node's default tip input `model_offset`; the errors are then
on the true tip), and after a calibration sweep of --calibrate POSES run on that plant and fitted under
the same noise (ctr_policy.calibration_sweep, as `policy_node`'s calibrate service runs it; each of
--noise-seeds seeds one sweep, its noise and the run after it). For each value of the refinement's
`raise_stability` (the stability measure under which it also moves up the measure's gradient in the
Jacobian's null space; 0: off) it prints the mean / max error along the path (|target - tip| at each
tick), the least stability measure, the guard's limited ticks, the controller's and guard's time per tick
along the path (mean / p99) and the longest tick (a plan, before the path), and the snaps, and writes a
PNG of error and stability against time (--png).
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/fold_tracking.py [--paths circle,line] [--raise-stability 0,3]
[--null-step 0.5] [--perturb 0.2 --perturb-seed 1002] [--tip-noise 0.00025] [--noise-seeds 0,1,2]
[--calibrate 20] [--calibration-max-relative 1.5] [--png runs/fold_tracking.png]
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # no ROS here; the project's rule anyway

from ctr_description import Robot, load_robot
from ctr_description.constraints import project
from ctr_policy.closed_loop import Tracker, make_tracker_controller
from ctr_policy.tip_estimator import TipInput
from ctr_sim.joint_motion import step_toward
from ctr_sim.kinematics import Cosserat
from ctr_sim.plant import perturbed_robot
from ctr_sim.stability_guard import SNAP_JUMP, GuardResult, StabilityGuard
from ctr_teleop.paths import thesis_presets

RATE = 100.0


@dataclass(frozen=True)
class Plant:
    """The simulated rig: its tubes, its tip sensor's noise (σ per axis, m) and that noise's seed; the
    tubes the controller acts on (None: the description's; a calibration sweep's fit otherwise) and the
    sweep's commands (m, n_joints), which the plant, the controller's model and the guard follow from
    the home pose before the run (None: the run starts at the home pose)."""

    robot: Robot
    tip_noise: float = 0.0
    noise_seed: int = 0
    fitted: Robot | None = None
    sweep: np.ndarray | None = None


def calibrated(robot: Robot, plant: Plant, step: np.ndarray, poses: int, max_relative: float,
               seed: int) -> tuple[Plant, dict]:
    """The plant with the controller's tubes fitted to a calibration sweep run on it (policy_node's
    service: planned from the home pose on the description at the controller's per-step limits `step`,
    the tips read with the plant's noise)."""
    from ctr_policy.calibration_sweep import calibrate_by_sweep, sweep_commands

    sweep = sweep_commands(robot, step, poses, max_relative, seed)
    fitted, report = calibrate_by_sweep(robot, "cosserat", plant.robot, "cosserat", step, poses, plant.tip_noise,
                                        seed=seed, sweep=sweep)
    return Plant(plant.robot, plant.tip_noise, plant.noise_seed, fitted, sweep[1]), report


def run(path_name: str, raise_stability: float, settle: float, hold: float, null_step: float | None = None,
        plant_case: Plant | None = None, continue_branch: bool = True) -> dict:
    """One path with the refinement's raise_stability (and null_step, None: its default) on `plant_case`
    (None: the description's tubes, an exact tip, from the home pose); per-tick arrays. continue_branch:
    the fitted model starts on the branch the description's was on (policy_node.adopt), not cold."""
    from ctr_policy.online_calibration import continue_branch as start_on_branch

    robot = load_robot("rig_3tube")
    case = Plant(robot) if plant_case is None else plant_case
    plant = Cosserat(case.robot)  # warm start: each solve continues the branch the tubes are on (sim_node)
    ctrl = make_tracker_controller("shipped", "hybrid", robot.name, "cosserat")
    ctrl.dls.raise_stability = raise_stability
    if null_step is not None:
        ctrl.dls.null_step = null_step
    tracker = Tracker(ctrl, "hybrid", robot=robot, model="cosserat", period=1.0 / RATE)
    guard = StabilityGuard(robot, 0.1)
    q = project(robot, robot.home_configuration)
    guard.adopt(q)
    for c in [] if case.sweep is None else case.sweep:  # the sweep, as policy_node commands it
        plant.solve(c[None], n_points=None)
        tracker.model.solve(c[None], n_points=None)  # the tip input's predictions follow it
        guard.check_path(q, c)
        q = c
    if case.fitted is not None:  # policy_node.adopt: the model, the plans and the guard on the fitted tubes
        described, tracker.model = tracker.model, Cosserat(case.fitted)
        if continue_branch:
            start_on_branch(tracker.model, described, q)
        ctrl.recalibrated()
        guard = guard.rebased(case.fitted, q[None])
    noise = np.random.default_rng(case.noise_seed)
    tip_input = TipInput("model_offset", tracker.model.tip_position) if case.tip_noise > 0 else None
    path = thesis_presets(model="cosserat")[path_name]
    duration = path.length / path.speed
    tip = plant.tip_position(q[None])[0]
    rows, joints, snaps = [], [], []  # snaps: (time from the path's start, joints before, joints after)
    for k in range(int((settle + duration + hold) * RATE)):
        t = k / RATE - settle
        goal = np.asarray(path.at(float(np.clip(t, 0.0, duration))))
        t0 = time.perf_counter()
        if tip_input is None:
            res = tracker.step(q, tip, goal)
        else:  # the node's default tip input: the model's tip at the joints plus the filtered measured offset
            tip_input.joints(k / RATE, q)
            tip_input.measure(k / RATE, tip + noise.normal(0.0, case.tip_noise, 3))
            ci = tip_input.control_input()
            res = tracker.step(ci.q, ci.tip, goal)
        g = guard.check_path(q, res.command)
        if g.fraction == 0.0 and np.any(res.command != q):  # policy_node: offer the move along the fold
            slid = guard.check_path(q, guard.slide(q, res.command)[0])
            if slid.fraction > 0.0:
                g = GuardResult(slid.command, 0.0, slid.stability, g.reason)
        spent = time.perf_counter() - t0
        q_before = q
        q, _ = step_toward(q, project(robot, g.command), robot.velocity_limits, 1.0 / RATE)
        new_tip = plant.tip_position(q[None])[0]
        if np.linalg.norm(new_tip - tip) > SNAP_JUMP:
            snaps.append((t, q_before, q))
        tip = new_tip
        rows.append((t, np.linalg.norm(goal - tip), guard.stability, g.limited, spent))
        joints.append(q)
    a = np.array(rows, dtype=float)
    on = (a[:, 0] >= 0.0) & (a[:, 0] <= duration)
    return {"t": a[:, 0], "error": a[:, 1], "stability": a[:, 2], "on": on, "duration": duration,
            "mean_mm": 1e3 * a[on, 1].mean(), "max_mm": 1e3 * a[on, 1].max(),
            "last_mm": 1e3 * a[on & (a[:, 0] > duration - 1.5), 1].mean(),
            "min_stability": float(np.nanmin(a[on, 2])), "limited": int(a[on, 3].sum()),
            "longest_ms": 1e3 * a[:, 4].max(), "tick_ms": 1e3 * a[on, 4].mean(),
            "tick_p99_ms": 1e3 * np.percentile(a[on, 4], 99), "snaps": len(snaps), "snap_events": snaps,
            "q": np.array(joints)}


def snap_times(r: dict) -> str:
    """Where a run's snaps were (s from the path's start; negative: before it, on the way to its start)."""
    events = r["snap_events"]
    return f" (at {', '.join(f'{t:.2f}' for t, _, _ in events)} s)" if events else ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", default="circle,line")
    ap.add_argument("--raise-stability", default="0,3", help="comma-separated values to compare (0: off)")
    ap.add_argument("--settle", type=float, default=5.0, help="s at the path's first point before it runs")
    ap.add_argument("--hold", type=float, default=1.0, help="s at its end")
    ap.add_argument("--null-step", type=float, default=None, help="the refinement's null_step (default: its own)")
    ap.add_argument("--perturb", type=float, default=0.0, help="plant tubes within ±P of the description")
    ap.add_argument("--perturb-seed", type=int, default=1002)
    ap.add_argument("--tip-noise", type=float, default=0.0, help="tip sensor σ per axis (m)")
    ap.add_argument("--noise-seeds", default="0", help="comma-separated: one run (and sweep) per seed")
    ap.add_argument("--calibrate", type=int, default=0, help="poses of a calibration sweep first (0: none)")
    ap.add_argument("--calibration-max-relative", type=float, default=1.5)
    ap.add_argument("--fresh-model", action="store_true",
                    help="the fitted model starts cold where the sweep ended (policy_node before it continued the "
                         "description's branch)")
    ap.add_argument("--png", default="runs/fold_tracking.png")
    args = ap.parse_args()
    paths = args.paths.split(",")
    values = [float(v) for v in args.raise_stability.split(",")]
    robot = load_robot("rig_3tube")
    plant = perturbed_robot(robot, args.perturb_seed, args.perturb)
    step = Tracker(make_tracker_controller("shipped", "hybrid", robot.name, "cosserat"), "hybrid", robot=robot,
                   model="cosserat").limits.step
    cases = {}
    for s in (int(v) for v in args.noise_seeds.split(",")):
        case = Plant(plant, args.tip_noise, s)
        if args.calibrate:
            case, rep = calibrated(robot, case, step, args.calibrate, args.calibration_max_relative, s)
            print(f"noise seed {s}: sweep of {rep['poses']} poses, {rep['commands']} commands; fit "
                  f"{'adopted' if rep['adopted'] else 'not adopted'}, held-out median "
                  f"{1e3 * rep.get('median_nominal_m', np.nan):.3f} mm with the description, "
                  f"{1e3 * rep.get('median_fitted_m', np.nan):.3f} mm fitted", flush=True)
        cases[s] = case
    results = {}
    print("| path | noise seed | raise_stability | mean (mm) | max (mm) | last 1.5 s (mm) | least stability | "
          "guard-limited ticks | tick mean / p99 on the path (ms) | longest tick (ms) | snaps |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|", flush=True)
    for p in paths:
        for s, case in cases.items():
            for v in values:
                r = results[(p, s, v)] = run(p, v, args.settle, args.hold, args.null_step, case,
                                                    not args.fresh_model)
                print(f"| {p} | {s} | {v:g} | {r['mean_mm']:.3f} | {r['max_mm']:.3f} | {r['last_mm']:.3f} | "
                      f"{r['min_stability']:.2f} | {r['limited']} | {r['tick_ms']:.2f} / {r['tick_p99_ms']:.2f} | "
                      f"{r['longest_ms']:.0f} | {r['snaps']}{snap_times(r)} |", flush=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(paths), figsize=(6 * len(paths), 6), squeeze=False, sharex="col")
    for j, p in enumerate(paths):
        for (_, s, v), r in ((key, r) for key, r in results.items() if key[0] == p):
            label = f"raise_stability {v:g}" + (f", noise seed {s}" if len(cases) > 1 else "")
            axes[0, j].semilogy(r["t"][r["on"]], np.maximum(1e3 * r["error"][r["on"]], 1e-4), label=label)
            axes[1, j].plot(r["t"][r["on"]], r["stability"][r["on"]], label=label)
        axes[0, j].set_title(f"{p}: |target - true tip| (mm, floored at 1e-4)")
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
