"""Closed-loop teleoperation bars (issue 4): path following at 100 Hz, target-to-command latency, inference time.

Runs the real nodes over DDS (simulated robot, policy node with the shipped policy, path node) on
the circle and line, exactly as `make demo` does (by default the rig's Cosserat mechanics under the
hybrid; `--model constant_curvature` the thesis' own paths in closed loop), and prints the figures
against the bars: mean tracking error <= 0.5 mm on both paths, latency p99 <= 20 ms, inference
<= 0.2 ms per step (the closed-loop policy's bar; a Cosserat hybrid step solves the model) and snaps.
Run: .venv/bin/python bench/teleop_loop.py [--policy PATH] [--mode auto|closed_loop|hybrid]
[--model cosserat|constant_curvature] [--robot rcm_3tube] [--perturb 0.2 --perturb-seed S]
[--tip-noise SIGMA] [--online-calibration] [--calibrate]
(--perturb: sim_node's tubes differ from the controllers' within ±P, as on the rig; --online-calibration:
policy_node fits its tubes to the tracked tips as the robot moves.)
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ctr_policy.demo import run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--policy", default="shipped")
    ap.add_argument("--mode", default="auto")
    ap.add_argument("--model", default="cosserat", choices=("cosserat", "constant_curvature"))
    ap.add_argument("--robot", default="rig_3tube", help="rcm_3tube: the rig's tubes on an RCM base (issue 14)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_teleop"))
    ap.add_argument("--perturb", type=float, default=0.0, help="sim_node's tubes scaled within ±P (fraction)")
    ap.add_argument("--perturb-seed", type=int, default=0)
    ap.add_argument("--tip-noise", type=float, default=0.0, help="sd of sim_node's tip_pose, per axis (m)")
    ap.add_argument("--online-calibration", action="store_true", help="policy_node online_calibration:=true")
    ap.add_argument("--calibrate", action="store_true",
                    help="policy_node's calibration sweep (service calibrate) before the paths")
    args = ap.parse_args()
    sim_params = {"perturb": args.perturb, "perturb_seed": args.perturb_seed, "tip_noise": args.tip_noise}
    s = run(args.policy, args.mode, ("circle", "line"), out=args.out, quiet=True, robot=args.robot,
            model=args.model, sim_params=sim_params,
            policy_params={"online_calibration": True} if args.online_calibration else None, calibrate=args.calibrate)
    rows = [
        ("circle mean tracking error (mm)", s["circle"]["mean_error_mm"], 0.5),
        ("line mean tracking error (mm)", s["line"]["mean_error_mm"], 0.5),
        ("target-to-command latency p99 (ms)", s["latency_p99_ms"], 20.0),
        ("policy inference mean (ms/step)", s["inference_mean_ms"], 0.2),
        ("snaps (sim_node)", s["snaps"], 0),
    ]
    print(f"bench/teleop_loop.py — robot {args.robot}, model {args.model}, policy {args.policy}, mode {s['mode']}; "
          f"plant ±{args.perturb:g} (seed {args.perturb_seed}), tip σ {args.tip_noise * 1e3:g} mm, "
          f"online calibration {'on' if args.online_calibration else 'off'}"
          + (f"; calibration sweep {s['calibration']['seconds']:.1f} s: {s['calibration']['outcome']}"
             if args.calibrate else ""))
    for name, value, bar in rows:
        print(f"  {name:<38} {value:8.3f}   bar <= {bar:g}   {'ok' if value <= bar else 'MISSED'}")
    print(f"  circle max error {s['circle']['max_error_mm']:.3f} mm, line max {s['line']['max_error_mm']:.3f} mm; "
          f"control rate {s['circle']['control_rate_hz']:.1f} / {s['line']['control_rate_hz']:.1f} Hz; "
          f"latency p50 {s['latency_p50_ms']:.2f} ms; inference p99 {s['inference_p99_ms']:.3f} ms")
    print(f"  plot: {args.out / 'demo_paths.png'}")


if __name__ == "__main__":
    main()
