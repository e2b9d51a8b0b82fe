"""The design plots' layout: a column of panels per design, at most :data:`COLUMNS` designs a row, shared y-scales.

Six designs in one row made a 3036 px wide picture that is unreadable scaled down (issue 23's new-user report,
item 11); panels of the same quantity on different y-scales made a 2 PWM bump look like a 50 PWM one (item 12).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["COLUMNS", "design_grid", "share_y"]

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
