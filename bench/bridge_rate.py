"""Bench: command rate, latency, convergence and look-ahead of the GRBL bridge (emulated rig).

Starts two GRBL emulators on pseudo-terminals and the bridge node in-process (spun as
``bridge_node`` spins it), homes and arms, then measures:

1. a smooth feasible trajectory streamed on ``joint_commands`` at 50 Hz for 30 s (``--seconds``):
   commands and lines per second;
2. the latency from publishing a step command to (a) the emulator planning it and (b)
   ``joint_states`` showing the motion;
3. convergence: after 2 s of far-apart targets at 50 Hz, a new target streamed continuously;
   the time until the emulated carriages are there, against the time its travel needs
   (bar: at most travel + 0.5 s; before the bounded look-ahead it was not reached in 90 s);
4. the motion that outlives a dead bridge: heading for a far target, the bridge's board threads
   stop without a word (as after SIGKILL); how long the carriages keep moving.

Prints the figures; exits 1 on a buffer overrun or a missed convergence bar.
"""

from __future__ import annotations

import os

os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))

import argparse
import math
import statistics
import sys
import tempfile
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ctr_description.loader import load_robot
from ctr_description.node_runtime import use_loopback
from ctr_hw_bridge.bridge_node import BridgeNode, BridgeSpinner
from ctr_hw_bridge.grbl_emulator import GrblEmulator, PtyEmulator
from ctr_hw_bridge.grbl_protocol import RigMapping


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--status-rate", type=float, default=10.0)
    ap.add_argument("--stream-window", type=float, default=0.1, help="the bridge's block shaper window (s); 0 = off")
    args = ap.parse_args()
    robot = load_robot("rig_3tube")
    mapping = RigMapping(robot)
    tmp = tempfile.mkdtemp(prefix="bridge_rate_")
    emus = {}
    for b in ("translation", "rotation"):
        s = mapping.expected_settings(b)
        s[24] = 600.0
        s[26] = 10
        emus[b] = PtyEmulator(GrblEmulator(s, switch_distance=(3.0, 3.0, 3.0), rotary=b == "rotation"),
                              link=f"{tmp}/{b}")
    use_loopback()  # before rclpy.init: DDS on 127.0.0.1 only (the Fast DDS loopback profile)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    params = [Parameter("translation_port", value=f"{tmp}/translation"),
              Parameter("rotation_port", value=f"{tmp}/rotation"), Parameter("banner_timeout", value=0.3),
              Parameter("status_rate", value=args.status_rate), Parameter("stream_window", value=args.stream_window),
              # the emulators power up 3 mm below the switches: a pose GRBL's Z-first homing keeps
              Parameter("allow_unverified_homing", value=True)]
    bridge = BridgeNode(context=ctx, parameter_overrides=params)
    spinner = BridgeSpinner(bridge).start()
    client = Node("bridge_rate_bench", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(client)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    states: list[tuple[float, np.ndarray]] = []
    client.create_subscription(JointState, "joint_states",
                               lambda m: states.append((time.monotonic(), np.array(m.position))), 50)
    pub = client.create_publisher(JointState, "joint_commands", 50)

    def call(name, srv, req):
        c = client.create_client(srv, name)
        c.wait_for_service(timeout_sec=10)
        fut = c.call_async(req)
        end = time.monotonic() + 30
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.01)
        return fut.result()

    def publish(q):
        m = JointState()
        m.name = list(robot.joint_names)
        m.position = [float(v) for v in q]
        pub.publish(m)

    try:
        while not all(b.connected for b in bridge.boards.values()):
            time.sleep(0.05)
        print("home:", call("home", Trigger, Trigger.Request()).message)
        print("arm:", call("arm", SetBool, SetBool.Request(data=True)).message)
        q0 = np.array([0.060 - robot.lengths[0], 0.030 - robot.lengths[1], 0.012 - robot.lengths[2], 0, 0, 0])
        t0 = time.monotonic()
        while time.monotonic() - t0 < 8.0:
            publish(q0)
            time.sleep(1.0 / args.rate)
        amp = np.array([0.004, 0.003, 0.002, 0.5, 0.4, 0.3])
        sent0 = {b: c.lines_sent for b, c in bridge.boards.items()}
        n = 0
        t_start = time.monotonic()
        while time.monotonic() - t_start < args.seconds:
            t = time.monotonic() - t_start
            publish(q0 + amp * np.sin(2 * math.pi * 0.2 * t) * min(1.0, t))
            n += 1
            time.sleep(max(0.0, t_start + n / args.rate - time.monotonic()))
        dur = time.monotonic() - t_start
        lines = {b: c.lines_sent - sent0[b] for b, c in bridge.boards.items()}
        print(f"command stream: {n / dur:.1f} commands/s published for {dur:.1f} s; "
              + ", ".join(f"{b} board {v / dur:.1f} lines/s" for b, v in lines.items()))
        # latency: from rest, a small step; time to first motion in the emulator and in joint_states
        lat_emu, lat_js = [], []
        q = q0.copy()
        for k in range(10):
            t_rest = time.monotonic()
            while time.monotonic() - t_rest < 0.6:
                publish(q)
                time.sleep(1.0 / args.rate)
            q = q.copy()
            q[0] += 0.001 * (1 if k % 2 == 0 else -1)
            em = emus["translation"].emulator
            n_log = len(em.motion_log)
            before = states[-1][1][0] if states else math.nan
            t_cmd = time.monotonic()
            publish(q)
            seen_emu = seen_js = None
            while time.monotonic() - t_cmd < 1.0 and (seen_emu is None or seen_js is None):
                if seen_emu is None and len(em.motion_log) > n_log:
                    seen_emu = em.motion_log[n_log][0] - t_cmd
                if seen_js is None and states and states[-1][0] > t_cmd and abs(states[-1][1][0] - before) > 2e-6:
                    seen_js = states[-1][0] - t_cmd
                publish(q)
                time.sleep(0.002)
            if seen_emu is not None:
                lat_emu.append(seen_emu * 1e3)
            if seen_js is not None:
                lat_js.append(seen_js * 1e3)
        print(f"command-to-motion latency (to the emulator's planner): median {statistics.median(lat_emu):.1f} ms, "
              f"max {max(lat_emu):.1f} ms (n={len(lat_emu)})")
        print(f"command-to-joint_states latency (status poll {args.status_rate:g} Hz): median "
              f"{statistics.median(lat_js):.1f} ms, max {max(lat_js):.1f} ms (n={len(lat_js)})")
        over = {b: p.emulator.overruns for b, p in emus.items()}
        print(f"receive-buffer overruns: {over}; max bytes buffered: "
              f"{ {b: p.emulator.max_rx_used for b, p in emus.items()} }; max in flight: "
              f"{ {b: c.max_bytes_in_flight for b, c in bridge.boards.items()} }")
        excess = convergence(bridge, emus, publish, robot, args.rate)
        outlived = after_death(bridge, emus, publish, robot, args.rate)
        print(f"motion after the bridge died: {outlived:.2f} s (look-ahead "
              f"{bridge.boards['translation'].horizon:.2f} s, then GRBL's deceleration)")
        return 1 if any(over.values()) or excess > 0.5 else 0
    finally:
        bridge.shutting_down = True
        for b in bridge.boards.values():
            b.shutdown()
        for p in emus.values():
            p.close()
        spinner.stop()
        ex.shutdown()
        bridge.destroy_node()
        client.destroy_node()
        rclpy.shutdown(context=ctx)


def physical(emus, mapping) -> np.ndarray:
    """The emulated carriages' joint positions (machine 0 = the switch = the homed origin)."""
    q = np.zeros(len(mapping.joints))
    for b, pe in emus.items():
        phys = pe.emulator.physical_position()
        for j in mapping.board_joints(b):
            q[j.index] = j.to_joint(phys["XYZ".index(j.axis)])
    return q


def far_targets(robot) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([0.060, 0.030, 0.012]) - robot.lengths
    b = a + np.array([0.035, 0.015, 0.008])
    return np.r_[a, 0.0, 0.0, 0.0], np.r_[b, 3.0, -3.0, 2.0]


def convergence(bridge, emus, publish, robot, rate: float, trials: int = 4) -> float:
    """Item 3 of the module docstring; returns the worst time beyond the travel time (s)."""
    mapping = bridge.mapping
    steps = np.array(mapping.steps())
    a, b = far_targets(robot)
    worst = -math.inf
    for k in range(trials):
        for i in range(int(2.0 * rate)):  # 2 s of far-apart targets
            publish(b if i % 2 == 0 else a)
            time.sleep(1.0 / rate)
        final = a + (b - a) * (0.25 + 0.5 * (k % 2))
        q_now = physical(emus, mapping)
        travel = bridge.core.plan(final, q_now).duration
        t0 = time.monotonic()
        reached = None
        while time.monotonic() - t0 < travel + 20.0:
            publish(final)
            if np.all(np.abs(physical(emus, mapping) - final) <= 2 * steps):
                reached = time.monotonic() - t0
                break
            time.sleep(1.0 / rate)
        took = reached if reached is not None else math.inf
        worst = max(worst, took - travel)
        print(f"convergence after a 2 s burst of far targets: {took:.2f} s for a {travel:.2f} s travel "
              f"(+{took - travel:.2f} s; bar +0.5 s)")
    return worst


def after_death(bridge, emus, publish, robot, rate: float) -> float:
    """Item 4 of the module docstring: seconds the carriages move after the bridge goes silent."""
    a, b = far_targets(robot)
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        publish(a)
        time.sleep(1.0 / rate)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        publish(b)
        time.sleep(1.0 / rate)
    for client in bridge.boards.values():
        client._stop.set()
        client._thread.join()
    t_dead = time.monotonic()
    while any(pe.emulator.moving for pe in emus.values()) and time.monotonic() - t_dead < 30.0:
        time.sleep(0.005)
    return time.monotonic() - t_dead


if __name__ == "__main__":
    sys.exit(main())
