"""`ctr-eval`: run controllers through the [Thesis] protocols on seeded targets; JSON, Markdown and PNG out."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ctr_sim.kinematics import MODELS
from ctr_sim.plant import PlantSpec

from . import protocols
from .controllers import SHIPPED_POLICY, GuardedController, HybridController, ModelOffsetController, make_controller

CONTROLLERS = ("policy", "jacobian", "dls", "dls_feedback", "hybrid")
PROTOCOLS = ("targeting", "path", "precision")


def evaluate(controllers: list[str], protocol_names: list[str], policy: str | None = None, targets: int = 500,
             seed: int = 0, starts: int = 10, progress: bool = True, model: str | None = None,
             max_steps: int = 50, plant: PlantSpec | None = None, guard: float | None = None,
             guard_ensemble: int = 1, tip_input: str = "latest", tip_time_constant: float = 0.2,
             calibrate_online: int | None = None, stop: float | None = None,
             calibration_sweep: int | None = None) -> dict[str, Any]:
    """Metrics per controller and protocol, plus raw errors and paths for the plots.

    model: the controllers' kinematic model (e.g. 'cosserat') instead of the one the policy was trained on;
    the plant runs it too unless `plant` names another (plant.model) or perturbs the tubes.
    max_steps: step limit of a targeting episode ([Thesis]: 50).
    stop: a targeting episode ends under this error (m; 0: after max_steps) instead of on crossing the
    1 mm success tolerance, which still judges it.
    guard: every controller's steps go through the stability guard with this margin (as policy_node's do);
    guard_ensemble: plants it checks on (1: the nominal model; K: and K - 1 with tubes ±20 %).
    tip_input: what the controllers take as the tip: 'latest' (the measurement) or 'model_offset'
    (policy_node's default: the model's tip plus the measured offset low-passed over tip_time_constant s,
    one step being one 100 Hz control period).
    calibrate_online: the controllers' tubes are fitted to the motion they observe, first after this
    many steps (ctr_policy.online_calibration); None: they keep the nominal description.
    calibration_sweep: before any target, a calibration sweep of this many poses runs on the plant (as
    policy_node's calibrate service does, ctr_policy.calibration_sweep) and every controller acts on the
    tubes fitted to it, if the fit predicts held-out poses better than the description.
    """
    from tqdm import tqdm

    results: dict[str, Any] = {"seed": seed, "targets": targets, "policy": str(policy or SHIPPED_POLICY),
                               "model": model or "as trained", "targeting_max_steps": max_steps,
                               "targeting_stop_m": 1e-3 if stop is None else stop,
                               "plant": vars(plant) if plant else "as the model", "stability_guard": guard,
                               "guard_ensemble": guard_ensemble, "tip_input": tip_input,
                               "tip_time_constant_s": tip_time_constant, "calibrate_online": calibrate_online,
                               "controllers": {}}
    env = {"model": model} if model else None
    raw: dict[str, Any] = {}
    fitted = None
    if calibration_sweep is not None:
        fitted, results["calibration_sweep"] = _sweep(controllers[0], policy, model, plant or PlantSpec(),
                                                      calibration_sweep, seed)
        if progress:
            print(f"ctr-eval: calibration sweep: {results['calibration_sweep']}", file=sys.stderr)
    jobs = [(c, p) for c in controllers for p in protocol_names]
    for cname, pname in tqdm(jobs, desc="ctr-eval", disable=not progress):
        ctrl = make_controller(cname, policy)
        if isinstance(ctrl, HybridController):
            ctrl.ensemble = guard_ensemble  # its Cosserat plans keep off the same plants' folds
        if tip_input == "model_offset":
            ctrl = ModelOffsetController(ctrl, tip_time_constant)
        if guard is not None:
            ctrl = GuardedController(ctrl, guard, ensemble=guard_ensemble)
        if calibrate_online is not None:
            from .online_calibration import CalibratingController

            ctrl = CalibratingController(ctrl, first_fit=calibrate_online)
        elif fitted is not None:
            from .online_calibration import CalibratedController

            ctrl = CalibratedController(ctrl, fitted)
        t0 = time.perf_counter()
        entry = results["controllers"].setdefault(cname, {})
        if pname == "targeting":
            r = protocols.targeting(ctrl, targets, seed, max_steps=max_steps, latency=True, env=env,
                                   plant=plant, stop=stop)
            entry["targeting"] = r["metrics"]
            raw[(cname, "targeting")] = r
        elif pname == "precision":
            r = protocols.precision(ctrl, targets, seed, latency=True, env=env, plant=plant)
            entry["precision"] = r["metrics"]
            raw[(cname, "precision")] = r
        else:
            entry["path"] = {}
            for kind in ("line", "circle"):
                r = protocols.path_following(ctrl, kind, starts, seed, env=env, plant=plant)
                entry["path"][kind] = r["metrics"]
                raw[(cname, f"path_{kind}")] = r
            m = [entry["path"][k]["mean_error_mm"] for k in ("line", "circle")]
            entry["path"]["mean_error_mm"] = float(np.mean(m))
        entry.setdefault("wall_s", {})[pname] = time.perf_counter() - t0
        if calibrate_online is not None:
            entry.setdefault("online_calibration", {})[pname] = [vars(f) for f in ctrl.reports]
    return {"results": results, "raw": raw}


def _sweep(controller: str, policy: str | None, model: str | None, plant: PlantSpec, poses: int,
           seed: int) -> tuple[Any, dict[str, Any]]:
    """Run a calibration sweep on the plant and fit the controllers' tubes to it (calibrate_by_sweep)."""
    from .calibration_sweep import calibrate_by_sweep
    from .controllers import control_setup, controller_config

    robot, m, limits = control_setup(controller_config(make_controller(controller, policy), model=model))
    nb, n = robot.n_base_joints, robot.n_tubes
    joint_noise = np.r_[np.zeros(nb), np.full(n, plant.translation_noise), np.full(n, plant.rotation_noise)]
    fitted, report = calibrate_by_sweep(robot, m.name, plant.robot(robot), plant.model or m.name, limits.step, poses,
                                        plant.tip_noise, joint_noise, seed)
    return fitted, report


def markdown(results: dict[str, Any]) -> str:
    """A Markdown table of the metrics."""
    lines = [f"# ctr-eval (seed {results['seed']}, {results['targets']} targets)", "",
             "| controller | protocol | success | mean ± sd (mm) | median | p95 | max | mean length | ms/step "
             "| snaps |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c, protos in results["controllers"].items():
        for p, m in protos.items():
            if p in ("wall_s", "online_calibration"):
                continue
            rows = [(p, m)] if p != "path" else [(f"path/{k}", m[k]) for k in ("line", "circle")]
            for name, mm in rows:
                tol = mm.get("success_tolerance_mm")
                stop = mm.get("stop_tolerance_mm", tol)
                until = "" if stop == tol else (f", stopped under {stop:g} mm" if stop else ", never stopped")
                lines.append(
                    f"| {c} | {name} | {100 * mm['success_rate']:.1f} % (< {tol:g} mm{until}) | "
                    f"{mm['mean_error_mm']:.3f} ± {mm['sd_error_mm']:.3f} | {mm['median_error_mm']:.3f} | "
                    f"{mm['p95_error_mm']:.3f} | {mm['max_error_mm']:.3f} | "
                    f"{mm.get('mean_episode_length', mm.get('steps_per_waypoint', float('nan'))):.2f} | "
                    f"{mm.get('compute_ms_per_step', mm.get('compute_ms_per_step_batched', float('nan'))):.3f} | "
                    f"{mm.get('snaps', 0)} |")
    return "\n".join(lines) + "\n"


def plots(raw: dict[str, Any], report: Path, policy: str | None) -> list[str]:
    """Box plots and histograms of final errors, 3D desired vs achieved paths, training curves (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for proto in ("targeting", "precision"):
        items = [(c, np.asarray(r["errors_m"]) * 1e3) for (c, p), r in raw.items() if p == proto]
        if not items:
            continue
        fig, ax = plt.subplots(1, 1 + len(items), figsize=(4 * (1 + len(items)), 3.5))
        ax[0].boxplot([e for _, e in items], tick_labels=[c for c, _ in items])
        ax[0].set_yscale("log")
        ax[0].set_ylabel("final error (mm)")
        ax[0].set_title(f"{proto}: final error")
        for a, (c, e) in zip(ax[1:], items, strict=True):
            a.hist(e, bins=40)
            a.set_xlabel("final error (mm)")
            a.set_title(c)
        fig.tight_layout()
        f = report / f"{proto}_errors.png"
        fig.savefig(f, dpi=90)
        plt.close(fig)
        written.append(str(f))
    for (c, p), r in raw.items():
        if not p.startswith("path_"):
            continue
        fig = plt.figure(figsize=(5, 5))
        ax = fig.add_subplot(projection="3d")
        d, a = np.asarray(r["desired"]) * 1e3, np.asarray(r["achieved"]) * 1e3
        for i in range(min(len(d), 3)):
            ax.plot(*d[i].T, "k--", lw=1, label="desired" if i == 0 else None)
            ax.plot(*a[i].T, "-", lw=1.5, label="achieved" if i == 0 else None)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.legend()
        ax.set_title(f"{c}: {p[5:]}")
        f = report / f"{c}_{p}.png"
        fig.savefig(f, dpi=90)
        plt.close(fig)
        written.append(str(f))
    mfile = Path(policy or SHIPPED_POLICY) / "metrics.json"
    if mfile.exists():
        ev = json.loads(mfile.read_text()).get("evaluations", [])
        if ev:
            t = [r["timesteps"] for r in ev]
            fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
            ax[0].plot(t, [r["success_rate"] for r in ev])
            ax[0].set_title("success rate (< 1 mm)")
            ax[1].semilogy(t, [r["mean_error_mm"] for r in ev])
            ax[1].set_title("mean final error (mm)")
            ax[2].plot(t, [r["mean_episode_length"] for r in ev])
            ax[2].set_title("mean episode length")
            for a in ax:
                a.set_xlabel("environment steps")
            fig.tight_layout()
            f = report / "training_curves.png"
            fig.savefig(f, dpi=90)
            plt.close(fig)
            written.append(str(f))
    return written


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point of ctr-eval."""
    ap = argparse.ArgumentParser(prog="ctr-eval", description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="policy",
                    help=f"one of {CONTROLLERS}, a comma-separated list, or 'all'")
    ap.add_argument("--policy", help="trained policy folder (default: the shipped policy)")
    ap.add_argument("--protocol", default="targeting", help=f"one of {PROTOCOLS}, a comma-separated list, or 'all'")
    ap.add_argument("--targets", type=int, default=500)
    ap.add_argument("--starts", type=int, default=10, help="path following: starts per path kind")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the metrics here")
    ap.add_argument("--report", help="folder for the Markdown table and PNG plots")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--model", choices=sorted(MODELS),
                    help="the controllers' kinematic model, and the plant's unless --plant-model (default: as trained)")
    ap.add_argument("--plant-model", choices=sorted(MODELS), help="kinematic model of the plant (default: --model)")
    ap.add_argument("--perturb", type=float, default=0.0,
                    help="plant tubes' precurvature, curved length, E, G scaled within ±P (controllers: nominal)")
    ap.add_argument("--perturb-seed", type=int, default=0, help="seed of the perturbation factors")
    ap.add_argument("--tip-noise", type=float, default=0.0, help="sd of the measured tip, per axis (m)")
    ap.add_argument("--translation-noise", type=float, default=0.0, help="sd of the measured translations (m)")
    ap.add_argument("--rotation-noise", type=float, default=0.0, help="sd of the measured rotations (rad)")
    ap.add_argument("--latency", type=int, default=0, help="measurements reach the controller this many steps late")
    ap.add_argument("--max-steps", type=int, default=50, help="targeting: step limit per episode ([Thesis]: 50)")
    ap.add_argument("--stop", type=float, metavar="METRES",
                    help="targeting: end an episode under this error (0: run --max-steps steps) instead of "
                         "under the 1 mm success tolerance, which still judges it")
    ap.add_argument("--guard", type=float, metavar="MARGIN",
                    help="pass every step through the stability guard with this margin, as policy_node does")
    ap.add_argument("--guard-ensemble", type=int, default=1, metavar="K",
                    help="the guard checks every step on K plants: the nominal one and K - 1 with tubes ±20 %% "
                         "(robust to parameter error; default 1)")
    ap.add_argument("--tip-input", choices=("latest", "model_offset"), default="latest",
                    help="the tip the controllers act on: the measurement, or policy_node's default model_offset "
                         "(the model's tip plus the low-passed measured offset)")
    ap.add_argument("--tip-time-constant", type=float, default=0.2,
                    help="model_offset: the offset's low-pass time constant (s; a step is 10 ms, policy_node's rate)")
    ap.add_argument("--calibration-sweep", type=int, metavar="POSES",
                    help="before the targets, run a calibration sweep of POSES poses on the plant and act on the "
                         "tubes fitted to it (policy_node's calibrate service)")
    ap.add_argument("--calibrate-online", type=int, metavar="STEPS",
                    help="fit the controllers' tubes to the motion they observe, first after STEPS steps "
                         "(then every 30, three fits at most; the joint constraints stay)")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    ctrls = list(CONTROLLERS) if args.controller == "all" else args.controller.split(",")
    protos = list(PROTOCOLS) if args.protocol == "all" else args.protocol.split(",")
    for c in ctrls:
        if c not in CONTROLLERS:
            ap.error(f"unknown controller {c!r}")
    for p in protos:
        if p not in PROTOCOLS:
            ap.error(f"unknown protocol {p!r}")
    if args.max_steps < 1:
        ap.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.stop is not None and not (np.isfinite(args.stop) and 0 <= args.stop <= 1e-3):
        ap.error(f"--stop must be an error in metres within [0, 0.001] (the success tolerance), got {args.stop}")
    if args.guard is not None and not args.guard >= 0:
        ap.error(f"--guard must be a margin >= 0, got {args.guard}")
    if args.guard_ensemble < 1:
        ap.error(f"--guard-ensemble must be >= 1, got {args.guard_ensemble}")
    if not (np.isfinite(args.tip_time_constant) and args.tip_time_constant >= 0):
        ap.error(f"--tip-time-constant must be a finite number of seconds >= 0, got {args.tip_time_constant}")
    if args.calibrate_online is not None and args.calibrate_online < 1:
        ap.error(f"--calibrate-online must be >= 1 step, got {args.calibrate_online}")
    if args.calibration_sweep is not None:
        if args.calibration_sweep < 1:
            ap.error(f"--calibration-sweep must be >= 1 pose, got {args.calibration_sweep}")
        if args.calibrate_online is not None:
            ap.error("--calibration-sweep and --calibrate-online are two ways of fitting the tubes: choose one")
    plant = PlantSpec(args.plant_model, args.perturb, args.perturb_seed, args.tip_noise, args.translation_noise,
                      args.rotation_noise, args.latency)
    try:
        plant.validate()
    except ValueError as exc:
        ap.error(str(exc))
    out = evaluate(ctrls, protos, args.policy, args.targets, args.seed, args.starts, model=args.model,
                   max_steps=args.max_steps, plant=None if plant == PlantSpec() else plant, guard=args.guard,
                   guard_ensemble=args.guard_ensemble, tip_input=args.tip_input,
                   tip_time_constant=args.tip_time_constant, calibrate_online=args.calibrate_online,
                   stop=args.stop, calibration_sweep=args.calibration_sweep)
    res = out["results"]
    md = markdown(res)
    print(md)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2))
    if args.report:
        rep = Path(args.report)
        rep.mkdir(parents=True, exist_ok=True)
        (rep / "report.md").write_text(md)
        (rep / "metrics.json").write_text(json.dumps(res, indent=2))
        for f in plots(out["raw"], rep, args.policy):
            print("wrote", f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
