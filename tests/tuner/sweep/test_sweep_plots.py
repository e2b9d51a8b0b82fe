"""The sweep's pictures as facts read off the figures they draw (issue 23's new-user report, items 14 and 15).

The yield plot's y-range is the one the yields and the threshold span (94-100 % was squashed into 0-100 %), its
x-range covers every spread swept, and two identical curves are told apart by their line style; on the worst-case
plot no trace has the envelope's red, and the worst case is drawn above the others.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from tuner.judge.spec import load_spec
from tuner.sweep import plots


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    drawn: list[Figure] = []

    class Recorded(Figure):  # the figure the plot draws, kept for the test to read
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            drawn.append(self)

    monkeypatch.setattr(plots, "Figure", Recorded)
    return drawn


def test_the_yield_plot_spans_the_yields_and_every_spread(figures: list[Figure], tmp_path: Path) -> None:
    spreads = np.array([0.05, 0.1, 0.15, 0.2, 0.3, 0.4])
    pitch = np.array([1.0, 1.0, 0.995, 0.98, 0.96, 0.94])
    yields = np.stack([pitch, pitch, np.ones(6)], axis=1)  # roll is pitch's twin; yaw never falls
    plots.plot_yield_curve(spreads, yields, ["pitch", "roll", "yaw"], 0.95, [0.25, 0.25, None], tmp_path / "y.png")
    (ax,) = figures[0].axes
    low, high = ax.get_ylim()
    assert low <= 94.0 and high >= 100.0  # every yield and the threshold on the plot ...
    assert low > 80.0  # ... and not squashed into 0-100 %
    left, right = ax.get_xlim()
    assert left <= 5.0 and right >= 40.0
    curves = [ln for ln in ax.get_lines() if ln.get_label() in ("pitch", "roll")]
    assert len(curves) == 2 and curves[0].get_linestyle() != curves[1].get_linestyle()


def test_the_yield_plot_reaches_down_to_the_threshold_when_yields_stay_above_it(figures: list[Figure], tmp_path: Path) -> None:
    spreads = np.array([0.1, 0.2])
    plots.plot_yield_curve(spreads, np.ones((2, 1)), ["yaw"], 0.99, [None], tmp_path / "y.png")
    low, high = figures[0].axes[0].get_ylim()
    assert low < 99.0 < high and high >= 100.0


def test_the_worst_case_traces_are_not_the_envelopes_red_and_the_worst_is_on_top(
    figures: list[Figure], tmp_path: Path
) -> None:
    req = load_spec().requirements("pitch")
    t = np.arange(301) * 0.01
    labels = ["worst: peak_u (#3)", "largest overshoot (#1)", "largest settling_time (#2)"]
    y = np.stack([req.step * (1 - np.exp(-t / tau)) for tau in (0.2, 0.3, 0.4)])
    u = np.stack([np.full_like(t, 10.0 * k) for k in range(1, 4)])
    tally = SimpleNamespace(design=SimpleNamespace(requirements=req, label="pitch-x.json"), samples=3, yield_=1.0)
    plots.plot_worst(tally, t, y, u, np.full(3, req.step), labels, tmp_path / "w.png")  # type: ignore[arg-type]
    top = figures[0].axes[0]
    traces = [ln for ln in top.get_lines() if ln.get_label() in labels]
    envelope = [ln for ln in top.get_lines() if ln not in traces]
    assert len(traces) == 3 and envelope
    red = {to_rgba(ln.get_color()) for ln in envelope}
    assert not red & {to_rgba(ln.get_color()) for ln in traces}
    worst = traces[labels.index("worst: peak_u (#3)")]
    assert all(worst.get_zorder() > ln.get_zorder() for ln in traces if ln is not worst)
