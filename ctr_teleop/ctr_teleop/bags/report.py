"""`ctr-bag report`: a Markdown summary of a session and PNG plots (tracking error, joints, rates).

Printed values are in millimetres and degrees (labelled); the bag itself is SI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .analysis import LEVELS, Session, error_stats, load_session, rate_stats, tracking_error, windowed_rate
from .info import stamp
from .reader import Bag, open_bag
from .recover import RECOVERED_KEY


@dataclass
class Report:
    markdown: Path
    plots: list[Path] = field(default_factory=list)
    text: str = ""


def _plots(s: Session, out: Path, err) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    if len(err):
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(err.t, err.values * 1e3, lw=1)
        ax.set(xlabel="time since bag start [s]", ylabel="|tip − target| [mm]", title="Tracking error")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / "tracking_error.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    joints = s.states if s.states.names else s.commands
    if joints.names:
        fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for js, style, label in ((s.states, "-", "measured"), (s.commands, "--", "commanded")):
            for j, name in enumerate(js.names):
                rot = name.endswith("rotation")
                scale = np.degrees(1.0) if rot else 1e3
                axes[1 if rot else 0].plot(js.t, js.position[:, j] * scale, style, lw=1, label=f"{name} ({label})")
        axes[0].set(ylabel="translation β [mm]", title="Joint trajectories")
        axes[1].set(ylabel="rotation α [deg]", xlabel="time since bag start [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, ncol=2, loc="best")
        fig.tight_layout()
        paths.append(out / "joints.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    if s.topic_times:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for topic, times in sorted(s.topic_times.items()):
            r = windowed_rate(times)
            ax.plot(r.t, r.values, lw=1, label=topic)
        ax.set(xlabel="time since bag start [s]", ylabel="messages/s (0.5 s windows)", title="Message rates")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "rates.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def _completeness(bag: Bag) -> list[str]:
    info = bag.info
    lines = []
    if RECOVERED_KEY in info.custom_data:
        lines.append(f"- **Recovered bag**: {info.custom_data[RECOVERED_KEY]} messages were recovered from files "
                     f"the recorder did not close ({info.custom_data.get('ctr_bag.recovered_files', '')}; "
                     f"{info.custom_data.get('ctr_bag.recovered_unreadable_bytes', '0')} bytes unreadable).")
    if not info.complete:
        lines.append(f"- **Incomplete bag** (not closed; run `ctr-bag recover`): {info.message_count} messages "
                     "could be read and are analysed here.")
        lines += [f"  - {p}" for p in info.problems]
    return lines


def make_report(path: Path | str, out_dir: Path | str | None = None, tolerance: float = 1e-3) -> Report:
    """Analyse a bag and write `report.md` and PNGs into `out_dir` (default: `<bag>/report`)."""
    bag = open_bag(path, salvage=True)
    info = bag.info
    out = Path(out_dir) if out_dir else (bag.path if bag.path.is_dir() else bag.path.parent) / "report"
    out.mkdir(parents=True, exist_ok=True)
    s = load_session(bag)
    err = tracking_error(s.targets, s.tips)
    stats = error_stats(err, tolerance)
    md = [f"# Session report: `{bag.path.name}`", "",
          f"- Start: {stamp(info.start) if info.message_count else '-'}",
          f"- Duration: {info.duration * 1e-9:.3f} s, {info.message_count} messages, {len(info.files)} file(s)",
          *_completeness(bag), "", "## Topics", "",
          "| topic | type | messages | mean rate [Hz] | median rate [Hz] | largest gap [ms] |",
          "|---|---|---:|---:|---:|---:|"]
    for t in info.topics:
        r = rate_stats(s.topic_times.get(t.name, np.zeros(0)))
        md.append(f"| `{t.name}` | {t.type} | {t.message_count} | {r.mean_hz:.1f} | {r.median_hz:.1f} | "
                  f"{r.max_gap_s * 1e3:.1f} |")
    md += ["", "## Tracking error (target vs tip_pose)", ""]
    if stats:
        md += [f"{len(err)} tip samples after the first target; target held between its samples.", "",
               "| mean | RMS | median | 95 % | max | final | within tolerance |",
               "|---:|---:|---:|---:|---:|---:|---:|",
               f"| {stats['mean'] * 1e3:.3f} mm | {stats['rms'] * 1e3:.3f} mm | {stats['median'] * 1e3:.3f} mm | "
               f"{stats['p95'] * 1e3:.3f} mm | {stats['max'] * 1e3:.3f} mm | {stats['final'] * 1e3:.3f} mm | "
               f"{stats['within_tolerance'] * 100:.1f} % (≤ {tolerance * 1e3:g} mm) |"]
    else:
        md.append("Not available: the bag needs both `target` (PointStamped) and `tip_pose` (PoseStamped).")
    md += ["", "## Commands", ""]
    rc = rate_stats(s.commands.t)
    if rc.count:
        md.append(f"{rc.count} joint_commands: mean {rc.mean_hz:.1f} Hz, median {rc.median_hz:.1f} Hz, "
                  f"largest gap {rc.max_gap_s * 1e3:.1f} ms.")
    else:
        md.append("No joint_commands recorded.")
    joints = s.states if s.states.names else s.commands
    if joints.names:
        md += ["", f"Joint ranges ({'joint_states' if joints is s.states else 'joint_commands'}):", "",
               "| joint | min | max | final |", "|---|---:|---:|---:|"]
        for j, name in enumerate(joints.names):
            col = joints.position[:, j]
            col = col[np.isfinite(col)]
            if not len(col):
                continue
            rot = name.endswith("rotation")
            k, unit = (np.degrees(1.0), "deg") if rot else (1e3, "mm")
            md.append(f"| {name} | {col.min() * k:.3f} {unit} | {col.max() * k:.3f} {unit} | "
                      f"{col[-1] * k:.3f} {unit} |")
    md += ["", "## Diagnostics", ""]
    bad = [d for d in s.diagnostics if d[1] in (1, 2, 3)]
    md.append(f"{len(s.diagnostics)} statuses, {sum(d[1] == 1 for d in bad)} WARN, {sum(d[1] == 2 for d in bad)} "
              f"ERROR, {sum(d[1] == 3 for d in bad)} STALE.")
    seen: dict[tuple[str, str], int] = {}
    for _t, level, name, msg in bad:
        seen[(f"{LEVELS[level]} {name}", msg)] = seen.get((f"{LEVELS[level]} {name}", msg), 0) + 1
    for (who, msg), n in list(seen.items())[:10]:
        md.append(f"- {who}: {msg} (×{n})")
    plots = _plots(s, out, err)
    if plots:
        md += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    text = "\n".join(md) + "\n"
    (out / "report.md").write_text(text)
    return Report(out / "report.md", plots, text)
