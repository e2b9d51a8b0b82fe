"""The job's progress is read from the frames rich draws for the command's progress bar on a terminal."""

from __future__ import annotations

import io

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from tuner.serve.worker import parse_progress


def test_a_frame_of_tune_designs_bar_is_its_description_and_share() -> None:
    sink = io.StringIO()
    console = Console(file=sink, force_terminal=True, width=120, color_system="standard")
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), console=console, auto_refresh=False) as bar:  # the columns tune design draws
        task = bar.add_task("pitch lqr: screening 8192 candidates", total=3)
        bar.advance(task)
        bar.refresh()
    frames = [parse_progress(f) for f in sink.getvalue().replace("\r", "\n").split("\n")]
    found = [f for f in frames if f is not None]
    assert found, sink.getvalue()
    text, fraction = found[-1]
    assert text.startswith("pitch lqr: screening 8192 candidates 1/3")
    assert fraction == 1 / 3


def test_a_line_without_a_count_is_no_progress() -> None:
    assert parse_progress("tune: warning: something") is None
    assert parse_progress("\x1b[2K") is None
    assert parse_progress("sweeping ━━━━━━ 2,500/10,000 1,234 scenarios/s") == ("sweeping 2,500/10,000 1,234 scenarios/s", 0.25)
