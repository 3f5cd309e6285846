"""`ctr-robot`: inspect robot descriptions (tube table, joint limits, reachable-workspace extent)."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ctr_description import RobotDescriptionError, constraints, list_robots, load_robot

from .kinematics import MODELS, make_model


def show(name: str, model_name: str = "constant_curvature", samples: int = 200_000, seed: int = 0) -> str:
    """Human-readable summary of a robot (lengths in mm, angles in degrees, as labelled)."""
    robot = load_robot(name)
    lines = [f"robot {robot.name}  ({robot.source})", robot.description, ""]
    lines.append(f"{'tube':<8}{'L mm':>9}{'Lc mm':>9}{'ID mm':>8}{'OD mm':>8}{'E GPa':>8}{'G GPa':>8}"
                 f"{'kappa 1/m':>11}{'EI N·m²':>11}")
    for i, t in enumerate(robot.tubes):
        lines.append(f"{i + 1:<2}{t.name:<6}{t.length * 1e3:9.2f}{t.curved_length * 1e3:9.2f}"
                     f"{t.inner_diameter * 1e3:8.2f}{t.outer_diameter * 1e3:8.2f}{t.youngs_modulus / 1e9:8.1f}"
                     f"{t.shear_modulus / 1e9:8.1f}{t.precurvature:11.2f}{t.bending_stiffness:11.3e}")
    lo, hi, _, _ = constraints.translation_bounds(robot)
    lines += ["", "joint limits (exposed length L_i + beta_i, effective after the chain constraints):"]
    for i in range(robot.n_tubes):
        rot = robot.limits.rotation[i]
        rtxt = "unbounded" if rot is None else f"[{np.degrees(rot[0]):.1f}, {np.degrees(rot[1]):.1f}] deg"
        lines.append(f"  tube{i + 1}: exposed [{lo[i] * 1e3:.2f}, {hi[i] * 1e3:.2f}] mm, "
                     f"beta [{(lo[i] - robot.lengths[i]) * 1e3:.2f}, {(hi[i] - robot.lengths[i]) * 1e3:.2f}] mm, "
                     f"rotation {rtxt}")
    lines.append(f"  min tip gap {robot.limits.min_tip_gap * 1e3:.2f} mm, "
                 f"min carriage gap {robot.limits.min_carriage_gap * 1e3:.2f} mm")
    if robot.calibration is not None:
        c = robot.calibration
        lines.append("calibration: home offset " + ", ".join(f"{v * 1e3:.2f}" for v in c.home_offset)
                     + " mm; max retraction " + ", ".join(f"{v * 1e3:.1f}" for v in c.max_retraction) + " mm")
    model = make_model(model_name, robot)
    q = constraints.sample(robot, samples, np.random.default_rng(seed))
    p = model.tip_position(q) * 1e3
    r = np.hypot(p[:, 0], p[:, 1])
    lines += ["", f"reachable workspace ({model.name}, {samples} uniform feasible samples), mm:"]
    for k, axis in enumerate("xyz"):
        lines.append(f"  {axis}: [{p[:, k].min():8.2f}, {p[:, k].max():8.2f}]")
    lines.append(f"  radial distance from the insertion axis: max {r.max():.2f}")
    idx = np.random.default_rng(seed + 1).integers(0, samples, (2, 20000))
    lines.append(f"  median distance between two random reachable points: "
                 f"{np.median(np.linalg.norm(p[idx[0]] - p[idx[1]], axis=1)):.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ctr-robot", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="list the built-in robots")
    s = sub.add_parser("show", help="print a robot's tubes, limits and workspace extent")
    s.add_argument("name", help="built-in robot name or path to a YAML description")
    s.add_argument("--model", default="constant_curvature", choices=sorted(MODELS))
    s.add_argument("--samples", type=int, default=200_000)
    args = ap.parse_args(argv)
    if args.cmd == "list":
        print("\n".join(list_robots()))
        return 0
    try:
        print(show(args.name, args.model, args.samples))
    except RobotDescriptionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
