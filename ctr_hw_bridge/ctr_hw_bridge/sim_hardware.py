"""The rig chain on one machine: GRBL emulators + Aurora emulator + a simulated plant under the real nodes.

``ctr-sim-hardware`` (``make demo-hardware``) and ``sim_hardware.launch.py`` start the same
processes, listed by `rig`:

* two ``grbl_emulator`` boards on pseudo-terminals (translation, rotation), configured as the rig's
  boards (``--robot``), a few millimetres below their switches at power-up;
* the plant: ``sim_node`` in namespace ``plant`` whose commands are the bridge's measured
  ``/joint_states`` (fast enough to follow them within a tick), with tube parameters perturbed
  (``perturb``/``perturb_seed``), publishing the true tip as ``/true_tip_pose``;
* ``aurora_emulator`` on a pseudo-terminal following ``/true_tip_pose`` with noise σ per axis, in
  the field generator's default placement (`EMULATOR_PLACEMENT`);
* the rig's nodes as ``hardware.launch.py tracker:=true`` starts them: ``bridge_node`` on the two
  boards, ``tracker_node`` on the Aurora (registration file matching the placement), ``policy_node``
  closing the loop on the tracked ``/tip_pose``.

`run` starts them as processes, homes and arms the bridge through its services, optionally calibrates
(``--calibrate``: policy_node's ``calibrate`` service, a sweep through the bridge and the tracker,
then the tubes fitted to it), sends targets the plant can reach (its own forward kinematics of
random feasible poses) and measures the *true* tip's error; `main` prints it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctr_description import DEFAULT_ROBOT

# AuroraEmulator's default field-generator placement: p_tracker = p_base + (0, 0, -0.3) (identity rotation)
EMULATOR_PLACEMENT = (0.0, 0.0, -0.3)


@dataclass(frozen=True)
class Proc:
    """One process of the chain: a ROS node (parameters, remappings) or a plain executable (arguments)."""

    name: str
    package: str
    executable: str
    arguments: tuple[str, ...] = ()
    parameters: dict = field(default_factory=dict)
    remappings: tuple[tuple[str, str], ...] = ()
    namespace: str = ""
    ros: bool = True


@dataclass(frozen=True)
class RigOptions:
    """What the simulated rig is: robot, plant perturbation, tracker noise, controller, where the ptys go."""

    robot: str = DEFAULT_ROBOT
    model: str = "constant_curvature"
    perturb: float = 0.2
    perturb_seed: int = 1
    noise_mm: float = 0.25
    tracker_rate: float = 40.0
    policy: str = "shipped"
    mode: str = "hybrid"
    stability_guard: bool = True  # policy_node's Cosserat snap guard (conservative on a CC plant, which cannot snap)
    links: str = "/tmp/ctr_sim_hardware"
    calibrate: bool = False  # after homing and arming, policy_node's calibration sweep before the targets
    stream_window: float = 0.1  # bridge_node's block shaper window (s); 0 sends every command as it comes


def registration_file(links: str | Path) -> Path:
    """Write (once) the registration tracker -> ctr_base matching `EMULATOR_PLACEMENT`; its path."""
    from scipy.spatial.transform import Rotation

    from . import registration

    path = Path(links) / "emulator_registration.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    reg = registration.Registration(Rotation.identity(), -np.asarray(EMULATOR_PLACEMENT), source="emulator")
    registration.save(reg, path, note="the Aurora emulator's default field-generator placement")
    return path


def rig(o: RigOptions = RigOptions()) -> list[Proc]:
    """The processes of the simulated rig, emulators first."""
    links = Path(o.links)
    grbl = ("--switch-distance", "3", "--set", "24=600", "--set", "26=10")  # fast homing locate, 10 ms debounce
    return [
        *[Proc(f"grbl_{board}", "ctr_hw_bridge", "grbl_emulator",
               ("--link", str(links / f"grbl_{board}"), "--robot", o.robot, "--board", board, *grbl), ros=False)
          for board in ("translation", "rotation")],
        Proc("aurora_emulator", "ctr_hw_bridge", "aurora_emulator",
             ("--link", str(links / "aurora"), "--noise-mm", f"{o.noise_mm:g}", "--rate", f"{o.tracker_rate:g}",
              "--ros-topic", "/true_tip_pose"), ros=False),
        Proc("ctr_sim", "ctr_sim", "sim_node", namespace="plant",
             parameters={"robot": o.robot, "model": o.model, "perturb": o.perturb, "perturb_seed": o.perturb_seed,
                         "max_translation_speed": [1.0], "max_rotation_speed": [100.0]},
             remappings=(("joint_commands", "/joint_states"), ("tip_pose", "/true_tip_pose"))),
        Proc("ctr_hw_bridge", "ctr_hw_bridge", "bridge_node",
             parameters={"robot": o.robot, "translation_port": str(links / "grbl_translation"),
                         "rotation_port": str(links / "grbl_rotation"), "status_rate": 50.0,
                         "homing_timeout": 60.0, "allow_unverified_homing": True,
                         "stream_window": o.stream_window}),
        Proc("ctr_tracker", "ctr_hw_bridge", "tracker_node",
             parameters={"port": str(links / "aurora"), "rate": o.tracker_rate,
                         "registration_file": str(links / "emulator_registration.yaml")}),
        Proc("ctr_policy", "ctr_policy", "policy_node",
             parameters={"robot": o.robot, "model": o.model, "policy": o.policy, "mode": o.mode,
                         "stability_guard": o.stability_guard}),
    ]


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def command(p: Proc, bindir: str | Path | None = None) -> list[str]:
    """The command line of a process (its console script in `bindir`, default: next to this Python)."""
    exe = str(Path(bindir or Path(sys.executable).parent) / p.executable)
    if not p.ros:
        return [exe, *p.arguments]
    cmd = [exe, *p.arguments, "--ros-args"]
    if p.namespace:
        cmd += ["-r", f"__ns:=/{p.namespace.strip('/')}"]
    for a, b in p.remappings:
        cmd += ["-r", f"{a}:={b}"]
    for k, v in p.parameters.items():
        cmd += ["-p", f"{k}:={_value(v)}"]
    return cmd


class Chain:
    """The rig's processes, started in order (emulators' ptys awaited), stopped with SIGINT then SIGKILL."""

    def __init__(self, procs: Sequence[Proc], log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.procs = list(procs)
        self.log_dir = log_dir
        self.env = env
        self.running: list[tuple[Proc, subprocess.Popen]] = []
        self._logs: list = []

    def start(self, timeout: float = 20.0) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for p in self.procs:
            log = open(self.log_dir / f"{p.name}{'_' + p.namespace if p.namespace else ''}.log", "w")
            self._logs.append(log)
            self.running.append((p, subprocess.Popen(command(p), stdout=log, stderr=subprocess.STDOUT,
                                                     env=self.env, start_new_session=True)))
            link = p.arguments[p.arguments.index("--link") + 1] if "--link" in p.arguments else None
            end = time.monotonic() + timeout
            while link and not os.path.exists(link):
                if time.monotonic() > end or self.running[-1][1].poll() is not None:
                    raise RuntimeError(f"{p.name} did not open its pseudo-terminal {link} (log: {log.name})")
                time.sleep(0.05)

    def dead(self) -> list[str]:
        """Names of processes that have exited."""
        return [p.name for p, h in self.running if h.poll() is not None]

    def stop(self) -> None:
        for p, h in reversed(self.running):
            if h.poll() is None:  # the emulators serve until SIGTERM, the nodes stop on SIGINT
                h.send_signal(signal.SIGINT if p.ros else signal.SIGTERM)
        end = time.monotonic() + 8.0
        for _, h in reversed(self.running):
            try:
                h.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                h.kill()
                h.wait()
        self.running.clear()
        for f in self._logs:
            f.close()
        self._logs.clear()


def plant_targets(o: RigOptions, n: int, seed: int = 0) -> np.ndarray:
    """`n` tips the perturbed plant reaches: its forward kinematics of random feasible poses (m)."""
    from ctr_description import constraints, load_robot
    from ctr_sim.kinematics import make_model
    from ctr_sim.plant import perturbed_robot

    robot = load_robot(o.robot)
    q = constraints.sample(robot, n, np.random.default_rng(seed))
    return make_model(o.model, perturbed_robot(robot, o.perturb_seed, o.perturb)).tip_position(q)


def run(o: RigOptions, targets: np.ndarray, *, settle: float = 8.0, tolerance: float = 1e-3,
        log_dir: Path | None = None, quiet: bool = False) -> dict:
    """Start the chain, home and arm, send each target, measure the true tip; returns the figures (m, s)."""
    from ctr_description.node_runtime import loopback_env, require_loopback, use_loopback

    use_loopback()
    require_loopback()
    env = dict(os.environ, **loopback_env(require=True))
    registration_file(o.links)
    log_dir = log_dir or Path(o.links) / "logs"
    chain = Chain(rig(o), log_dir, env)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from std_srvs.srv import SetBool, Trigger

    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    out: dict = {"targets": [], "final_error": [], "time_to_1mm": [], "tracked_error": [], "traces": []}
    rclpy.init()
    node = rclpy.create_node("ctr_sim_hardware")
    true_tip: list[tuple[float, np.ndarray]] = []
    tracked: list[tuple[float, np.ndarray]] = []

    def keep(buf):
        def cb(m: PoseStamped) -> None:
            p = m.pose.position
            buf.append((time.monotonic(), np.array([p.x, p.y, p.z])))
            if len(buf) > 20000:
                del buf[:10000]
        return cb

    node.create_subscription(PoseStamped, "/true_tip_pose", keep(true_tip), 50)
    node.create_subscription(PoseStamped, "/tip_pose", keep(tracked), 50)
    policy_diag: dict = {}  # the policy node's latest diagnostics: message and key values

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name.startswith("ctr_policy"):
                policy_diag.update({v.key: v.value for v in st.values}, message=st.message)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    target_pub = node.create_publisher(PointStamped, "/target", 10)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.02)

    def call(srv_type, name: str, request, timeout: float) -> object:
        cli = node.create_client(srv_type, name)
        end = time.monotonic() + timeout
        while not cli.wait_for_service(timeout_sec=0.2):
            if time.monotonic() > end or chain.dead():
                raise RuntimeError(f"service {name} did not appear (exited: {chain.dead() or 'none'}; logs {log_dir})")
        fut = cli.call_async(request)
        while not fut.done():
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > end:
                raise RuntimeError(f"service {name} did not answer within {timeout:g} s (logs {log_dir})")
        return fut.result()

    try:
        t0 = time.monotonic()
        chain.start()
        say(f"started {len(chain.procs)} processes (logs in {log_dir})")
        end = time.monotonic() + 30.0
        r = call(Trigger, "/home", Trigger.Request(), 90.0)
        while not r.success and "not connected" in r.message and time.monotonic() < end:
            spin_for(0.5)  # the boards' banners and settings are still coming in
            r = call(Trigger, "/home", Trigger.Request(), 90.0)
        if not r.success:
            raise RuntimeError(f"homing failed: {r.message}")
        r = call(SetBool, "/arm", SetBool.Request(data=True), 10.0)
        if not r.success:
            raise RuntimeError(f"arming failed: {r.message}")
        out["startup_s"] = time.monotonic() - t0
        say(f"homed and armed in {out['startup_s']:.1f} s")
        # every link of the loop is up: the plant and the policy read the bridge, the policy takes targets
        end = time.monotonic() + 60.0
        while not (node.count_subscribers("/joint_states") >= 2 and node.count_subscribers("/target") >= 1
                   and node.count_publishers("/true_tip_pose") >= 1 and tracked):
            if time.monotonic() > end or chain.dead():
                raise RuntimeError(f"the loop did not come up (exited: {chain.dead() or 'none'}; "
                                   f"tracked tips: {len(tracked)}; logs {log_dir})")
            spin_for(0.2)
        spin_for(1.0)
        if o.calibrate:
            t_cal = time.monotonic()
            r = call(Trigger, "/calibrate", Trigger.Request(), 30.0)
            if not r.success:
                raise RuntimeError(f"calibration refused: {r.message}")
            say(f"calibrating: {r.message}")
            end = time.monotonic() + 300.0
            spin_for(1.5)
            while str(policy_diag.get("calibration", "")).startswith("sweep"):
                if time.monotonic() > end or chain.dead():
                    raise RuntimeError(f"the calibration sweep did not end (exited: {chain.dead() or 'none'}; "
                                       f"logs {log_dir})")
                spin_for(0.2)
            out["calibration"] = {"seconds": time.monotonic() - t_cal, "result": policy_diag.get("calibration"),
                                  "message": policy_diag.get("message", "")}
            say(f"calibrated in {out['calibration']['seconds']:.1f} s: {out['calibration']['result']} "
                f"({out['calibration']['message']})")
        for k, target in enumerate(np.asarray(targets, float)):
            msg = PointStamped()
            msg.header.frame_id = "ctr_base"
            msg.point.x, msg.point.y, msg.point.z = (float(v) for v in target)
            sent = time.monotonic()
            reached_at = None
            trace = []
            while time.monotonic() - sent < settle:
                msg.header.stamp = node.get_clock().now().to_msg()
                target_pub.publish(msg)
                spin_for(0.05)
                if true_tip:
                    trace.append((time.monotonic() - sent, float(np.linalg.norm(true_tip[-1][1] - target))))
                    if reached_at is None and trace[-1][1] < tolerance:
                        reached_at = trace[-1][0]
            out["traces"].append(trace)
            window = [p for t, p in true_tip if t > time.monotonic() - 0.5]
            final = float(np.mean([np.linalg.norm(p - target) for p in window])) if window else float("nan")
            trk = [p for t, p in tracked if t > time.monotonic() - 0.5]
            out["targets"].append(target.tolist())
            out["final_error"].append(final)
            out["tracked_error"].append(float(np.mean([np.linalg.norm(p - target) for p in trk])) if trk else np.nan)
            out["time_to_1mm"].append(reached_at if reached_at is not None else float("nan"))
            start = trace[0][1] if trace else float("nan")
            out.setdefault("initial_error", []).append(start)
            note = f" (< {tolerance * 1e3:g} mm at {reached_at:.2f} s)" if reached_at is not None else ""
            say(f"target {k + 1}/{len(targets)} {np.round(target * 1e3, 1).tolist()} mm: true tip error "
                f"{start * 1e3:.3f} -> {final * 1e3:.3f} mm after {settle:g} s{note}")
        out["dead"] = chain.dead()
        # the tracked tip against the true tip it measured (the latest true tip before each tracked one)
        if true_tip and tracked:
            tt = np.array([t for t, _ in true_tip])
            tp = np.array([p for _, p in true_tip])
            pairs = [(p, tp[i - 1]) for t, p in tracked if (i := int(np.searchsorted(tt, t))) > 0]
            out["tracked_vs_true"] = float(np.median([np.linalg.norm(a - b) for a, b in pairs])) if pairs else np.nan
    finally:
        chain.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    return out


def main(argv: list[str] | None = None) -> int:
    """``ctr-sim-hardware``: the rig chain on emulators; print each target's true-tip error."""
    ap = argparse.ArgumentParser(prog="ctr-sim-hardware", description=__doc__.split("\n\n")[0])
    ap.add_argument("--targets", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--settle", type=float, default=8.0, help="seconds per target")
    ap.add_argument("--perturb", type=float, default=0.2)
    ap.add_argument("--perturb-seed", type=int, default=1)
    ap.add_argument("--noise-mm", type=float, default=0.25)
    ap.add_argument("--policy", default="shipped")
    ap.add_argument("--mode", default="hybrid")
    ap.add_argument("--stability-guard", choices=("true", "false"), default="true",
                    help="policy_node's Cosserat snap guard")
    ap.add_argument("--links", default=None, help="folder for the pseudo-terminal links and logs (default: a temp dir)")
    ap.add_argument("--calibrate", action="store_true",
                    help="after homing and arming, run policy_node's calibration sweep before the targets")
    ap.add_argument("--stream-window", type=float, default=0.1,
                    help="bridge_node's block shaper window (s); 0 sends every command as it comes")
    args = ap.parse_args(argv)
    links = args.links or tempfile.mkdtemp(prefix="ctr_sim_hw_")
    o = RigOptions(perturb=args.perturb, perturb_seed=args.perturb_seed, noise_mm=args.noise_mm,
                   policy=args.policy, mode=args.mode, stability_guard=args.stability_guard == "true", links=links,
                   calibrate=args.calibrate, stream_window=args.stream_window)
    try:
        res = run(o, plant_targets(o, args.targets, args.seed), settle=args.settle)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        if not args.links:
            shutil.rmtree(links, ignore_errors=True)
    err = np.array(res["final_error"]) * 1e3
    print(f"true tip error: median {np.median(err):.3f} mm, max {err.max():.3f} mm, "
          f"{np.mean(err < 1.0) * 100:.0f} % < 1 mm over {len(err)} targets"
          + (f"; exited early: {', '.join(res['dead'])}" if res["dead"] else ""))
    print(f"tracked tip vs true tip: median {res.get('tracked_vs_true', np.nan) * 1e3:.3f} mm")
    return 0 if not res["dead"] else 1


__all__ = ["EMULATOR_PLACEMENT", "Chain", "Proc", "RigOptions", "command", "main", "plant_targets",
           "registration_file", "rig", "run"]

if __name__ == "__main__":
    raise SystemExit(main())
