"""The closed-loop teleoperation bar with every node in its own process, as `sim_teleop.launch.py` runs them.

`ctr-demo` (and bench/teleop_loop.py) spin the simulated robot, the policy node and the path node in one
process with one executor. Deployed, `ros2 launch ctr_description sim_teleop.launch.py` starts `sim_node`,
`policy_node` and `path_node` as three processes, each spinning its node on run_node's executor
(`CTR_EXECUTOR`: single by default, or events), with the launch file's parameter files (sim.yaml, policy.yaml,
teleop.yaml) and `model:=cosserat`. This bench starts the same three executables the same way (there is no
`launch` wheel here), one path node per path after the policy has reached the path's first point, and measures
from outside over DDS what the demo measures inside: mean / max tracking error (target vs the measured tip at
each new target; per run a CSV trace per path and a PNG of the error along it, under --logs), the command rate
while the path runs, the wait from each target to the next command (both as they arrive at the bench's
monitor: every target counts, also those the policy node never saw), the policy node's own
target-to-command latency p50 / p99 and its compute time (its own
`/diagnostics`, with its longest tick and the ticks over 5 periods: a hybrid's plan), and the simulated
tubes' snaps (the sim node's `/diagnostics`).

Run: [CTR_EXECUTOR=events] .venv/bin/python bench/teleop_processes.py [--model cosserat|constant_curvature]
[--paths circle,line] [--speed 0.005] [--runs 1] [--policy-param NAME:=VALUE ...]
[--sim-param NAME:=VALUE ...]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = ROOT / "ctr_description" / "config"


def node_command(executable: str, name: str, params_file: str, **params: object) -> list[str]:
    """The command line `launch_ros` builds for one node: its name, its parameter file, then overrides."""
    cmd = [str(BIN / executable), "--ros-args", "-r", f"__node:={name}", "--params-file", str(CONFIG / params_file)]
    for key, value in params.items():
        cmd += ["-p", f"{key}:={value}"]
    return cmd


class Monitor:
    """A node in this process: the tip, the target stream, command counts and the nodes' diagnostics."""

    def __init__(self, ctx, tip_topic: str = "tip_pose"):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node("ctr_bench_monitor", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.tip: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.target_count = 0
        self.commands = 0
        self.target_times: list[float] = []  # when each target and each command arrived here (monotonic)
        self.command_times: list[float] = []
        self.diag: dict[str, dict[str, str]] = {}
        # (arrival time, target, the newest tip then) at each new target: sampled in the callback, so that the
        # monitor never polls (polling every 2 ms took a third of a core from the nodes it measures)
        self.samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        n = self.node
        n.create_subscription(PoseStamped, tip_topic, self._on_tip, 10)
        n.create_subscription(PointStamped, "target", self._on_target, 100)
        n.create_subscription(JointState, "joint_commands", self._on_command, 100)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.pub = n.create_publisher(PointStamped, "target", 10)
        self.msg = PointStamped()
        self.msg.header.frame_id = "ctr_base"

    def _on_tip(self, m) -> None:
        self.tip = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])

    def _on_target(self, m) -> None:
        target = np.array([m.point.x, m.point.y, m.point.z])
        now = time.monotonic()
        if self.tip is not None and (self.target is None or not np.array_equal(target, self.target)):
            self.samples.append((now, target, self.tip.copy()))
        self.target = target
        self.target_count += 1
        self.target_times.append(now)

    def _on_command(self, _m) -> None:
        self.commands += 1
        self.command_times.append(time.monotonic())

    def _on_diag(self, m) -> None:
        for st in m.status:
            self.diag[st.name.split(":")[0]] = {kv.key: kv.value for kv in st.values}

    def spin(self, seconds: float) -> None:
        """Handle callbacks for `seconds` (each spin_once returns after one callback, or at the timeout)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0.0:
            self.ex.spin_once(timeout_sec=min(left, 0.05))

    def send(self, point: np.ndarray) -> None:
        self.msg.header.stamp = self.node.get_clock().now().to_msg()
        self.msg.point.x, self.msg.point.y, self.msg.point.z = (float(v) for v in point)
        self.pub.publish(self.msg)


def reach(mon: Monitor, point: np.ndarray, timeout: float, tolerance: float = 1e-3) -> float:
    """Send `point` as the target until the measured tip has been within `tolerance` of it for 0.3 s."""
    t0 = time.monotonic()
    inside_since = None
    while time.monotonic() - t0 < timeout:
        mon.send(point)
        mon.spin(0.05)
        near = mon.tip is not None and np.linalg.norm(mon.tip - point) < tolerance
        inside_since = (inside_since or time.monotonic()) if near else None
        if inside_since is not None and time.monotonic() - inside_since > 0.3:
            return time.monotonic() - t0
    raise RuntimeError(f"the policy did not reach the path's start {np.round(point * 1e3, 2).tolist()} mm "
                       f"within {timeout:.0f} s")


def follow(mon: Monitor, proc: subprocess.Popen, duration: float, start: np.ndarray) -> dict:
    """The tracking error at each new target of a path that moves away from `start`, for its duration: the
    target against the newest measured tip when it arrived (Monitor.samples)."""
    deadline = time.monotonic() + duration + 30.0
    t_start = None
    first = len(mon.samples)
    while time.monotonic() < deadline:
        mon.spin(0.02)
        if proc.poll() is not None:
            raise RuntimeError(f"path_node exited with {proc.returncode}")
        if t_start is None:
            moved = [t for t, target, _ in mon.samples[first:] if np.linalg.norm(target - start) >= 1e-9]
            if not moved:
                continue  # the path node still holds the first point (start_delay)
            t_start = moved[0]
        if time.monotonic() - t_start > duration:
            break
    if t_start is None:
        raise RuntimeError("the path never started")
    t_end = time.monotonic()
    rows = [(t, target, tip) for t, target, tip in mon.samples[first:] if t_start <= t <= t_start + duration]
    stamps = np.array([t - t_start for t, _, _ in rows])
    desired, achieved = np.array([r[1] for r in rows]), np.array([r[2] for r in rows])
    err = np.linalg.norm(desired - achieved, axis=1) * 1e3
    sent = np.array(mon.command_times)
    rate = np.count_nonzero((sent >= t_start) & (sent <= t_end)) / max(t_end - t_start, 1e-9)
    trace = np.column_stack([stamps, desired * 1e3, achieved * 1e3, err])
    return {"mean_error_mm": float(err.mean()), "max_error_mm": float(err.max()), "samples": len(err),
            "control_rate_hz": rate, "next_command_ms": next_command(mon, t_start, t_end), "trace": trace}


def next_command(mon: Monitor, t0: float, t1: float) -> np.ndarray:
    """For each target that arrived here in [t0, t1], the wait until the next command arrived (ms): what the
    policy node's own latency misses, the targets it never saw (superseded while a tick ran long)."""
    targets = np.array([t for t in mon.target_times if t0 <= t <= t1])
    commands = np.array(mon.command_times)
    k = np.searchsorted(commands, targets)
    ok = k < len(commands)
    return (commands[k[ok]] - targets[ok]) * 1e3


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_once(model: str, paths: list[str], speed: float, robot: str, log_dir: Path,
             policy_params: dict[str, str] | None = None, sim_params: dict[str, str] | None = None) -> dict:
    import rclpy

    from ctr_description import load_robot
    from ctr_teleop.path_node import make_path

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    # under sim_node tip noise the error is the true tip's (the noise alone averages 1.6 sigma)
    mon = Monitor(ctx, "true_tip_pose" if float((sim_params or {}).get("tip_noise", 0.0)) > 0 else "tip_pose")
    log_dir.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []

    def start(name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(log_dir / f"{name}.log", "w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())
        procs.append(p)
        return p

    out: dict = {}
    try:
        start("sim_node", node_command("sim_node", "ctr_sim", "sim.yaml", robot=robot, model=model,
                                       **(sim_params or {})))
        start("policy_node", node_command("policy_node", "ctr_policy", "policy.yaml", robot=robot, model=model,
                                          **(policy_params or {})))
        t0 = time.monotonic()
        while "ctr_policy" not in mon.diag or mon.tip is None:
            if time.monotonic() - t0 > 120:
                raise RuntimeError(f"the nodes did not come up within 120 s (logs in {log_dir})")
            if any(p.poll() is not None for p in procs):
                raise RuntimeError(f"a node exited at start-up (logs in {log_dir})")
            mon.spin(0.1)
        rob = load_robot(robot)
        for name in paths:
            path = make_path(name, speed, False, robot=rob, model=model)
            first = path.at(0.0)
            t_reach = reach(mon, first, timeout=60.0)
            proc = start(f"path_node_{name}", node_command("path_node", "ctr_path", "teleop.yaml", robot=robot,
                                                            model=model, path=name, speed=speed, start_delay=1.0,
                                                            wait_for_subscribers=2))
            r = follow(mon, proc, path.duration, first)
            r["start_reached_s"] = t_reach
            np.savetxt(log_dir / f"{name}_tracking.csv", r.pop("trace"), delimiter=",", fmt="%.5f",
                       header="t_s,target_x_mm,target_y_mm,target_z_mm,tip_x_mm,tip_y_mm,tip_z_mm,error_mm")
            out[name] = r
            stop(proc)
            procs.remove(proc)
        mon.spin(1.2)  # one more diagnostics period of both nodes
        gaps = np.concatenate([out[p].pop("next_command_ms") for p in paths])
        out["next_command_p99_ms"], out["next_command_max_ms"] = float(np.percentile(gaps, 99)), float(gaps.max())
        pol, sim = mon.diag.get("ctr_policy", {}), mon.diag.get("ctr_sim", {})
        out.update({k: float(pol.get(k, "nan")) for k in ("latency_p50_ms", "latency_p99_ms", "inference_mean_ms",
                                                          "inference_p99_ms", "inference_max_ms", "overruns")})
        out["snaps"] = int(sim.get("snaps", -1))
        out["mode"] = pol.get("mode", "?")
    finally:
        for p in procs:
            stop(p)
        mon.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return out


def plot_errors(log_dir: Path, paths: list[str]) -> Path:
    """Tracking error against time along each path (from the run's `<path>_tracking.csv`), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(paths), 1, figsize=(8, 2.6 * len(paths)), squeeze=False)
    for ax, name in zip(axes[:, 0], paths, strict=True):
        trace = np.loadtxt(log_dir / f"{name}_tracking.csv", delimiter=",", ndmin=2)
        ax.plot(trace[:, 0], trace[:, 7], lw=0.8)
        ax.axhline(0.5, color="k", ls=":", lw=0.8)
        ax.set(title=f"{name}: mean {trace[:, 7].mean():.3f} mm", xlabel="time along the path (s)",
               ylabel="target - tip (mm)")
    fig.tight_layout()
    out = log_dir / "tracking_error.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="cosserat", choices=("cosserat", "constant_curvature"))
    ap.add_argument("--paths", default="circle,line")
    ap.add_argument("--speed", type=float, default=0.005, help="path speed (m/s)")
    ap.add_argument("--robot", default="rig_3tube")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--logs", type=Path, default=Path("runs/bench_teleop_processes"))
    ap.add_argument("--policy-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a policy_node parameter over policy.yaml's (repeatable), e.g. plan_in_background:=false")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a sim_node parameter over sim.yaml's (repeatable), e.g. perturb:=0.2 (a plant that differs)")
    args = ap.parse_args()

    def overrides(items: list[str], flag: str) -> dict[str, str]:
        out = {}
        for item in items:
            name, sep, value = item.partition(":=")
            if not sep or not name:
                ap.error(f"{flag} wants NAME:=VALUE, got {item!r}")
            out[name] = value
        return out

    policy_params, sim_params = overrides(args.policy_param, "--policy-param"), overrides(args.sim_param, "--sim-param")
    from ctr_description.node_runtime import require_loopback, use_loopback

    use_loopback()  # DDS on this host only, unless the environment says otherwise
    require_loopback()
    paths = args.paths.split(",")
    print(f"bench/teleop_processes.py: sim_node, policy_node, path_node as processes; robot {args.robot}, model "
          f"{args.model}, {args.speed * 1e3:g} mm/s, {args.runs} run(s)"
          + "".join(f"; policy_node {k}:={v}" for k, v in policy_params.items())
          + "".join(f"; sim_node {k}:={v}" for k, v in sim_params.items()), flush=True)
    for i in range(args.runs):
        r = run_once(args.model, paths, args.speed, args.robot, args.logs / f"run{i}", policy_params, sim_params)
        cols = "; ".join(f"{p} {r[p]['mean_error_mm']:.3f} / {r[p]['max_error_mm']:.2f} mm, "
                         f"{r[p]['control_rate_hz']:.0f} Hz" for p in paths)
        ok = (all(r[p]["mean_error_mm"] <= 0.5 for p in paths) and r["latency_p99_ms"] <= 20.0 and r["snaps"] == 0)
        print(f"  run {i + 1} ({r['mode']}): {cols}; latency p50 / p99 {r['latency_p50_ms']:.2f} / "
              f"{r['latency_p99_ms']:.2f} ms; compute {r['inference_mean_ms']:.2f} ms mean, "
              f"{r['inference_max_ms']:.0f} ms max, {r['overruns']:.0f} ticks over 5 periods; target to next command "
              f"p99 {r['next_command_p99_ms']:.1f} / max {r['next_command_max_ms']:.0f} ms; {r['snaps']} snaps  "
              f"{'ok' if ok else 'MISSED'} (bars: mean <= 0.5 mm, p99 <= 20 ms, 0 snaps)", flush=True)
        print(f"    traces and plot: {plot_errors(args.logs / f'run{i}', paths)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
