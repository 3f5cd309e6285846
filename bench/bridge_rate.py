"""Bench: sustained command rate and command-to-motion latency of the GRBL bridge (emulated rig).

Starts two GRBL emulators on pseudo-terminals and the bridge node in-process, homes and arms,
streams a smooth feasible trajectory on ``joint_commands`` at 50 Hz for 30 s (``--seconds``),
then measures the latency from publishing a step command to (a) the emulator starting to move
and (b) ``joint_states`` showing the motion. Prints the figures; exits 1 on a buffer overrun.
"""

from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # before rclpy is imported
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
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ctr_description.loader import load_robot
from ctr_hw_bridge.bridge_node import BridgeNode
from ctr_hw_bridge.grbl_emulator import GrblEmulator, PtyEmulator
from ctr_hw_bridge.grbl_protocol import RigMapping


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--status-rate", type=float, default=10.0)
    args = ap.parse_args()
    robot = load_robot("rig_3tube")
    mapping = RigMapping(robot)
    tmp = tempfile.mkdtemp(prefix="bridge_rate_")
    emus = {}
    for b in ("translation", "rotation"):
        s = mapping.expected_settings(b)
        s[24] = 600.0
        emus[b] = PtyEmulator(GrblEmulator(s, switch_distance=(3.0, 3.0, 3.0)), link=f"{tmp}/{b}")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = MultiThreadedExecutor(num_threads=4, context=ctx)
    params = [Parameter("translation_port", value=f"{tmp}/translation"),
              Parameter("rotation_port", value=f"{tmp}/rotation"), Parameter("banner_timeout", value=0.3),
              Parameter("status_rate", value=args.status_rate)]
    bridge = BridgeNode(context=ctx, parameter_overrides=params)
    client = Node("bridge_rate_bench", context=ctx)
    ex.add_node(bridge)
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
        return 1 if any(over.values()) else 0
    finally:
        bridge.shutting_down = True
        for b in bridge.boards.values():
            b.shutdown()
        for p in emus.values():
            p.close()
        ex.shutdown()
        bridge.destroy_node()
        client.destroy_node()
        rclpy.shutdown(context=ctx)


if __name__ == "__main__":
    sys.exit(main())
