"""Domain randomisation, measured: policies trained with ±p tube parameters, evaluated on held-out plants.

Each policy folder is evaluated (targeting, `--max-steps` steps, true tip) on the nominal plant and
on plants whose precurvature, curved length, E and G are scaled within ±P by perturbation seeds the
training never drew from (its plants come from per-environment generators seeded 0..n_envs-1 +
the training seed; these use `ctr_sim.plant.perturbed_robot` with seeds 1000+), optionally with tip
noise and joint-reading noise. Prints a Markdown table (mean over plants of the success rate under
1 mm and the mean final error) and writes a PNG next to it. The [Thesis] (Table 4.2) reports 1.62 mm (10 %) and 1.28 mm
(20 %), each on its own randomised plant.
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/domain_randomisation.py runs/A runs/B ... [--targets 200]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ctr_policy.controllers import make_controller
from ctr_policy.protocols import targeting
from ctr_sim.plant import PlantSpec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="+", help="policy folders (training outputs or shipped policies)")
    ap.add_argument("--targets", type=int, default=200)
    ap.add_argument("--max-steps", type=int, default=100)
    ap.add_argument("--perturb", default="0,0.1,0.2,0.4", help="comma-separated ±P of the held-out plants")
    ap.add_argument("--plants", type=int, default=3, help="held-out plants per P > 0")
    ap.add_argument("--tip-noise", type=float, default=0.0, help="sd per axis of the measured tip (m)")
    ap.add_argument("--translation-noise", type=float, default=0.0, help="sd of the measured translations (m)")
    ap.add_argument("--rotation-noise", type=float, default=0.0, help="sd of the measured rotations (rad)")
    ap.add_argument("--seed", type=int, default=7, help="targets' seed")
    ap.add_argument("--out", default="docs/domain_randomisation", help="stem of the .md, .json and .png written")
    args = ap.parse_args()
    levels = [float(x) for x in args.perturb.split(",")]
    import torch

    torch.set_num_threads(1)
    rows: dict[str, dict[float, dict[str, float]]] = {}
    for folder in args.policies:
        ctrl = make_controller("policy", folder)
        env = ctrl.env_config or {}
        noise = f", tip σ {1e3 * env['tip_noise']:g} mm" if env.get("tip_noise") else ""
        if env.get("translation_noise") or env.get("rotation_noise"):
            noise += (f", joints σ {1e3 * env.get('translation_noise', 0.0):g} mm / "
                      f"{np.degrees(env.get('rotation_noise', 0.0)):.2g}°")
        name = f"{Path(folder).name} (trained ±{100 * env.get('domain_randomisation', 0.0):g} %{noise})"
        rows[name] = {}
        for p in levels:
            seeds = [0] if p == 0 else list(range(1000, 1000 + args.plants))
            res = [targeting(ctrl, args.targets, args.seed, max_steps=args.max_steps,
                             plant=PlantSpec(perturb=p, perturb_seed=s, tip_noise=args.tip_noise,
                                             translation_noise=args.translation_noise,
                                             rotation_noise=args.rotation_noise))["metrics"]
                   for s in seeds]
            rows[name][p] = {"success_rate": float(np.mean([r["success_rate"] for r in res])),
                             "mean_error_mm": float(np.mean([r["mean_error_mm"] for r in res])),
                             "snaps": int(sum(r.get("snaps", 0) for r in res))}
            print(f"{name} on ±{100 * p:g} %: {100 * rows[name][p]['success_rate']:.1f} % < 1 mm, "
                  f"{rows[name][p]['mean_error_mm']:.3f} mm, {rows[name][p]['snaps']} snaps", flush=True)
    head = "| policy | " + " | ".join(f"plant ±{100 * p:g} %" for p in levels) + " |"
    joints = (f", joint noise {args.translation_noise * 1e3:g} mm / {np.degrees(args.rotation_noise):.2g}°"
              if args.translation_noise or args.rotation_noise else "")
    lines = [f"Targeting, {args.targets} targets, {args.max_steps}-step limit, tip noise {args.tip_noise * 1e3:g} mm"
             f"{joints}; "
             f"success < 1 mm / mean final error (true tip), mean over {args.plants} held-out plants per level", "",
             head, "|---|" + "---|" * len(levels)]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{100 * r[p]['success_rate']:.1f} % / {r[p]['mean_error_mm']:.2f} mm"
                                                 for p in levels) + " |")
    table = "\n".join(lines) + "\n"
    print(table)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(table)
    out.with_suffix(".json").write_text(json.dumps({k: {str(p): v for p, v in r.items()} for k, r in rows.items()},
                                                   indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for name, r in rows.items():
        ax[0].plot([100 * p for p in levels], [100 * r[p]["success_rate"] for p in levels], "o-", label=name)
        ax[1].plot([100 * p for p in levels], [r[p]["mean_error_mm"] for p in levels], "o-", label=name)
    ax[0].set(xlabel="held-out plant: tube parameters within ±P (%)", ylabel="success < 1 mm (%)")
    ax[1].set(xlabel="held-out plant: tube parameters within ±P (%)", ylabel="mean final error (mm)", yscale="log")
    ax[1].yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax[1].yaxis.set_minor_formatter(matplotlib.ticker.ScalarFormatter())
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    print("wrote", out.with_suffix(".md"), out.with_suffix(".png"))


if __name__ == "__main__":
    main()
