"""The design plots' layout: a column of panels per design, at most :data:`COLUMNS` designs a row, shared y-scales.

Six designs in one row made a 3036 px wide picture that is unreadable scaled down (issue 23's new-user report,
item 11); panels of the same quantity on different y-scales made a 2 PWM bump look like a 50 PWM one (item 12).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["COLUMNS", "design_grid", "fixed_margins", "share_y"]

COLUMNS = 3
"""Designs side by side in one row of a design plot; more wrap to the next row."""


def design_grid(
    designs: int, heights: Sequence[float], width: float = 4.6, sharex: bool = False
) -> tuple[Figure, list[list[Axes]]]:
    """A figure with a column of ``len(heights)`` panels [inches high] per design, :data:`COLUMNS` designs a row.

    Returns the figure and, per design, its panels top to bottom; the grid's unused cells are hidden.
    """
    cols = min(designs, COLUMNS)
    rows = math.ceil(designs / cols)
    fig = Figure(figsize=(max(width * cols, 8.0), sum(heights) * rows))
    grid = fig.subplots(len(heights) * rows, cols, squeeze=False, sharex=sharex, height_ratios=list(heights) * rows)
    panels = [[grid[(i // cols) * len(heights) + p, i % cols] for p in range(len(heights))] for i in range(rows * cols)]
    for unused in panels[designs:]:
        for ax in unused:
            ax.set_visible(False)
    return fig, panels[:designs]


def share_y(axes: Sequence[Axes]) -> tuple[float, float]:
    """Give every panel of ``axes`` the y-range that covers all of theirs; returns it."""
    lows, highs = zip(*(ax.get_ylim() for ax in axes), strict=True)
    low, high = min(lows), max(highs)
    for ax in axes:
        ax.set_ylim(low, high)
    return low, high


def fixed_margins(fig: Figure, top: float = 0.95, bottom: float = 0.55, left: float = 0.75, right: float = 0.2,
                  wspace: float = 0.85, hspace: float = 0.75) -> None:  # fmt: skip
    """Lay out ``fig``'s grid of axes with fixed margins and gaps [inch], in place of ``tight_layout``.

    ``tight_layout`` measures every tick label and title by drawing them, which cost more than the drawing itself: about
    half of the 110 s of CPU the default job's nine PNGs took on a loaded 2-core machine (docs/benchmarks.md, issue
    25). The margins here fit the design PNGs' labels (two-line titles, a suptitle, one y label per panel).
    """
    w, h = fig.get_size_inches()
    spec = fig.axes[0].get_subplotspec() if fig.axes else None
    rows, cols = spec.get_gridspec().get_geometry() if spec is not None else (1, 1)
    aw = (w - left - right - wspace * (cols - 1)) / cols
    ah = (h - top - bottom - hspace * (rows - 1)) / rows
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, wspace=wspace / aw,
                        hspace=hspace / ah)  # fmt: skip
