"""``ctr-calibrate BAG``: fit the robot description to a recorded session's joints and tracked tips.

    ctr-calibrate BAG [--robot rig_3tube] [--model constant_curvature]
                  [--fit precurvature,curved_length,stiffness_ratio,home_offset] [--holdout 0.25]
                  [--output robot.yaml] [--plot tips.png] [--truth-topic true_tip_pose]

Reads ``joint_states`` and the tracked ``tip_pose`` (in ``ctr_base``, from tracker_node) from a
rosbag2 bag, keeps the tips taken while the joints were still, fits the chosen parameters
(`calibration`), prints residuals before and after (training and held-out dwells), each estimate
with its standard uncertainty, writes the calibrated robot YAML (every node takes it as
``robot:=PATH``; it is checked with the loader before this exits) and a PNG of predicted vs
measured tips. With ``--truth-topic`` (a simulated plant's ground truth recorded alongside) it also
prints the errors against the true tips. Bad input: one ``error:`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ctr_description import RobotDescriptionError, load_robot
from ctr_description.node_params import DEFAULT_MODEL
from ctr_sim import calibration as cal
from ctr_sim.kinematics import MODELS

from .calibration_session import samples_from_bag


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="ctr-calibrate", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="rosbag2 bag directory (or .mcap file) with joint_states and tip_pose")
    ap.add_argument("--robot", default="rig_3tube", help="nominal robot: built-in name or YAML path")
    ap.add_argument("--model", default=DEFAULT_MODEL, choices=sorted(MODELS),
                    help=f"kinematic model to calibrate (default {DEFAULT_MODEL}, the nodes' default)")
    ap.add_argument("--fit", default=",".join(cal.DEFAULT_GROUPS),
                    help=f"comma-separated parameter groups ({', '.join(cal.GROUPS)})")
    ap.add_argument("--holdout", type=float, default=0.25, help="fraction of the dwells held out of the fit")
    ap.add_argument("--seed", type=int, default=0, help="seed of the held-out choice and of the extra starts")
    ap.add_argument("--output", "-o", default="robot_calibrated.yaml", help="calibrated robot YAML to write")
    ap.add_argument("--plot", default=None, help="PNG of predicted vs measured tips (default: OUTPUT with .png)")
    ap.add_argument("--joint-topic", default="joint_states")
    ap.add_argument("--tip-topic", default="tip_pose", help="tracked tip (PoseStamped in ctr_base)")
    ap.add_argument("--truth-topic", default=None, help="true tip topic, when recorded from a simulated plant")
    ap.add_argument("--window", type=float, default=0.15,
                    help="joints must be still this long (s) either side of a tracked tip for it to count")
    ap.add_argument("--loss", default="linear", choices=("linear", "soft_l1", "huber", "cauchy", "arctan"),
                    help="least_squares loss (a robust one discounts poses the model cannot follow)")
    ap.add_argument("--f-scale-mm", type=float, default=1.0, help="residual scale of a robust loss (mm)")
    ap.add_argument("--starts", type=int, default=1, help="fits from the nominal plus random starts; the best is kept")
    return ap.parse_args(argv)


def _check_writable(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise cal.CalibrationError(f"--output {path}: is a directory")
    if not parent.is_dir():
        raise cal.CalibrationError(f"--output {path}: no such directory {parent}")
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
        if not existed:
            path.unlink()
    except OSError as exc:
        raise cal.CalibrationError(f"--output {path}: cannot be written ({exc.strerror or exc})") from None


def main(argv: list[str] | None = None) -> int:
    """Run the calibration; 0 on success, 2 with one error line on bad input."""
    args = parse_args(argv)
    out = Path(args.output)
    png = Path(args.plot) if args.plot else out.with_suffix(".png")
    try:
        groups = cal.parse_groups(args.fit)
        try:
            robot = load_robot(args.robot)
        except RobotDescriptionError as exc:
            raise cal.CalibrationError(f"--robot {args.robot}: {'; '.join(exc.problems)}") from None
        _check_writable(out)
        _check_writable(png)
        samples = samples_from_bag(args.bag, robot, joint_topic=args.joint_topic, tip_topic=args.tip_topic,
                                   truth_topic=args.truth_topic, window=args.window)
        result = cal.calibrate(robot, samples, model=args.model, groups=groups, holdout=args.holdout,
                               seed=args.seed, loss=args.loss, f_scale=args.f_scale_mm, starts=args.starts)
        out.write_text(cal.robot_yaml(result, source=str(args.bag)))
        try:
            load_robot(out)
        except RobotDescriptionError as exc:
            raise cal.CalibrationError(f"the calibrated description does not load: {'; '.join(exc.problems)}"
                                       ) from None
        cal.plot(result, png)
    except (cal.CalibrationError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"bag: {args.bag}; robot: {robot.name}")
    print(cal.format_report(result))
    print(f"wrote {out} (use as robot:={out}) and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
