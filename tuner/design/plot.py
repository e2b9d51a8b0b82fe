"""The picture a control engineer looks at: each design's nominal step, the band over the uncertainty set, the spec."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tuner.design.plot_grid import design_grid, fixed_margins, share_y
from tuner.design.tuned import Design
from tuner.judge.failing import failures, requirement_name
from tuner.judge.report import REQUIREMENTS
from tuner.judge.spec import Requirements

__all__ = ["plot_axis"]


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` (toward the sign of ``level``), interpolated; inf if never."""
    z = y / level
    k = int(np.argmax(z >= 1.0))
    if z[k] < 1.0:
        return math.inf
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (1.0 - z[k - 1]) / (z[k] - z[k - 1]))


def plot_axis(designs: Sequence[Design], req: Requirements, path: Path, rig_name: str, recommended: str | None = None) -> Path:
    """One PNG per axis: a column per design, output (deg or deg/s) above, demand u [PWM] below.

    ``recommended`` names the recommended design's controller: its column is titled and framed so (gold) if it
    passes; if it fails (no design passes), it is titled the least failing, framed dashed red, its failures named.
    A design asked a ``--settling`` goal has it drawn (a vertical line at the target). The u panel is scaled to what
    the design uses (the ±u_max limit drawn when it is within reach), so a demand of a few PWM is not a flat line on a ±50 scale.
    """
    axis = designs[0].axis
    unit = "deg/s" if axis == "yaw" else "deg"
    fig, panels = design_grid(len(designs), (3.2, 3.2), sharex=True)
    for (top, bottom), d in zip(panels, designs, strict=True):
        ev = d.assessment.evaluation
        assert ev.y is not None and ev.u is not None
        t = ev.t
        y = np.degrees(ev.y[0])
        u = ev.u[0]
        r = math.degrees(req.step)
        top.fill_between(t, np.nanmin(y, axis=0), np.nanmax(y, axis=0), color="tab:blue", alpha=0.25, lw=0,
                         label=f"{len(d.cases)} scenarios")  # fmt: skip
        top.plot(t, y[0], color="tab:blue", lw=1.6, label="nominal")
        top.axhline(r, color="k", lw=0.8)
        if math.isfinite(req.overshoot):
            top.axhline(r * (1 + req.overshoot / 100), color="tab:red", ls="--", lw=1, label=f"overshoot ≤ {req.overshoot:g} %")
        ts = req.settling_time
        band = (r * (1 - req.settling_band), r * (1 + req.settling_band))
        label = f"±{req.settling_band * 100:g} % after {ts:g} s"
        top.fill_between([ts, t[-1]], *band, color="tab:green", alpha=0.2, lw=0, label=label)
        target = (d.goal or {}).get("settling_target")
        if target is not None:
            met = "met" if (d.goal or {}).get("met") else "NOT met"
            goal = f"goal: worst settling ≤ {float(target):g} s ({met})"
            top.axvline(float(target), color="tab:purple", ls="-.", lw=1.3, label=goal)
        # The spec judges the 10-90 % rise time, which no fixed mark on the time axis shows: mark the nominal's own
        # 10 % and 90 % crossings and say what was measured against what is required.
        t10, t90 = _crossing(t, y[0], 0.1 * r), _crossing(t, y[0], 0.9 * r)
        if math.isfinite(t90):
            top.plot([t10, t10, t90, t90], [0.1 * r, 0.5 * r, 0.5 * r, 0.9 * r], color="tab:orange", lw=1.2, ls=":",
                     marker="|", label=f"rise 10-90 %: {t90 - t10:.2f} s nominal (spec < {req.rise_time:g} s)")  # fmt: skip
        a = d.assessment
        verdict = "PASS" if a.passed else "FAIL"
        binds = f"binds: {REQUIREMENTS.get(a.binding, a.binding)}" if a.passed else textwrap.fill("fails: " + ", ".join(
            dict.fromkeys(requirement_name(f.requirement) for f in failures(a, req))), 56)  # fmt: skip
        chosen = d.controller == recommended
        # a failing design is never framed as recommended: when none passes, the one written is the least failing
        tag = ("★ RECOMMENDED " if a.passed else "NO DESIGN PASSES; least failing: ") if chosen else ""
        top.set_title(f"{tag}{d.controller}: {verdict} on {a.scenarios} (margin {a.margin * 100:+.0f} %)\n{binds}",
                      fontsize=9, fontweight="bold" if chosen else "normal")  # fmt: skip
        if chosen:
            for ax in (top, bottom):
                for spine in ax.spines.values():
                    spine.set_edgecolor("goldenrod" if a.passed else "tab:red")
                    spine.set_linewidth(2.5)
                    spine.set_linestyle("-" if a.passed else "--")
        top.set_ylabel(f"{axis} [{unit}]")
        top.set_ylim(min(-0.05 * r, float(np.nanmin(y))), max(1.3 * r, min(float(np.nanmax(y)), 3 * r)))
        bottom.fill_between(t, np.nanmin(u, axis=0), np.nanmax(u, axis=0), color="tab:purple", alpha=0.25, lw=0)
        bottom.plot(t, u[0], color="tab:purple", lw=1.4)
        used = max(float(np.nanmax(np.abs(u))), 1e-3)
        if used > 0.6 * req.u_max:  # near the limit: show it
            bottom.set_ylim(-1.1 * max(req.u_max, used), 1.1 * max(req.u_max, used))
        else:
            low = min(float(np.nanmin(u)), 0.0)
            bottom.set_ylim(low - 0.15 * used, 1.15 * max(float(np.nanmax(u)), 0.0) + 0.15 * used)
        bottom.set_ylabel(f"u demand [PWM] (limit ±{req.u_max:g}; peak {used:.3g})")
        bottom.set_xlabel("t [s]")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    # one y-scale per quantity across the designs, so that their responses and demands compare at a glance
    share_y([p[0] for p in panels])
    low, high = share_y([p[1] for p in panels])
    for top, bottom in panels:
        if high > 0.6 * req.u_max or -low > 0.6 * req.u_max:  # the limit within reach of some design: drawn on all
            for lim in (req.u_max, -req.u_max):
                bottom.axhline(lim, color="tab:red", ls="--", lw=1)
        top.legend(fontsize=6.5, loc="lower right", framealpha=0.7)
    fig.suptitle(f"{axis} step of {math.degrees(req.step):g} {unit}, rig {rig_name}, sampled loop", fontsize=11)
    fixed_margins(fig, top=1.05, hspace=0.7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
