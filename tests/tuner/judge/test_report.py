"""Tables and reports as a reader sees them: 80-column terminal tables, summary.md through a Markdown parser, the plot's marks."""

from __future__ import annotations

import io
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import control
import numpy as np
import pytest
from markdown_it import MarkdownIt
from matplotlib.figure import Figure
from rich.console import Console

from plant.rig import load_rig
from plant.uncertainty import scenarios
from support import REPO
from tuner.deploy.session import SessionResult, StepResult, session_table
from tuner.design import plot as design_plot
from tuner.design import plot_grid
from tuner.gainfile import load_gain_file
from tuner.judge.assess import assess_on
from tuner.judge.metrics import METRICS
from tuner.judge.report import Row, binding_note, markdown_table, rich_table
from tuner.judge.spec import load_spec

EXAMPLES = REPO / "tuner" / "examples"
BOX = re.compile(r"[\u2500-\u257f\x1b]")  # box drawing or an escape code: not plain text


@pytest.fixture(scope="module")
def rows() -> list[Row]:
    """The paper's pitch LQR-FF (passes) and PID (fails), judged on a third of the default pitch set."""
    rig, spec = load_rig("paper"), load_spec()
    cases = scenarios(rig, "pitch", spec.robustness)[::3]
    out = []
    for name in ("paper-lqr-ff-pitch.json", "paper-pid-pitch.json"):
        gf = load_gain_file(EXAMPLES / name)
        out.append(Row(name, gf.axis, gf.controller, assess_on(gf.servo(), cases, spec.requirements("pitch"), 0.01)))
    return out


def _render(renderable: Any, width: int) -> str:
    buffer = io.StringIO()
    Console(file=buffer, width=width, force_terminal=False, color_system=None).print(renderable)
    return buffer.getvalue()


def test_the_design_table_fits_80_columns_with_names_and_binding_whole(rows: list[Row]) -> None:
    text = _render(rich_table(rows, "designs"), 80)
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 80
    assert not BOX.search(text) and "…" not in text
    assert all(row.label in text for row in rows)  # never cut to "pit…"
    flat = " ".join(text.split())
    assert all(binding_note(row.assessment) in flat for row in rows)  # the binding requirement is said whole, once


def test_summary_table_is_a_markdown_table(rows: list[Row]) -> None:
    tokens = MarkdownIt("commonmark").enable("table").parse(markdown_table(rows))
    kinds = [t.type for t in tokens]
    assert "table_open" in kinds, "rendered as a paragraph, not a table"
    cells: list[list[str]] = []
    for t in tokens:
        if t.type == "tr_open":
            cells.append([])
        elif t.type == "inline" and cells:
            cells[-1].append(t.content)
    head = ["design", "axis", "controller", "case", "rise s", "settling s", "overshoot %", "ss error %", "peak |u| PWM", "pass"]
    assert [c.replace("\\|", "|") for c in cells[0]] == [*head, "binding requirement"]
    assert len(cells) == 1 + 2 * len(rows) and all(len(c) == len(cells[0]) for c in cells)
    assert cells[1][0] == rows[0].label and cells[2][-1].replace("\\|", "|") == binding_note(rows[0].assessment)


def _tune(*args: str, columns: int) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "TERM")} | {"COLUMNS": str(columns)}
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, env=env, timeout=600, cwd=REPO)


def test_piped_evaluate_honours_columns_in_plain_text() -> None:
    files = [str(EXAMPLES / "paper-lqr-ff-pitch.json"), str(EXAMPLES / "paper-pid-pitch.json")]
    narrow, wide = _tune("evaluate", *files, columns=80), _tune("evaluate", *files, columns=200)
    # the paper's PID overshoots the spec on pitch (Table 3), so evaluate exits 1 however wide the table
    assert narrow.returncode == wide.returncode == 1, narrow.stderr
    assert "paper-pid-pitch.json" in narrow.stdout
    assert re.search(r"pid\): fails (\d+ requirements: )?overshoot", " ".join(narrow.stdout.split())), narrow.stdout
    assert max(len(line.rstrip()) for line in narrow.stdout.splitlines()) <= 80
    assert max(len(line.rstrip()) for line in wide.stdout.splitlines()) > 80  # a binding note on one line: COLUMNS is read
    assert not BOX.search(narrow.stdout + wide.stdout)


def test_a_piped_sweep_has_no_progress_frames_and_fits_80_columns(tmp_path: Path) -> None:
    done = _tune("sweep", str(EXAMPLES / "paper-pi-yaw.json"), "--samples", "64", "--out", str(tmp_path / "s"), columns=80)
    assert done.returncode == 0, done.stderr
    assert "scenarios/s" not in done.stderr and "━" not in done.stderr + done.stdout
    assert max(len(line.rstrip()) for line in done.stdout.splitlines()) <= 80
    assert "paper-pi-yaw.json" in done.stdout and not BOX.search(done.stdout)


def test_the_deploy_table_fits_80_columns() -> None:
    measured = dict(zip(METRICS, (0.61, 0.83, 1.5, 0.0, 4.4), strict=True))
    predicted = dict(zip(METRICS, (0.60, 0.84, 1.4, 0.0, 4.4), strict=True))
    steps = [
        StepResult("pitch", 1.0, 0.0, math.radians(10.0), measured, predicted, dict.fromkeys(METRICS, True)),
        StepResult("yaw", 11.0, math.radians(-30.0), 0.0, measured, predicted, {m: m != "settling_time" for m in METRICS}),
    ]
    text = _render(session_table(SessionResult({"pitch": "p.json"}, None, steps), "run 1 on the simulator"), 80)  # type: ignore[arg-type]
    assert max(len(line.rstrip()) for line in text.splitlines()) <= 80 and not BOX.search(text)
    assert "-30 → 0 deg/s" in text and "settling time" in " ".join(text.split())  # what disagrees is said whole


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """Every figure the design plots draw in the test, kept for it to read."""
    drawn: list[Figure] = []

    class Recorded(Figure):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            drawn.append(self)

    monkeypatch.setattr(plot_grid, "Figure", Recorded)
    return drawn


def test_the_design_plot_marks_the_10_to_90_percent_rise_it_judges(figures: list[Figure], tmp_path: Path) -> None:
    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)[:4]
    gf = load_gain_file(EXAMPLES / "paper-lqr-ff-pitch.json")
    a = assess_on(gf.servo(), cases, req, rig.sample_time, trajectories=True)
    design = SimpleNamespace(axis="pitch", controller="lqr-ff", assessment=a, cases=cases, goal=None)
    design_plot.plot_axis([design], req, tmp_path / "p.png", "paper")  # type: ignore[list-item]
    labels = [t.get_text() for ax in figures[0].axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert not any("90 % before" in label for label in labels)
    [rise] = [label for label in labels if label.startswith("rise 10-90 %")]
    ev = a.evaluation
    info = control.step_info(ev.y[0][0], ev.t, yfinal=req.step, RiseTimeLimits=(0.1, 0.9))
    shown = float(re.search(r"([0-9.]+) s nominal", rise).group(1))  # type: ignore[union-attr]
    assert abs(shown - info["RiseTime"]) <= rig.sample_time + 0.005  # step_info's sample resolution, and 2 decimals
    assert f"spec < {req.rise_time:g} s" in rise
    assert np.isfinite(shown)


def test_the_design_plot_marks_the_recommended_design_the_goal_and_scales_u_to_its_use(
    figures: list[Figure], tmp_path: Path
) -> None:
    """Issue 23: the recommended column is said so, a --settling goal is drawn where it is, and the u panel spans what
    the design demands (the paper's LQR-FF peaks near 5 PWM: a ±50 scale showed a flat line)."""
    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)[:4]
    designs = []
    for name, goal in (("paper-lqr-ff-pitch.json", {"settling_target": 1.2, "met": True}), ("paper-pid-pitch.json", None)):
        gf = load_gain_file(EXAMPLES / name)
        a = assess_on(gf.servo(), cases, req, rig.sample_time, trajectories=True)
        designs.append(SimpleNamespace(axis="pitch", controller=gf.controller, assessment=a, cases=cases, goal=goal))
    design_plot.plot_axis(designs, req, tmp_path / "p.png", "paper", recommended="lqr-ff")  # type: ignore[arg-type]
    (fig,) = figures
    top_ff, top_pid, u_ff, _u_pid = fig.axes
    assert "RECOMMENDED lqr-ff" in top_ff.get_title() and "RECOMMENDED" not in top_pid.get_title()
    goal = [ln for ln in top_ff.get_lines() if ln.get_label().startswith("goal: worst settling ≤ 1.2 s")]
    assert goal and set(goal[0].get_xdata()) == {1.2}
    assert not any(str(ln.get_label()).startswith("goal") for ln in top_pid.get_lines())
    used = max(float(np.abs(d.assessment.evaluation.u[0]).max()) for d in designs)
    low, high = u_ff.get_ylim()
    assert used < 0.6 * req.u_max and low <= -0.0 and high >= used and high - low < 2 * used  # spans the use, not ±50
    # one y-scale per quantity across the designs (issue 23's new-user report, item 12)
    assert u_ff.get_ylim() == _u_pid.get_ylim() and top_ff.get_ylim() == top_pid.get_ylim()


def test_the_design_plots_wrap_at_three_designs_a_row_and_share_their_y_scales(
    figures: list[Figure], tmp_path: Path
) -> None:
    """Issue 23's new-user report, items 11 and 12: six designs in one row made a 3036 px wide picture; panels of one
    quantity on their own scales made a 2 PWM bump look like a 50 PWM one, and the disturbance limit was in the legend
    of panels it was off."""
    from tuner.design.push_plot import plot_pushes

    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)[:4]
    designs = []
    for name in ("paper-lqr-ff-pitch.json", "paper-pid-pitch.json", "paper-lqr-pitch.json") * 2:
        gf = load_gain_file(EXAMPLES / name)
        a = assess_on(gf.servo(), cases, req, rig.sample_time, trajectories=True, rig=rig)
        designs.append(SimpleNamespace(axis="pitch", controller=gf.controller, assessment=a, cases=cases, goal=None,
                                       servo=gf.servo()))  # fmt: skip
    design_plot.plot_axis(designs, req, tmp_path / "p.png", "paper")  # type: ignore[arg-type]
    plot_pushes(designs, req, tmp_path / "d.png", "paper", rig.sample_time)  # type: ignore[arg-type]
    for fig in figures:
        width, _ = fig.get_size_inches()
        assert width <= plot_grid.COLUMNS * 4.6 + 1e-9  # three designs a row, not six
        shown = [ax for ax in fig.axes if ax.get_visible()]
        assert len(shown) == 2 * len(designs)
        rows = sorted({round(ax.get_position().y0, 3) for ax in shown})
        assert len(rows) == 4  # two rows of designs, each an output panel above a demand panel
        tops = [ax for ax in shown if round(ax.get_position().y0, 3) in (rows[3], rows[1])]
        bottoms = [ax for ax in shown if ax not in tops]
        assert len({ax.get_ylim() for ax in tops}) == 1 and len({ax.get_ylim() for ax in bottoms}) == 1
    pushed = figures[1]
    for ax in pushed.axes:
        low, high = ax.get_ylim()
        for line in ax.get_lines():
            if str(line.get_label()).startswith("spec: peak"):  # a limit in the legend is a limit on the plot
                assert low <= float(line.get_ydata()[0]) <= high
