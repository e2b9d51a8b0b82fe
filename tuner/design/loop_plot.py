"""<axis>-loop.png: each design's loop on its worst scenario in frequency (Bode and Nyquist), with the judge's margins marked.

The loop is the one the margins are judged on (:mod:`tuner.judge.margins`): the sampled loop broken at the
actuator input, ``L(e^{j w Ts})``, drawn by the same kernel (:func:`tuner.judge.loop_frequency.loop_response`)
on the scenario of the design's smallest disk margin, the nominal one beside it. The marks are the judge's own
numbers (:class:`tuner.judge.margins.LoopMargins`), not a second computation: the gain crossover and phase margin,
the phase crossover and gain margin, and on the Nyquist plane the disk the loop must stay out of for its disk
margin alpha (``|S - 1/2| = 1/alpha``, a circle about -1: ``|L - 1| = (2/alpha) |L + 1|``) and the spec's floor's.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes

from tuner.design.plot_grid import design_grid, fixed_margins
from tuner.design.tuned import Design
from tuner.judge.evaluator import scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.loop_frequency import loop_response
from tuner.judge.margins import LoopMargins, Plants
from tuner.judge.spec import Requirements

__all__ = ["disk_circle", "plot_loops"]

_POINTS = 1200


def disk_circle(alpha: float) -> tuple[float, float]:
    """(centre, radius) on the real axis of the region ``L`` must stay out of for a balanced disk margin ``alpha`` (< 2)."""
    k = 2.0 / alpha
    return -(k * k + 1.0) / (k * k - 1.0), 2.0 * k / (k * k - 1.0)


def _response(d: Design, scenario: int, sample_time: float, w: np.ndarray) -> np.ndarray:
    p = Plants.of(scenario_batch([d.cases[scenario]], sample_time))
    return loop_response(linear_law(d.servo, sample_time), p.phi[0], p.gamma[0], p.cm[0], int(p.delay[0]), sample_time, w)


def _of_set(m: LoopMargins, name: str, here: float, unit: str) -> str:
    """`` (worst of the set 10.0 dB)`` when the set's worst of margin ``name`` (the table's) is not this scenario's."""
    worst = float(np.min(m.value(name)))
    return "" if not math.isfinite(worst) or round(worst, 1) == round(here, 1) else f" (worst of the set {worst:.1f} {unit})"


def _circle(ax: Axes, alpha: float, **kw: object) -> None:
    if not 0 < alpha < 2:
        return
    c, r = disk_circle(alpha)
    th = np.linspace(0, 2 * math.pi, 200)
    ax.plot(c + r * np.cos(th), r * np.sin(th), **kw)  # type: ignore[arg-type]


def plot_loops(designs: Sequence[Design], req: Requirements, path: Path, rig_name: str, sample_time: float,
               recommended: str | None = None) -> Path:  # fmt: skip
    """One PNG per axis: a column per design, |L| [dB] and arg L [deg] against frequency, then the Nyquist plane.

    ``recommended`` names the recommended design's controller (its column's title says so; a failing one is titled
    the least failing). Every mark is the worst-disk scenario's, and says so; where the set's worst of that margin (the
    summary's table) is on another scenario, its label gives that worst too, so the plot never seems to contradict
    the table (issue 23).
    """
    axis = designs[0].axis
    fig, panels = design_grid(len(designs), (3.0, 3.0, 4.5))
    w = np.geomspace(0.05, math.pi / sample_time, _POINTS)
    for (mag, ph, nyq), d in zip(panels, designs, strict=True):
        m = d.assessment.stability
        if m is None:
            mag.set_title(f"{d.controller}: no loop margins judged", fontsize=9)
            continue
        worst = int(np.argmin(m.disk_margin))
        label = d.cases[worst].label
        shown = [(worst, dict(color="tab:blue", lw=1.5, label="worst disk"))]
        if worst != 0:
            shown.append((0, dict(color="0.6", lw=1.0, label="nominal")))
        for i, style in shown:
            lw = _response(d, i, sample_time, w)
            mag.semilogx(w, 20 * np.log10(np.abs(lw)), **style)  # type: ignore[arg-type]
            phase = np.degrees(np.unwrap(np.angle(lw)))
            phase -= 360.0 * math.ceil(phase[0] / 360.0)  # the low-frequency phase in (-360, 0], continuous from there
            ph.semilogx(w, phase, **style)  # type: ignore[arg-type]
            nyq.plot(lw.real, lw.imag, **style)  # type: ignore[arg-type]
        gm, pm = float(m.gain_margin_upper_db[worst]), float(m.phase_margin_deg[worst])
        wg, wp = float(m.gain_freq[worst]), float(m.phase_freq[worst])
        # the marks are this scenario's; the table's are each margin's worst over the set, perhaps on another scenario
        mag.axhline(0, color="k", lw=0.7)
        if math.isfinite(wg) and math.isfinite(gm):
            said = f"gain margin {gm:.1f} dB at {wg:.3g} rad/s here{_of_set(m, 'gain_margin_upper_db', gm, 'dB')}"
            mag.plot([wg, wg], [-gm, 0], color="tab:red", lw=2, label=said)
        if math.isfinite(wp):
            mag.axvline(wp, color="tab:green", ls=":", lw=1)
            said = f"phase margin {pm:.1f} deg at {wp:.3g} rad/s here{_of_set(m, 'phase_margin_deg', pm, 'deg')}"
            ph.plot([wp, wp], [-180, -180 + pm], color="tab:green", lw=2, label=said)
        ph.axhline(-180, color="k", lw=0.7)
        if req.gain_margin_db > 0:
            floor = f"spec: gain margin ≥ {req.gain_margin_db:g} dB"
            mag.axhline(-req.gain_margin_db, color="tab:red", ls="--", lw=0.8, label=floor)
        mag.set_ylim(-60, 60)
        ph.set_ylim(-540, 0)
        ph.set_yticks(range(-540, 1, 90))
        mag.set_ylabel("|L| [dB]")
        ph.set_ylabel("arg L [deg]")
        ph.set_xlabel("ω [rad/s] (to the Nyquist frequency)")
        disk = float(m.disk_margin[worst])
        nyq.plot([-1], [0], "r+", ms=12, mew=2)
        th = np.linspace(0, 2 * math.pi, 200)
        nyq.plot(np.cos(th), np.sin(th), color="0.8", lw=0.8)
        _circle(nyq, disk, color="tab:red", lw=1.5, label=f"disk margin {disk:.3f} (the set's worst): L stays outside")
        if req.disk_margin > 0:
            _circle(nyq, req.disk_margin, color="tab:red", ls="--", lw=1, label=f"spec floor {req.disk_margin:g}")
        nyq.set_xlim(-3, 1.5)
        nyq.set_ylim(-2.5, 2.5)
        nyq.set_aspect("equal")
        nyq.set_xlabel("Re L")
        nyq.set_ylabel("Im L")
        chosen = d.controller == recommended
        tag = (" (recommended)" if d.assessment.passed else " (least failing; no design passes)") if chosen else ""
        delay = float(m.delay_margin_ms[worst])
        where = textwrap.fill(label, 60)  # a long scenario label wraps: never cut at the picture's edge
        mag.set_title(f"{d.controller}{tag}: every mark on the scenario of the worst disk margin,\n{where}", fontsize=8)
        nyq.set_title(f"Nyquist; delay margin {delay:.1f} ms here{_of_set(m, 'delay_margin_ms', delay, 'ms')}", fontsize=9)
        for ax in (mag, ph, nyq):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6.5, loc="lower left")
    fig.suptitle(f"{axis}: the sampled loop broken at the actuator input, rig {rig_name} (margins: the judge's)", fontsize=11)
    fixed_margins(fig, top=1.0, hspace=0.8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
