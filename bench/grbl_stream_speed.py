"""Bench: how fast a GRBL board follows a stream of set-points that lead its reported position.

The policy node commands, every 10 ms, the measured joints plus the controller's step (at most the
thesis' 1 mm); the bridge sends each command as one G1 block from where the queued motion ends.
This bench feeds the translation board's emulator (`GrblEmulator`, GRBL 1.1h planner with junction
deviation ``$11`` and acceleration ``$120``) exactly such a stream on a fake clock: every 10 ms a
target `lead` mm ahead of its position as reported `latency` s earlier, along X, with Gaussian
`jitter` (mm) across it on Y and Z, as a controller's steps jitter under tip noise. It prints the
carriage's mean speed along X after the first second, against the board's 10 mm/s.

`--window W` puts the bridge's `BlockShaper` (``block_shaping.py``, the board client's rule) in
front of the board: targets that would turn the queued path by more than `--max-turn` rad are
merged over at most W seconds; W = 0 sends every target as it comes (the bridge before the
shaper). Run: ``.venv/bin/python bench/grbl_stream_speed.py [--seconds 4] [--window 0 0.1]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from ctr_description.loader import load_robot
from ctr_hw_bridge.block_shaping import BlockShaper
from ctr_hw_bridge.bridge import BoardTarget
from ctr_hw_bridge.grbl_emulator import GrblEmulator
from ctr_hw_bridge.grbl_protocol import RigMapping

TICK = 1e-3  # the emulator's clock step (s)
PERIOD = 0.01  # the policy node's command period (s)
FEED = 600.0  # mm/min: the rig's $110


def follow_speed(lead: float, jitter: float, latency: float, window: float = 0.0, max_turn: float = 0.1,
                 seconds: float = 4.0, seed: int = 0) -> float:
    """Mean speed (mm/s) along X of the translation board fed the stream described in the module doc."""
    clock = [0.0]
    emu = GrblEmulator(RigMapping(load_robot("rig_3tube")).expected_settings("translation"), clock=lambda: clock[0])
    emu.receive(b"$X\n")
    emu.receive(b"G1 X-60 Y-20 Z-20 F600\n")  # away from the switches, so that jitter stays inside travel
    while emu.moving or clock[0] < 0.1:
        clock[0] += PERIOD
        emu.update()
    emu.take_output()
    rng = np.random.default_rng(seed)
    t0, sent, history = clock[0], np.array(emu.pos), []  # history: (time, position) per tick
    shaper, half = BlockShaper(window, max_turn), {a: 0.5 / 400.0 for a in "XYZ"}
    per_command, lag = round(PERIOD / TICK), round(latency / TICK)
    while clock[0] < t0 + seconds:
        emu.update()
        history.append((clock[0], np.array(emu.pos)))
        if len(history) % per_command == 0:
            reading = history[max(0, len(history) - 1 - lag)][1]
            target = reading + np.r_[-lead, rng.normal(0.0, jitter, 2)]
            shaper.submit(BoardTarget(dict(zip("XYZ", target, strict=True)), FEED, 4, np.zeros(6), half), clock[0])
        queued = np.linalg.norm(sent - np.array(emu.pos)) / (FEED / 60.0) if emu.planner else 0.0
        goal = shaper.goal(dict(zip("XYZ", sent, strict=True)), queued, clock[0])
        if goal is not None and len(emu.planner) < 15 and len(emu.rx) < 80:
            g = np.array([goal.axes[a] for a in "XYZ"])
            emu.receive(f"G1 X{g[0]:.4f} Y{g[1]:.4f} Z{g[2]:.4f} F{FEED:g}\n".encode())
            sent = g
        emu.take_output()
        clock[0] += TICK
    t = np.array([h[0] for h in history])
    x = np.array([h[1][0] for h in history])
    late = t > t0 + 1.0
    return float(abs(x[late][-1] - x[late][0]) / (t[late][-1] - t[late][0]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--window", type=float, nargs="+", default=[0.0, 0.1], help="shaper windows to compare (s)")
    ap.add_argument("--max-turn", type=float, default=0.1, help="shaper's largest turn sent at once (rad)")
    args = ap.parse_args()
    print("speed along the path, mm/s of the board's 10, per shaper window (s)")
    print("lead mm  jitter mm  latency s  " + "  ".join(f"W={w:<5g}" for w in args.window))
    for lead in (1.0, 3.0):
        for jitter in (0.0, 0.05, 0.2):
            for latency in (0.0, 0.1):
                v = [follow_speed(lead, jitter, latency, w, args.max_turn, args.seconds) for w in args.window]
                print(f"{lead:7.1f}  {jitter:9.2f}  {latency:9.2f}  " + "  ".join(f"{x:7.2f}" for x in v))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
