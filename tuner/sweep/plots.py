"""Sweep pictures (PNG): metric histograms with the spec limit, the worst responses over the spec envelope, yield against spread.

Drawn with matplotlib's object API (``Figure``, rendered by Agg), so no display or pyplot state is touched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from tuner.judge.metrics import METRICS
from tuner.judge.spec import Requirements
from tuner.judge.verdict import limits
from tuner.sweep.report import Tally

__all__ = ["plot_histograms", "plot_worst", "plot_yield_curve"]

_UNITS = {"rise_time": "s", "settling_time": "s", "overshoot": "%", "steady_state_error": "%", "peak_u": "PWM"}
_DPI = 110
_TRACES = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
"""Colours of the worst-case traces after the first: none is the limits' red."""
_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"))
"""Line and marker per design on the yield plot, so that two identical curves (pitch and roll) both show."""


def plot_histograms(tally: Tally, path: Path) -> Path:
    """One panel per metric: the distribution over the sweep, the spec limit, and the yield of that requirement."""
    req = tally.design.requirements
    lim = limits(req)
    fig = Figure(figsize=(15, 3.4), layout="constrained")
    axes = fig.subplots(1, len(METRICS))
    for j, (ax, name) in enumerate(zip(axes, METRICS, strict=True)):
        h = tally.histograms[j]
        top = h.high if math.isfinite(h.high) else 1.0
        if math.isfinite(lim[j]):
            top = max(top, 1.15 * lim[j])
        edges = np.linspace(0.0 if h.low >= 0 else h.low, top if top > 0 else 1.0, 61)
        ax.stairs(h.rebinned(edges), edges, fill=True, alpha=0.6)
        if math.isfinite(lim[j]):
            ax.axvline(lim[j], color="tab:red", linestyle="--", label=f"limit {lim[j]:g} {_UNITS[name]}")
            ax.legend(loc="upper right", fontsize=8)
        share = tally.passed_each[j] / max(tally.samples, 1)
        never = f", never: {h.infinite}" if h.infinite else ""
        ax.set_title(f"{name}: {share:.2%} pass{never}", fontsize=9)
        ax.set_xlabel(_UNITS[name])
    axes[0].set_ylabel("scenarios")
    fig.suptitle(
        f"{tally.design.label}: {tally.samples} scenarios, spread ±{tally.design.space.spread:.3g}, yield {tally.yield_:.2%}"
    )
    fig.savefig(path, dpi=_DPI)
    return path


def _envelope(ax: Axes, req: Requirements, horizon: float) -> None:
    """The spec as bounds on y / r: overshoot ceiling and 90 % floor until the settling time, then the band."""
    over = 1.0 + req.overshoot / 100.0 if math.isfinite(req.overshoot) else None
    band = req.settling_band
    ts = min(req.settling_time, horizon)
    tr = min(req.rise_time, ts)
    kw: dict[str, Any] = {"color": "tab:red", "linewidth": 1.0}
    if over is not None:
        ax.plot([0.0, ts], [over, over], linestyle="--", label=f"overshoot {req.overshoot:g} %", **kw)
    ax.plot([tr, ts], [0.9, 0.9], linestyle=":", label=f"rise < {req.rise_time:g} s (10-90 %)", **kw)
    ax.plot([ts, horizon], [1 + band, 1 + band], label=f"±{band:.0%} band after {req.settling_time:g} s", **kw)
    ax.plot([ts, horizon], [1 - band, 1 - band], **kw)


def plot_worst(
    tally: Tally,
    t: NDArray[np.float64],
    y: NDArray[np.float64],
    u: NDArray[np.float64],
    steps: NDArray[np.float64],
    labels: Sequence[str],
    path: Path,
) -> Path:
    """The worst scenarios' step responses ``y / r`` over the spec envelope, and their demand ``u`` against ±u_max."""
    req = tally.design.requirements
    fig = Figure(figsize=(10, 7), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    # the spec's envelope is red, as every limit is: no trace is; the worst case (the first) is black, drawn on top
    for k, label in enumerate(labels):
        colour, width, z = ("black", 2.0, 4) if k == 0 else (_TRACES[(k - 1) % len(_TRACES)], 1.1, 2)
        top.plot(t, y[k] / steps[k], color=colour, linewidth=width, zorder=z, label=label)
        bottom.plot(t, u[k], color=colour, linewidth=0.8 * width, zorder=z)
    _envelope(top, req, float(t[-1]))
    top.set_ylabel("y / r")
    top.legend(fontsize=7, loc="lower right")
    top.set_title(f"{tally.design.label}: worst cases of {tally.samples} scenarios (yield {tally.yield_:.2%})")
    used = max(float(np.nanmax(np.abs(u[: len(labels)]))), 1e-3)
    if used > 0.6 * req.u_max:  # near the limit: show it; else the scale of what is used (2 PWM is no flat line)
        for level in (req.u_max, -req.u_max):
            bottom.axhline(level, color="tab:red", linestyle="--", linewidth=1.0)
    else:
        shown = u[: len(labels)]
        bottom.set_ylim(min(float(np.nanmin(shown)), 0.0) - 0.15 * used, max(float(np.nanmax(shown)), 0.0) + 0.15 * used)
    bottom.set_ylabel(f"u demand [PWM] (limit ±{req.u_max:g}; peak {used:.3g})")
    bottom.set_xlabel("t [s]")
    fig.savefig(path, dpi=_DPI)
    return path


def plot_yield_curve(
    spreads: NDArray[np.float64],
    yields: NDArray[np.float64],
    labels: Sequence[str],
    threshold: float,
    margins: Sequence[float | None],
    path: Path,
) -> Path:
    """Yield of each design against the spread, the threshold, and each design's margin when searched."""
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots()
    for j, label in enumerate(labels):
        style, marker = _STYLES[j % len(_STYLES)]
        (line,) = ax.plot(spreads * 100, yields[:, j] * 100, linestyle=style, marker=marker, markersize=4,
                          markerfacecolor="none", linewidth=1.2, label=label)  # fmt: skip
        margin = margins[j]
        if margin is not None:
            ax.axvline(margin * 100, color=line.get_color(), linestyle=":", linewidth=1.0)
    ax.axhline(threshold * 100, color="tab:red", linestyle="--", linewidth=1.0, label=f"threshold {threshold:.1%}")
    ax.set_xlabel("spread ± [%]")
    ax.set_ylabel("yield [%]")
    # the range the yields and the threshold span, not 0-100 %: yields of 94-100 % are what there is to read
    low = min(float(np.nanmin(yields)) if np.isfinite(yields).any() else 0.0, threshold) * 100
    ax.set_ylim(low - max(0.1 * (100 - low), 0.5), 100 + max(0.05 * (100 - low), 0.25))
    held = [label for j, label in enumerate(labels) if yields[-1, j] >= threshold]
    if held:  # the curve reached the largest spread searched without falling below the threshold: say so
        ax.text(0.02, 0.04, f"at ±{spreads[-1] * 100:.0f} % (the largest spread searched) still above the threshold: "
                + ", ".join(held), transform=ax.transAxes, fontsize=7, wrap=True)  # fmt: skip
    ax.legend(fontsize=8)
    ax.set_title(
        "yield against spread (dotted: robustness margin)" if any(m is not None for m in margins) else "yield against spread"
    )
    fig.savefig(path, dpi=_DPI)
    return path
