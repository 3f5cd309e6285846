"""The loop closed on the tracked tip (issue 18): targeting and path tracking, judged on the true tip.

Real nodes over DDS in one process: sim_node as the plant (tubes perturbed ±20 %, its tip
remapped to /true_tip_pose), the Aurora emulator on a pseudo-terminal following that true tip
(40 Hz, σ = 0.25 mm per axis, an arbitrary field-generator placement), tracker_node reading it
through ndicapi and publishing the registered /tip_pose, and policy_node closing the loop on it
(its `tip_input`: what the controller is given as the tip, ctr_policy.tip_estimator).
Targeting: targets the plant can reach (its forward kinematics of random feasible poses), each
given --settle s (the joints move at most 10 mm/s, 180 deg/s: the exact tip needs up to ~7 s for
these targets); the true tip's error is its mean over the last 0.25 s. Paths: the thesis circle
and line (path_node, 5 mm/s) after --settle s at the start; the error at each new target is
|true tip - target|.
Bars: targeting >= 99 % < 1 mm, path tracking mean <= 0.5 mm.
The stability guard follows the plant (as in ctr-demo): off on this constant-curvature plant, which
cannot snap; `--stability-guard true` checks every command on the nominal Cosserat model anyway.
Run: .venv/bin/python bench/tracker_loop.py [--targets 40] [--settle 8] [--tip-input model_offset|measured|latest]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np


def main() -> int:
    """Print the targeting and path figures against the bars."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=40)
    ap.add_argument("--settle", type=float, default=8.0, help="seconds per target (and to reach a path's start)")
    ap.add_argument("--policy", default="shipped")
    ap.add_argument("--mode", default="hybrid")
    ap.add_argument("--perturb", type=float, default=0.2)
    ap.add_argument("--perturb-seed", type=int, default=1)
    ap.add_argument("--noise-mm", type=float, default=0.25)
    ap.add_argument("--paths", default="circle,line")
    ap.add_argument("--speed", type=float, default=0.005, help="path speed (m/s)")
    ap.add_argument("--stability-guard", choices=("auto", "true", "false"), default="auto",
                    help="policy_node's guard against Cosserat snaps; auto: on for a plant that can snap (Cosserat), "
                         "so off here (true: it holds steps the nominal Cosserat model predicts would snap, also on "
                         "this constant-curvature plant that cannot)")
    ap.add_argument("--tip-input", choices=("model_offset", "measured", "latest"), default="model_offset",
                    help="policy_node's tip_input (default: its own default, model_offset)")
    ap.add_argument("--tip-time-constant", type=float, default=0.2, help="policy_node's tip_time_constant (s)")
    ap.add_argument("--verbose", action="store_true", help="one line per target")
    ap.add_argument("--tracker-rate", type=float, default=40.0, help="Aurora frames (and tracker polls) per second")
    ap.add_argument("--policy-rate", type=float, default=100.0, help="policy_node's command rate (Hz)")
    ap.add_argument("--tip", choices=("tracker", "sim"), default="tracker",
                    help="tip_pose from the emulated tracker, or (baseline) the simulator's exact tip")
    args = ap.parse_args()
    plant_model = "constant_curvature"  # sim_node's default model
    guard = plant_model == "cosserat" if args.stability_guard == "auto" else args.stability_guard == "true"

    from ctr_description.node_runtime import require_loopback, use_loopback

    use_loopback()
    require_loopback()
    import rclpy
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from scipy.spatial.transform import Rotation

    from ctr_hw_bridge import registration
    from ctr_hw_bridge.aurora_emulator import AuroraEmulator, SensorModel
    from ctr_hw_bridge.grbl_emulator import PtyEmulator
    from ctr_hw_bridge.sim_hardware import RigOptions, plant_targets
    from ctr_hw_bridge.tracker_node import TrackerNode
    from ctr_policy.policy_node import PolicyNode
    from ctr_sim.sim_node import SimNode
    from ctr_teleop.path_node import PathNode

    tmp = tempfile.TemporaryDirectory()
    fg_rot, fg_t = Rotation.from_euler("xyz", [180.0, 0.0, 30.0], degrees=True), np.array([0.02, -0.01, -0.15])
    reg = f"{tmp.name}/reg.yaml"
    registration.save(registration.Registration(fg_rot.inv(), -fg_rot.inv().apply(fg_t)), reg)
    em = AuroraEmulator(SensorModel(noise_mm=args.noise_mm), base_to_tracker=(fg_rot, fg_t), seed=11,
                        rate=args.tracker_rate)
    pty = PtyEmulator(em, link=f"{tmp.name}/aurora")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    tracked = args.tip == "tracker"
    true_topic = "true_tip_pose" if tracked else "tip_pose"
    nodes = [
        SimNode(context=ctx, cli_args=["--ros-args", "-r", f"tip_pose:={true_topic}"], parameter_overrides=[
            Parameter("model", value=plant_model), Parameter("perturb", value=args.perturb),
            Parameter("perturb_seed", value=args.perturb_seed)]),
        *([TrackerNode(context=ctx, parameter_overrides=[Parameter("port", value=f"{tmp.name}/aurora"),
                                                         Parameter("rate", value=args.tracker_rate),
                                                         Parameter("registration_file", value=reg)])]
          if tracked else []),
        PolicyNode(context=ctx, parameter_overrides=[Parameter("policy", value=args.policy),
                                                     Parameter("mode", value=args.mode),
                                                     Parameter("rate", value=args.policy_rate),
                                                     Parameter("stability_guard", value=guard),
                                                     Parameter("tip_input", value=args.tip_input),
                                                     Parameter("tip_time_constant",
                                                               value=args.tip_time_constant)]),
    ]
    mon = rclpy.create_node("tracker_loop_monitor", context=ctx)
    nodes.append(mon)
    st: dict = {"true": None, "tracked": None, "target": None, "history": []}

    def on_true(m: PoseStamped) -> None:
        p, o = m.pose.position, m.pose.orientation
        em.set_tip((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
        st["true"] = np.array([p.x, p.y, p.z])
        st["history"].append((time.monotonic(), st["true"]))

    mon.create_subscription(PoseStamped, true_topic, on_true, 50)
    mon.create_subscription(PoseStamped, "tip_pose", lambda m: st.__setitem__(
        "tracked", np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])), 50)
    mon.create_subscription(PointStamped, "target", lambda m: st.__setitem__(
        "target", np.array([m.point.x, m.point.y, m.point.z])), 50)
    from diagnostic_msgs.msg import DiagnosticArray

    states: dict[str, int] = {}

    def on_diag(m: DiagnosticArray) -> None:
        for s in m.status:
            if s.name.endswith(": policy"):
                key = s.message.split(" (")[0][:120]
                states[key] = states.get(key, 0) + 1

    mon.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    pub = mon.create_publisher(PointStamped, "target", 10)
    for n in nodes:
        ex.add_node(n)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.002)

    def send(p: np.ndarray) -> None:
        msg = PointStamped()
        msg.header.frame_id = "ctr_base"
        msg.header.stamp = mon.get_clock().now().to_msg()
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
        pub.publish(msg)

    try:
        spin(2.0)
        if st["tracked"] is None:
            raise SystemExit("no tracked tip_pose from tracker_node")
        targets = plant_targets(RigOptions(perturb=args.perturb, perturb_seed=args.perturb_seed), args.targets, 7)
        policy = nodes[-2]
        final, held = [], 0
        for k, tgt in enumerate(targets):
            limited = policy.limited_commands
            send(tgt)
            t0 = time.monotonic()
            spin(args.settle)
            window = [p for t, p in st["history"] if t > t0 + args.settle - 0.25]
            final.append(float(np.mean([np.linalg.norm(p - tgt) for p in window])))
            first = next((t - t0 for t, p in st["history"] if t > t0 and np.linalg.norm(p - tgt) < 1e-3), None)
            guarded = policy.limited_commands - limited
            held += bool(guarded) and final[-1] >= 1e-3
            if args.verbose:
                print(f"  target {k}: {final[-1] * 1e3:.3f} mm, first < 1 mm after "
                      f"{'never' if first is None else f'{first:.2f} s'}, {guarded} commands cut by the guard",
                      flush=True)
            del st["history"][:-50]
        err = np.array(final) * 1e3
        source = (f"tracker {args.tracker_rate:g} Hz σ {args.noise_mm:g} mm/axis" if tracked
                  else "baseline: the simulator's exact tip")
        print(f"bench/tracker_loop.py — policy {args.policy}, mode {args.mode} at {args.policy_rate:g} Hz, "
              f"tip_input {args.tip_input} (time constant {args.tip_time_constant:g} s), stability guard "
              f"{'on' if guard else 'off'}; plant {plant_model} ±{args.perturb:g} (seed {args.perturb_seed}); "
              f"{source}; true-tip errors")
        print(f"  targeting: {np.mean(err < 1.0) * 100:.1f} % < 1 mm (bar >= 99 %), median {np.median(err):.3f} mm, "
              f"p95 {np.percentile(err, 95):.3f} mm, max {err.max():.3f} mm over {len(err)} targets, "
              f"{args.settle:g} s each" + (f"; the guard cut commands on {held} of the missed" if guard else ""))
        print("  policy states reported:", "; ".join(f"{k} ({v})" for k, v in states.items()))
        for name in [s for s in args.paths.split(",") if s]:
            path_node = PathNode(context=ctx, parameter_overrides=[
                Parameter("path", value=name), Parameter("speed", value=args.speed),
                Parameter("start_delay", value=0.5)])
            send(path_node.path.at(0.0))
            spin(args.settle)  # reach the start
            ex.add_node(path_node)
            true_err, tracked_err, last = [], [], None
            end = time.monotonic() + 0.5 + path_node.path.duration + 30.0
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.002)
                t = path_node.elapsed()
                if t > path_node.path.duration:
                    break
                if t < 0 or st["target"] is None or st["true"] is None:
                    continue
                if last is None or not np.array_equal(last, st["target"]):
                    last = st["target"].copy()
                    true_err.append(np.linalg.norm(st["true"] - last))
                    tracked_err.append(np.linalg.norm(st["tracked"] - last))
            ex.remove_node(path_node)
            path_node.destroy_node()
            e = np.array(true_err) * 1e3
            print(f"  {name}: mean tracking error {e.mean():.3f} mm (bar <= 0.5), max {e.max():.3f} mm over {len(e)} "
                  f"targets (vs the tracked tip: mean {np.mean(tracked_err) * 1e3:.3f} mm)")
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        pty.close()
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
