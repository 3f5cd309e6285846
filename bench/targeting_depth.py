"""How far inside 1 mm constant-curvature policies end, under three stop rules, on several target seeds.

The [Thesis] targeting protocol stops an episode on crossing the 1 mm success tolerance, so its mean
error measures the last step's landing, not where the policy goes: a deployed policy is never stopped
there. Each policy runs 500 seeded targets per seed (starts resampled) in 50 steps stopped at 1 mm, and
in 100 steps stopped at 1 mm, under its own 0.5 mm tolerance (`ctr-eval --stop 0.0005`) and never
(`--stop 0`: all 100 steps, so a policy that drifts off a reached goal is caught). Success is always
< 1 mm on the true tip. Prints one row per policy and rule (the seeds pooled, and their spread) and
plots the final errors.
Run: OMP_NUM_THREADS=1 .venv/bin/python bench/targeting_depth.py [--policies A,B] [--seeds 0,1000,...]
[--targets 500] [--out docs/targeting_depth]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # no ROS here; the project's rule anyway

from ctr_policy.controllers import POLICY_DIR, make_controller
from ctr_policy.protocols import targeting

RULES = (("50 steps, stop at 1 mm", 50, 1e-3), ("100 steps, stop at 1 mm", 100, 1e-3),
         ("100 steps, stop at 0.5 mm", 100, 5e-4), ("100 steps, never stopped", 100, 0.0))
DEFAULT_POLICIES = f"{POLICY_DIR / 'rig_3tube_ppo'},{POLICY_DIR / 'rig_3tube_ppo_precise'}"


def measure(policy: str, seeds: list[int], targets: int) -> dict[str, dict]:
    """Per rule: the pooled final errors (m), per-seed success rates and mean lengths."""
    out = {}
    for name, steps, stop in RULES:
        errs, rates, lengths = [], [], []
        for seed in seeds:
            r = targeting(make_controller("policy", policy), targets, seed, max_steps=steps, stop=stop)
            e = np.asarray(r["errors_m"])
            errs.append(e)
            rates.append(float(np.mean(e < 1e-3)))
            lengths.append(float(np.mean(r["lengths"])))
        out[name] = {"errors_m": np.concatenate(errs).tolist(), "success_by_seed": rates,
                     "mean_length": float(np.mean(lengths))}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", default=DEFAULT_POLICIES, help="comma-separated policy folders")
    ap.add_argument("--seeds", default="0,1000,2000,3000,4000,5000,6000,7000")
    ap.add_argument("--targets", type=int, default=500)
    ap.add_argument("--out", default="docs/targeting_depth", help="writes OUT.json and OUT.png")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    policies = args.policies.split(",")
    results = {}
    print(f"| policy | rule | < 1 mm (pooled; min–max over {len(seeds)} seeds) | mean | median | max | steps |")
    print("|---|---|---|---|---|---|---|")
    for pol in policies:
        results[pol] = measure(pol, seeds, args.targets)
        for name, r in results[pol].items():
            e = 1e3 * np.asarray(r["errors_m"])
            s = 100 * np.asarray(r["success_by_seed"])
            print(f"| {Path(pol).name} | {name} | {100 * np.mean(e < 1):.2f} % ({s.min():.1f}–{s.max():.1f} %) | "
                  f"{e.mean():.3f} mm | {np.median(e):.3f} mm | {e.max():.2f} mm | {r['mean_length']:.1f} |",
                  flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"seeds": seeds, "targets": args.targets, "results": {
        Path(p).name: {k: {**v, "errors_m": None, "mean_error_mm": 1e3 * float(np.mean(v["errors_m"]))}
                       for k, v in r.items()}
        for p, r in results.items()}}, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(RULES), figsize=(4 * len(RULES), 3.6), sharey=True)
    bins = np.logspace(-3, 1.5, 46)
    for ax, (name, *_rest) in zip(axes, RULES, strict=True):
        for pol in policies:
            e = 1e3 * np.maximum(np.asarray(results[pol][name]["errors_m"]), 1e-6)
            ax.hist(e, bins=bins, histtype="step", lw=1.5,
                    label=f"{Path(pol).name}: {100 * np.mean(e < 1):.2f} %, {e.mean():.3f} mm")
        ax.axvline(1.0, color="k", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("final error, true tip (mm)")
        ax.legend(fontsize=7, loc="upper left")
    axes[0].set_ylabel(f"targets ({len(seeds)} seeds × {args.targets})")
    fig.suptitle("constant-curvature rig: final errors of the policy alone", fontsize=11)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    print("wrote", out.with_suffix(".png"), out.with_suffix(".json"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
