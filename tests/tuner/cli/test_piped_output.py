"""Output piped to a file (issue 23): no hard wrap, no trailing spaces, scenario names whole; `tune design`'s compact default.

Rich wrapped stdout at 80 columns (or the width of the terminal stderr was on) when stdout was a file, and padded
the table's last column with spaces: a scenario label was split over two lines (``grep`` missed it) and lines ended
in spaces. Each test runs `tune` in a fresh process with stdout a real file, COLUMNS unset, as ``tune ... > log.txt``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def piped(log: Path, *args: str | Path) -> tuple[int, list[str]]:
    """Run `tune` with stdout going into ``log`` (not a terminal); (exit code, the log's lines)."""
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    with log.open("w") as out:
        run = subprocess.run([sys.executable, "-m", "tuner", *map(str, args)], stdout=out, stderr=subprocess.PIPE, text=True,
                             env=env, timeout=900, check=False)  # fmt: skip
    assert "Traceback" not in run.stderr, run.stderr
    return run.returncode, log.read_text().splitlines()


def scenario_labels(gain_file: dict) -> set[str]:  # type: ignore[type-arg]
    """Every scenario label a gain file's prediction names (binding, margins, disturbance)."""
    p = gain_file["predicted"]
    labels = {p["binding"]["scenario"]}
    for block in (p.get("margins", {}).get("worst", {}), p.get("disturbance", {}).get("worst", {})):
        labels |= {v["scenario"] for v in block.values() if isinstance(v, dict) and v.get("scenario")}
    return labels


def test_evaluate_piped_has_whole_lines_and_no_trailing_spaces(tmp_path: Path) -> None:
    code, lines = piped(tmp_path / "log.txt", "evaluate", EXAMPLES)
    assert code == 1  # the paper's PID and LQR fail the spec (its Table 3)
    assert not [ln for ln in lines if ln != ln.rstrip()]
    binds = [ln for ln in lines if " binds (margin " in ln or "): fails " in ln]  # a failing file: every failure named
    assert len(binds) == len(list(EXAMPLES.glob("*.json")))
    for ln in binds:  # each ends with its whole scenario label: "... on identified gain+20% ... delay=1"
        assert ln.rstrip().split(" on ", 1)[1].endswith(("delay=0", "delay=1")), ln
    assert max(len(ln) for ln in lines) > 80  # not wrapped at 80 columns


@pytest.mark.slow
def test_design_piped_is_compact_whole_and_without_trailing_spaces(tmp_path: Path) -> None:
    """`tune design > log.txt`: a line per design and the recommendation, no trailing spaces; with --verbose, the binding
    and margins block, each scenario name whole on its line (the yaw PI: 16 s a run, the same console as any axis)."""
    out = tmp_path / "gains"
    code, lines = piped(tmp_path / "log.txt", "design", "--axis", "yaw", "--controller", "pi", "--out", out)
    assert code == 0
    assert not [ln for ln in lines if ln != ln.rstrip()]
    rows = [ln for ln in lines if ln.startswith("yaw-pi.json ")]
    assert len(rows) == 1 and "worst of 17" in rows[0] and rows[0].endswith("yes")  # one line for the design
    assert "yaw: recommended yaw-pi.json passes" in lines
    assert lines[0] == "tune design: 1 design to tune; a line as each is done"  # no bar when piped: a line per design
    assert sum(ln.startswith("done 1/1 (") and " yaw pi passes " in ln for ln in lines) == 1
    cost = lines[lines.index("yaw: recommended yaw-pi.json passes") + 1:]
    assert any(ln.startswith("  costs: peak |u| ") and "command noise" in ln for ln in cost)  # what it costs
    # the two progress lines, title, head, the design, legend, recommendation, its floors and cost, summary, the hint;
    # and a "still tuning" line a minute while nothing is done (on a loaded machine)
    assert all(ln.startswith("still tuning after ") for ln in lines if "still tuning" in ln)
    assert len([ln for ln in lines if not ln.startswith("still tuning after ")]) <= 12, lines
    assert not any("binds (margin" in ln for ln in lines)  # the binding and margins block is --verbose's

    code, lines = piped(tmp_path / "verbose.txt", "design", "--axis", "yaw", "--controller", "pi", "--out", out, "--force",
                        "--verbose")  # fmt: skip
    assert code == 0
    assert not [ln for ln in lines if ln != ln.rstrip()]
    labels = scenario_labels(json.loads((out / "yaw-pi.json").read_text()))
    binding = json.loads((out / "yaw-pi.json").read_text())["predicted"]["binding"]["scenario"]
    assert any(ln.endswith(f" on {binding}") for ln in lines), binding  # the binding note's scenario, whole, on its line
    for label in labels:  # a label is never split: its head ending one line and its tail starting the next
        head, tail = label.split(" ", 1)[0], label.rsplit(" ", 1)[1]
        for i, ln in enumerate(lines[:-1]):
            assert not (ln.endswith(head) and lines[i + 1].lstrip().startswith(tail)), label
    assert max(len(ln) for ln in lines) > 80  # not wrapped at 80 columns
