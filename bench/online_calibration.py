"""Online calibration, measured: the hybrid behind the guard on ±20 % Cosserat plants, with and without it.

For each perturbation seed, `ctr-eval` (targeting, 200 targets, 100 steps, true tip, `--guard 0.1`,
the shipped Cosserat policy) runs twice: on the nominal tubes, and with `--calibrate-online STEPS`
(the tubes fitted to the measured tips; ctr_policy.online_calibration). Prints a Markdown table
(success under 1 mm, mean final error, snaps) and writes a PNG next to it. Each run takes 2-4 min on
a 2-core machine; `--runs DIR` keeps (and reuses) every run's JSON there.
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/online_calibration.py [--plants 1000,1001,1002,1003,1004]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

POLICY = "ctr_policy/ctr_policy/policies/rig_3tube_ppo_cosserat"
BASE = ["--policy", POLICY, "--controller", "hybrid", "--model", "cosserat", "--guard", "0.1", "--max-steps", "100"]


def run(out: Path, targets: int, extra: list[str]) -> dict:
    """One ctr-eval run's hybrid targeting metrics (from `out` if it is there already)."""
    if not out.is_file():
        env = {**os.environ, "OMP_NUM_THREADS": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        cmd = [str(Path(sys.executable).with_name("ctr-eval")), *BASE, "--targets", str(targets), *extra,
               "--json", str(out)]
        print("running:", " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text())["controllers"]["hybrid"]["targeting"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="1000,1001,1002,1003,1004", help="perturbation seeds (±20 % plants)")
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--steps", type=int, default=1, help="--calibrate-online STEPS")
    ap.add_argument("--runs", default="runs/online_calibration", help="folder of the runs' JSON (reused)")
    ap.add_argument("--out", default="docs/online_calibration", help="stem of the .md and .png written")
    args = ap.parse_args()
    runs = Path(args.runs)
    runs.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in [int(s) for s in args.plants.split(",")]:
        plant = ["--perturb", "0.2", "--perturb-seed", str(seed)]
        nominal = run(runs / f"nominal_{seed}.json", args.targets, plant)
        fitted = run(runs / f"calibrated{args.steps}_{seed}.json", args.targets,
                     [*plant, "--calibrate-online", str(args.steps)])
        rows.append((seed, nominal, fitted))
    lines = [f"| plant (±20 %, seed) | nominal tubes | `--calibrate-online {args.steps}` |", "|---|---|---|"]
    cell = lambda m: f"{100 * m['success_rate']:.1f} %, {m['mean_error_mm']:.2f} mm, {m['snaps']} snaps"  # noqa: E731
    lines += [f"| {s} | {cell(a)} | {cell(b)} |" for s, a, b in rows]
    md = "\n".join(lines) + "\n"
    print(md)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out + ".md").write_text(md)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(rows))
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for k, (label, j) in enumerate((("nominal tubes", 1), (f"calibrated online ({args.steps} step)", 2))):
        ax[0].bar(x + (k - 0.5) * 0.4, [100 * r[j]["success_rate"] for r in rows], 0.4, label=label)
        ax[1].bar(x + (k - 0.5) * 0.4, [r[j]["snaps"] for r in rows], 0.4, label=label)
    ax[0].axhline(98.0, color="k", ls="--", lw=1, label="bar: 98 %")
    ax[0].set_ylim(70, 101)
    ax[0].set_ylabel("targets < 1 mm (%)")
    ax[1].set_ylabel("snaps in 200 targets")
    for a in ax:
        a.set_xticks(x, [str(r[0]) for r in rows])
        a.set_xlabel("±20 % plant (perturbation seed)")
    fig.legend(*ax[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8)
    fig.suptitle("hybrid + stability guard on perturbed Cosserat plants (200 targets, 100 steps)")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(args.out + ".png", dpi=90)
    print("wrote", args.out + ".md", args.out + ".png")


if __name__ == "__main__":
    main()
