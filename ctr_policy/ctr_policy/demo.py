"""`ctr-demo` (what `make demo` runs): a simulated CTR follows a circle and a line under the policy.

By default the simulated rig has its exact (Cosserat) mechanics, the policy node runs the policy
trained on them in the hybrid behind the snapping guard, and the paths are the [Thesis]' circle and
line placed inside that workspace; `--model constant_curvature` runs the thesis' own paths on the
constant-curvature rig under the shipped policy in closed loop.

Brings up the simulated robot, the policy node (100 Hz) and the path
node, all real nodes talking over DDS in one process with one executor; prints tracking error,
achieved control rate, target-to-command latency and policy inference time, and writes a PNG of
desired vs achieved paths. Exit status 0 when the run completed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 3, figsize=(13, 4.2 * len(results)), squeeze=False)
    for row, (name, r) in enumerate(results.items()):
        d, a = np.array(r["desired"]) * 1e3, np.array(r["achieved"]) * 1e3
        for col, (i, j, lab) in enumerate(((0, 1, "x-y"), (0, 2, "x-z"), (1, 2, "y-z"))):
            ax = axes[row, col]
            ax.plot(d[:, i], d[:, j], "k--", lw=1.5, label="desired")
            ax.plot(a[:, i], a[:, j], "C1", lw=1.2, label="achieved tip")
            ax.set_xlabel(f"{'xyz'[i]} (mm)")
            ax.set_ylabel(f"{'xyz'[j]} (mm)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{name}: {lab}  (mean {r['mean_error_mm']:.3f} mm, max {r['max_error_mm']:.3f} mm)")
            ax.grid(alpha=0.3)
        axes[row, 0].legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _reach_start(ex, mon, pub, pol, point: np.ndarray, timeout: float) -> float:
    """Send the path's first point until the policy reports it reached; returns the time taken."""
    from geometry_msgs.msg import PointStamped

    t0 = time.monotonic()
    msg = PointStamped()
    msg.header.frame_id = pol.p["frame_id"]
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in point)
    last = 0.0
    while time.monotonic() - t0 < timeout:
        if time.monotonic() - last > 0.1:
            msg.header.stamp = mon.get_clock().now().to_msg()
            pub.publish(msg)
            last = time.monotonic()
        ex.spin_once(timeout_sec=0.005)
        # reached *this* point: the state of a tick that acted on it (until the next tick the state is
        # still the previous path's "reached")
        acted = getattr(pol, "acted_target", None)
        if pol.state == "reached" and acted is not None and np.linalg.norm(acted - point) < 1e-9:
            break
    return time.monotonic() - t0


def _calibrate(ex, mon, pol, timeout: float = 180.0) -> dict:
    """Call policy_node's calibrate service once its inputs are fresh and wait for the sweep to end."""
    from std_srvs.srv import Trigger

    t0 = time.monotonic()
    client = mon.create_client(Trigger, "calibrate")
    while not (client.service_is_ready() and pol.inputs_fresh()):
        if time.monotonic() - t0 > 30.0:
            raise RuntimeError("policy_node's calibrate service or its inputs did not come up within 30 s")
        ex.spin_once(timeout_sec=0.01)
    future = client.call_async(Trigger.Request())
    while not future.done() or pol.sweep_phase is not None:
        if time.monotonic() - t0 > timeout:
            raise RuntimeError(f"the calibration sweep did not end within {timeout:g} s ({pol.sweep_phase})")
        ex.spin_once(timeout_sec=0.005)
    if not future.result().success:
        raise RuntimeError(f"calibrate refused: {future.result().message}")
    mon.destroy_client(client)
    out = {"seconds": time.monotonic() - t0, "outcome": pol.calibration_outcome,
           "fitted": pol.calibration.current is not None, "poses": pol.calibration.cal.n_samples}
    if pol.calibration.reports:  # the fit's figures and, where adopted, the tubes (to rerun it offline)
        r = pol.calibration.reports[-1]
        out.update(median_nominal_mm=r.median_nominal * 1e3, median_fitted_mm=r.median_calibrated * 1e3,
                   fit_message=r.message)
    if pol.calibration.current is not None:
        out["tubes"] = [{"precurvature": t.precurvature, "curved_length": t.curved_length,
                         "youngs_modulus": t.youngs_modulus, "shear_modulus": t.shear_modulus}
                        for t in pol.calibration.current.tubes]
    return out


DEMO_MODELS = ("constant_curvature", "cosserat")  # plants the demo's paths are placed for


def run(policy: str = "shipped", mode: str = "auto", paths: tuple[str, ...] = ("circle", "line"),
        speed: float = 0.005, settle: float = 0.5, out: Path | None = None, quiet: bool = False,
        model: str = "cosserat", robot: str = "rig_3tube", executor: str = "events",
        sim_params: dict | None = None, policy_params: dict | None = None, calibrate: bool = False) -> dict:
    """Run the closed-loop demo; returns the summary (also written as JSON next to the PNG).

    model: the simulated plant's kinematic model (and the controllers'); 'shipped' then means the
    policy trained on it (the Cosserat one for 'cosserat'), and mode 'auto' the hybrid on the Cosserat
    model, closed_loop on the other (closed_loop.default_mode). robot: a description name or file; on a
    robot with an RCM base the paths are the thesis' about its port at home, in frame rcm. executor:
    'events' (rclpy's EventsExecutor) or 'single' (SingleThreadedExecutor) for the one process's nodes.
    sim_params / policy_params: more parameters of sim_node (a plant that differs: perturb, perturb_seed,
    tip_noise, ...) and policy_node (online_calibration, ...), validated by the nodes as any others.
    calibrate: before the paths, call policy_node's `calibrate` service (a calibration sweep, then the
    tubes fitted to it) and wait for it to end, as on a rig whose tubes are not known to 20 %."""
    from ctr_description.node_runtime import EXECUTORS, make_executor, require_loopback, settle_heap, use_loopback

    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")

    use_loopback()  # a demo: DDS on this host only, unless the environment says otherwise
    require_loopback()
    import rclpy
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from ctr_sim.sim_node import SimNode
    from ctr_teleop.path_node import PathNode, make_path

    from .policy_node import PolicyNode

    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    # the events executor's callbacks cost far less: p99 target-to-command 12.7-16.4 vs 22-28 ms on the Cosserat rig
    ex = make_executor(executor, ctx)
    sim = SimNode(context=ctx, parameter_overrides=[Parameter("model", value=model), Parameter("robot", value=robot),
                                                    *(Parameter(k, value=v) for k, v in (sim_params or {}).items())])
    # the snapping guard protects tubes that snap: on this simulated plant only if it runs the Cosserat model
    pol = PolicyNode(context=ctx, parameter_overrides=[
        Parameter("policy", value=policy), Parameter("mode", value=mode), Parameter("model", value=model),
        Parameter("stability_guard", value=sim.model.name == "cosserat"), Parameter("robot", value=robot),
        *(Parameter(k, value=v) for k, v in (policy_params or {}).items())])
    mon = rclpy.create_node("ctr_demo_monitor", context=ctx)
    state: dict = {"tip": None, "target": None, "commands": 0}
    # tracking error of the true tip: a noisy tip sensor's own error averages 1.6 sigma (0.40 mm at 0.25 mm)
    tip_topic = "true_tip_pose" if sim.plant.tip_noise > 0 else "tip_pose"
    mon.create_subscription(PoseStamped, tip_topic, lambda m: state.__setitem__(
        "tip", np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])), 10)
    mon.create_subscription(PointStamped, "target", lambda m: state.__setitem__(
        "target", np.array([m.point.x, m.point.y, m.point.z])), 10)
    mon.create_subscription(JointState, "joint_commands", lambda m: state.__setitem__(
        "commands", state["commands"] + 1), 100)
    for n in (sim, pol, mon):
        ex.add_node(n)
    settle_heap()
    results: dict = {}
    retired: list = []  # path nodes done with, destroyed after the executor
    summary: dict = {"policy": policy, "mode": pol.p["mode"], "model": model, "robot": robot,
                     "speed_mm_s": speed * 1e3, "sim_params": dict(sim_params or {}),
                     "policy_params": dict(policy_params or {}), "error_of": tip_topic}
    try:
        if calibrate:
            summary["calibration"] = _calibrate(ex, mon, pol)
            say(f"ctr-demo: calibration sweep in {summary['calibration']['seconds']:.1f} s: "
                f"{summary['calibration']['outcome']}")
        start_pub = mon.create_publisher(PointStamped, "target", 10)
        for name in paths:
            path = make_path(name, speed, False, robot=pol.robot, model=model)
            t_reach = _reach_start(ex, mon, start_pub, pol, path.at(0.0), timeout=30.0)
            path_node = PathNode(context=ctx, parameter_overrides=[
                Parameter("path", value=name), Parameter("speed", value=speed),
                Parameter("start_delay", value=settle), Parameter("robot", value=robot),
                Parameter("model", value=model)])
            ex.add_node(path_node)
            say(f"ctr-demo: {name}: {path.length * 1e3:.1f} mm at {speed * 1e3:g} mm/s "
                f"(start reached in {t_reach:.1f} s)")
            desired, achieved = [], []
            c0, t_start, limited0 = None, None, pol.limited_commands
            end = time.monotonic() + settle + path_node.path.duration + 30.0
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.002)
                t = path_node.elapsed()
                if t < 0 or state["tip"] is None or state["target"] is None:
                    continue
                if c0 is None:
                    c0, t_start = state["commands"], time.monotonic()
                if t > path_node.path.duration:
                    break
                if not desired or not np.array_equal(desired[-1], state["target"]):
                    desired.append(state["target"].copy())
                    achieved.append(state["tip"].copy())
            rate = (state["commands"] - c0) / max(time.monotonic() - t_start, 1e-9) if c0 is not None else 0.0
            err = np.linalg.norm(np.array(desired) - np.array(achieved), axis=1) * 1e3
            results[name] = {"desired": desired, "achieved": achieved, "mean_error_mm": float(err.mean()),
                             "max_error_mm": float(err.max()), "control_rate_hz": rate, "samples": len(err),
                             "guard_limited": pol.limited_commands - limited0}
            of = " (true tip)" if tip_topic != "tip_pose" else ""
            say(f"  mean tracking error{of} {err.mean():.3f} mm, max {err.max():.3f} mm over {len(err)} targets; "
                f"control rate {rate:.1f} Hz")
            # retired, not destroyed: the EventsExecutor drops a removed node's entities only at its next
            # update, so a timer of a node destroyed now can still fire (InvalidHandle); cancelled, it cannot
            for timer in path_node.timers:
                timer.cancel()
            ex.remove_node(path_node)
            retired.append(path_node)
        stats = pol.stats()
        stats["snaps"] = int(sim.counts["snaps"])  # steps the simulated tubes snapped (Cosserat: a jump of the tip)
    finally:
        ex.shutdown()
        for n in (sim, pol, mon, *retired):
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        import gc

        gc.unfreeze()  # run() is also a library call (tests, benches): the caller's heap as it was
    summary.update({k: {kk: vv for kk, vv in v.items() if kk not in ("desired", "achieved")}
                    for k, v in results.items()})
    summary.update(stats)
    say(f"  target-to-command latency p50 {stats['latency_p50_ms']:.2f} ms, p99 {stats['latency_p99_ms']:.2f} ms; "
        f"policy inference {stats['inference_mean_ms']:.3f} ms mean, {stats['inference_p99_ms']:.3f} ms p99, "
        f"{stats['inference_max_ms']:.0f} ms max ({stats['overruns']} ticks over 5 periods); {stats['snaps']} snaps")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _plot(results, out / "demo_paths.png")
        (out / "demo_summary.json").write_text(json.dumps(summary, indent=2))
        say(f"  wrote {out / 'demo_paths.png'} and {out / 'demo_summary.json'}")
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ctr-demo", description=__doc__)
    ap.add_argument("--policy", default="shipped", help="training folder, 'shipped', or 'dls' (no learning)")
    ap.add_argument("--mode", default="auto", choices=["auto", "closed_loop", "hybrid", "model_ik"],
                    help="auto: hybrid on the Cosserat model, closed_loop on constant curvature")
    ap.add_argument("--paths", default="circle,line")
    ap.add_argument("--speed", type=float, default=0.005, help="target speed along the path (m/s)")
    ap.add_argument("--out", type=Path, default=Path("runs/demo"))
    ap.add_argument("--model", default="cosserat", choices=DEMO_MODELS,
                    help="the simulated plant's model; 'cosserat': the rig's exact mechanics, its shipped policy, "
                         "the hybrid behind the snapping guard and paths placed inside its workspace (see "
                         "docs/plant_and_model.md, 'The thesis paths on the exact mechanics')")
    ap.add_argument("--robot", default="rig_3tube",
                    help="robot description (name or file); rcm_3tube: the rig's tubes on an RCM base")
    from ctr_description.node_runtime import EXECUTORS

    ap.add_argument("--executor", default="events", choices=EXECUTORS,
                    help="rclpy executor of the demo's one process: events (EventsExecutor) or single")
    ap.add_argument("--calibrate", action="store_true",
                    help="run policy_node's calibration sweep first and control on the fitted tubes")
    args = ap.parse_args(argv)
    t0 = time.monotonic()
    run(args.policy, args.mode, tuple(args.paths.split(",")), args.speed, out=args.out, model=args.model,
        robot=args.robot, executor=args.executor, calibrate=args.calibrate)
    print(f"ctr-demo: done in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
