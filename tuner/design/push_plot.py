"""<axis>-disturbance.png: each design's response to the spec's step torque at the plant input, over the set.

The responses are those the judge scores (:func:`tuner.judge.disturbance.trajectories`, the kernel of
:func:`tuner.judge.disturbance.reject`): the loop at rest on its reference, a torque step at t = 0. Drawn: the band
over every scenario, the nominal response and the worst-peak one, the spec's peak limit and the recovery band
with its time limit; below, the demand ``u`` [PWM] on a scale of what it uses (the steady command that cancels
the torque marked).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tuner.design.plot_grid import design_grid, fixed_margins, share_y
from tuner.design.tuned import Design
from tuner.judge.disturbance import trajectories
from tuner.judge.spec import Requirements

__all__ = ["plot_pushes"]


def plot_pushes(designs: Sequence[Design], req: Requirements, path: Path, rig_name: str, sample_time: float,
                recommended: str | None = None) -> Path | None:  # fmt: skip
    """One PNG per axis: a column per design, deviation (deg or deg/s) above, demand u [PWM] below; None if the spec
    asks for no torque step (``disturbance_torque`` 0) or the scenarios do not know their torque input."""
    per_torque = designs[0].cases[0].torque_input
    if req.disturbance_torque <= 0 or per_torque is None:
        return None
    axis = designs[0].axis
    unit = "deg/s" if axis == "yaw" else "deg"
    band = req.disturbance_band_deg if req.disturbance_band_deg > 0 else math.degrees(req.settling_band * req.step)
    fig, panels = design_grid(len(designs), (3.2, 3.2), sharex=True)
    peaks = []
    for (top, bottom), d in zip(panels, designs, strict=True):
        t, y, u = trajectories(d.servo, d.cases, sample_time, req.disturbance_torque, per_torque, req.horizon)
        y = np.degrees(y)
        worst = int(np.argmax(np.abs(y).max(axis=1)))
        top.fill_between(t, y.min(axis=0), y.max(axis=0), color="tab:blue", alpha=0.25, lw=0, label=f"{len(d.cases)} scenarios")
        top.plot(t, y[0], color="tab:blue", lw=1.5, label="nominal")
        peak = float(np.abs(y[worst]).max())
        top.plot(t, y[worst], color="tab:orange", lw=1.0, label=f"worst peak {peak:.2f} {unit}")
        recovery = req.disturbance_recovery if math.isfinite(req.disturbance_recovery) else 0.0
        top.fill_between([recovery, t[-1]], -band, band, color="tab:green", alpha=0.2, lw=0,
                         label=f"±{band:.2g} {unit} after {recovery:g} s (recovery)")  # fmt: skip
        peaks.append(peak)
        high, low = max(float(y.max()), band), min(float(y.min()), -band)
        top.set_ylim(low - 0.15 * (high - low), high + 0.15 * (high - low))
        chosen = d.controller == recommended
        tag = (" (recommended)" if d.assessment.passed else " (least failing; no design passes)") if chosen else ""
        a = d.assessment.disturbance
        rec = "" if a is None else f", worst recovery {float(a.recovery.max()):.2f} s"
        top.set_title(f"{d.controller}{tag}: {req.disturbance_torque:g} N m step{rec}", fontsize=9)
        top.set_ylabel(f"{axis} deviation [{unit}]")
        bottom.fill_between(t, u.min(axis=0), u.max(axis=0), color="tab:purple", alpha=0.25, lw=0)
        bottom.plot(t, u[0], color="tab:purple", lw=1.3, label="nominal demand")
        cancel = d.assessment.disturbance_pwm
        if cancel:
            bottom.axhline(-cancel, color="k", ls=":", lw=1, label=f"{-cancel:.2f} PWM cancels the torque")
        used = max(float(np.abs(u).max()), abs(cancel))
        bottom.set_ylim(-1.3 * used, 1.3 * used)
        if used > 0.7 * req.u_max:
            for lim in (req.u_max, -req.u_max):
                bottom.axhline(lim, color="tab:red", ls="--", lw=1)
        bottom.set_ylabel(f"u demand [PWM] (limit ±{req.u_max:g})")
        bottom.set_xlabel("t [s]")
        bottom.legend(fontsize=6.5, loc="lower right", framealpha=0.7)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    # one y-scale per quantity across the designs; the spec's peak limit on it when some design comes near it
    limit = req.disturbance_peak_deg
    low, high = share_y([p[0] for p in panels])
    if math.isfinite(limit) and high < limit < 4 * max(peaks):  # near the largest peak: the scale reaches it
        high = 1.1 * limit
        for top, _ in panels:
            top.set_ylim(low, high)
    share_y([p[1] for p in panels])
    for top, _ in panels:
        if math.isfinite(limit) and limit <= high:  # drawn, and in the legend, only where it is on the plot
            top.axhline(limit, color="tab:red", ls="--", lw=1, label=f"spec: peak ≤ {limit:g} {unit}")
        top.legend(fontsize=6.5, loc="upper right", framealpha=0.7)
    fig.suptitle(f"{axis}: a {req.disturbance_torque:g} N m torque step at the plant input, rig {rig_name}, sampled loop",
                 fontsize=11)  # fmt: skip
    fixed_margins(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
