"""front-<axis>.png: every family's front, worst-case settling against spec margin, disk margin and command noise.

Three panels share the settling axis: the spec margin (with the rule's floor), the disk margin (with the rule's
floor and the spec's) and the command noise (with the spec's limit); each point is numbered as its gain file
(``front/<axis>-<family>/NN.json``), and the recommended point is starred on each (when no point passes, the
least-failing one written is marked with a red cross instead: it is not a recommendation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure  # not pyplot: 0.2 s less to import, no global figures; .png saves through Agg

from tuner.design.front import Front, command_noise
from tuner.design.recommend import DISK_MARGIN_FLOOR, SPEC_MARGIN_FLOOR, disk_margin, settling
from tuner.design.tuned import Design
from tuner.judge.spec import Requirements

__all__ = ["plot_fronts"]


def plot_fronts(fronts: Sequence[Front], recommended: Design, req: Requirements, path: Path, rig_name: str) -> Path:
    """One PNG for one axis: a line per family through its front points, fastest left; a star on ``recommended``."""
    axis = fronts[0].axis
    fig = Figure(figsize=(16.5, 5.2))
    margin_ax, disk_ax, noise_ax = fig.subplots(1, 3, sharex=True)
    panels = (
        (margin_ax, lambda d: 100 * d.assessment.margin, "worst-case spec margin [%]  (more robust: up)"),
        (disk_ax, disk_margin, "worst-case disk margin alpha  (more robust: up)"),
        (noise_ax, command_noise, "command noise, worst [PWM RMS]  (quieter: down)"),
    )
    for ax, value, ylabel in panels:
        for f in fronts:
            xs = [settling(d) for d in f.points]
            ys = [value(d) for d in f.points]
            style = "-o" if f.points[0].assessment.passed else "x"
            (line,) = ax.plot(xs, ys, style, ms=5, lw=1.3, label=f"{f.controller} ({len(f.points)} of {f.searched})")
            for d, x, y in zip(f.points, xs, ys, strict=True):
                index = (d.goal or {}).get("front_index")
                if index is not None and math.isfinite(x) and math.isfinite(y):
                    ax.annotate(f"{index:02d}", (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6.5,
                                color=line.get_color())  # fmt: skip
        x, y = settling(recommended), value(recommended)
        if math.isfinite(x) and math.isfinite(y) and recommended.assessment.passed:
            ax.plot([x], [y], "*", ms=16, mfc="gold", mec="k", zorder=5, label=f"recommended: {recommended.controller}")
        elif math.isfinite(x) and math.isfinite(y):  # no design passes: the one written is not a recommendation
            ax.plot([x], [y], "X", ms=12, mfc="none", mec="tab:red", mew=2, zorder=5,
                    label=f"no design passes; least failing: {recommended.controller}")  # fmt: skip
        ax.axvline(req.settling_time, color="k", ls=":", lw=1, label=f"spec settling < {req.settling_time:g} s")
        ax.set_ylabel(ylabel)
        ax.set_xlabel("worst-case settling time over the set [s]  (faster: left)")
        ax.grid(alpha=0.3)
    floor = f"rule's spec-margin floor {SPEC_MARGIN_FLOOR:.0%}"
    margin_ax.axhline(100 * SPEC_MARGIN_FLOOR, color="tab:red", ls="--", lw=1, label=floor)
    disk_ax.axhline(DISK_MARGIN_FLOOR, color="tab:red", ls="--", lw=1, label=f"rule's disk-margin floor {DISK_MARGIN_FLOOR:g}")
    if req.disk_margin > 0:
        disk_ax.axhline(req.disk_margin, color="tab:red", ls=":", lw=1, label=f"spec: disk margin ≥ {req.disk_margin:g}")
    if math.isfinite(req.command_noise):
        noise_ax.axhline(req.command_noise, color="tab:red", ls="--", lw=1, label=f"spec: ≤ {req.command_noise:g} PWM RMS")
    for ax in (margin_ax, disk_ax, noise_ax):
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"{axis}: speed against robustness, rig {rig_name} (each family's non-dominated designs, numbered as "
                 f"front/{axis}-<family>/NN.json)", fontsize=10)  # fmt: skip
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
