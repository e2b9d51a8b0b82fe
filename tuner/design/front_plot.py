"""front-<axis>.png: every family's front on one plot, worst-case settling against spec margin, the recommended point marked."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure  # not pyplot: 0.2 s less to import, no global figures; .png saves through Agg

from tuner.design.front import Front
from tuner.design.recommend import SPEC_MARGIN_FLOOR, settling
from tuner.design.tuned import Design
from tuner.judge.spec import Requirements

__all__ = ["plot_fronts"]


def plot_fronts(fronts: Sequence[Front], recommended: Design, req: Requirements, path: Path, rig_name: str) -> Path:
    """One PNG for one axis: a line per family through its front points, fastest left; a star on ``recommended``."""
    axis = fronts[0].axis
    fig = Figure(figsize=(7.5, 5.0))
    ax = fig.subplots()
    for f in fronts:
        xs = [settling(d) for d in f.points]
        ys = [100 * d.assessment.margin for d in f.points]
        style = "-o" if f.points[0].assessment.passed else "x"
        ax.plot(xs, ys, style, ms=5, lw=1.3, label=f"{f.controller} ({len(f.points)} of {f.searched})")
    x, y = settling(recommended), 100 * recommended.assessment.margin
    if math.isfinite(x):
        ax.plot([x], [y], "*", ms=18, mfc="gold", mec="k", zorder=5, label=f"recommended: {recommended.controller}")
    ax.axhline(100 * SPEC_MARGIN_FLOOR, color="tab:red", ls="--", lw=1, label=f"spec-margin floor {SPEC_MARGIN_FLOOR:.0%}")
    ax.axvline(req.settling_time, color="k", ls=":", lw=1, label=f"spec settling < {req.settling_time:g} s")
    ax.set_xlabel("worst-case settling time over the set [s]  (faster: left)")
    ax.set_ylabel("worst-case spec margin [%]  (more robust: up)")
    ax.set_title(f"{axis}: speed against robustness, rig {rig_name} (each family's non-dominated designs)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
