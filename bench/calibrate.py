"""ctr-calibrate's bar (issue 18): calibrated vs nominal description on a ±20 % plant, tracked at σ = 0.25 mm.

For each plant seed: a plant whose tubes' precurvature, curved length, E and G are scaled within
±20 % (ctr_sim.plant.perturbed_robot, what sim_node's perturb/perturb_seed do) dwells at
`--poses` random feasible poses (0.5 s each, 0.3 s moves); joint_states at 100 Hz, the tracked tip
at 40 Hz with σ = 0.25 mm per axis (the Aurora emulator's noise model), and the true tip are
written to a real rosbag2 MCAP bag without DDS (calibration_session.write_bag), which is read back
and calibrated exactly as ``ctr-calibrate BAG --truth-topic true_tip_pose`` does (25 % of the
dwells held out). Bar: held-out true tips RMS <= 0.3 mm, held-out tracked tips RMS within 0.1 mm
of the tracker's noise floor (tracked vs true on the same samples).
Run: .venv/bin/python bench/calibrate.py [--model constant_curvature] [--seeds 1,2,3] [--poses 60]
     [--loss linear --starts 1] [--plot runs/calibrate.png]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ctr_description import load_robot
from ctr_hw_bridge.calibration_session import calibration_poses, samples_from_bag, synthetic_session, write_bag
from ctr_sim import calibration as cal
from ctr_sim.plant import perturbed_robot


def main() -> int:
    """Print one row per plant seed and whether the bar holds; exit 1 if it does not."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="constant_curvature", help="the plant's and the calibration's model")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--perturb", type=float, default=0.2)
    ap.add_argument("--noise-mm", type=float, default=0.25)
    ap.add_argument("--loss", default="linear")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--plot", type=Path, default=None, help="PNG of the first seed's predicted vs measured tips")
    args = ap.parse_args()
    robot = load_robot("rig_3tube")
    ok = True
    print(f"rig_3tube, {args.model} plant ±{args.perturb:g}, tracker σ {args.noise_mm:g} mm/axis, "
          f"{args.poses} dwells (25 % held out); RMS 3-D, mm")
    print("| seed | true tips, nominal | true tips, calibrated | median dwell | tracked, calibrated | noise floor | "
          "excess | fit s | bar |")
    print("|---|---|---|---|---|---|---|---|---|")
    for k, seed in enumerate(int(s) for s in args.seeds.split(",")):
        plant = perturbed_robot(robot, seed, args.perturb)
        session = synthetic_session(plant, args.model, calibration_poses(robot, args.poses, seed=seed),
                                    noise_mm=args.noise_mm, seed=seed)
        with tempfile.TemporaryDirectory() as tmp:
            bag = write_bag(Path(tmp) / "session", robot, session)
            samples = samples_from_bag(bag, robot, truth_topic="true_tip_pose")
        t = time.perf_counter()
        r = cal.calibrate(robot, samples, model=args.model, holdout=0.25, seed=seed, loss=args.loss,
                          starts=args.starts)
        dt = time.perf_counter() - t
        mm = {key: v * 1e3 for key, v in r.rms.items()}
        excess = mm["test_calibrated"] - mm["test_tracker_vs_truth"]
        bar = mm["test_calibrated_truth"] <= 0.3 and excess <= 0.1
        ok &= bar
        print(f"| {seed} | {mm['test_nominal_truth']:.3f} | {mm['test_calibrated_truth']:.3f} | "
              f"{mm['test_calibrated_truth_median_dwell']:.3f} | "
              f"{mm['test_calibrated']:.3f} | {mm['test_tracker_vs_truth']:.3f} | {excess:+.3f} | {dt:.1f} | "
              f"{'pass' if bar else 'FAIL'} |")
        if args.plot and k == 0:
            args.plot.parent.mkdir(parents=True, exist_ok=True)
            cal.plot(r, args.plot)
    print("bar (held-out true <= 0.3 mm, tracked within 0.1 mm of the noise floor):", "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
