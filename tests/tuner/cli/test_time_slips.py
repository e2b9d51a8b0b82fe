"""Unit-slip guards on the time options (issue 23): a number of seconds that reads as milliseconds is refused.

`tune design --settling 600` (meant as 600 ms) was accepted and "met"; `tune virtual-rig --watchdog 50` (meant as
the protocol's 50 ms) ran a rig that never timed out. Both are refused with one line and exit 2 unless --force.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant.errors import InputError
from plant.rig import load_rig
from tuner.design.knob import check_settling
from tuner.judge.spec import load_spec


def tune(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """The `tune` CLI as a user runs it, in a fresh process."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
    return subprocess.run([sys.executable, "-m", "tuner", *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=timeout, check=False)  # fmt: skip


def one_line(run: subprocess.CompletedProcess[str]) -> str:
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    return lines[0]


def test_settling_600_is_refused_as_milliseconds_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "gains"
    line = one_line(tune("design", "--axis", "pitch", "--controller", "lqr", "--settling", "600", "--out", out))
    assert line.startswith("tune: error: option: --settling = 600.0: expected "), line
    # the paper spec's pitch horizon is 5 s (tuner/specs/paper.toml); 600 ms is 0.6 s
    assert "at most 5 s" in line and "600 ms would be 0.6 s" in line and "--force" in line
    assert not out.exists()


def test_a_settling_target_inside_the_horizon_passes_the_guard_and_force_takes_a_slip_as_given() -> None:
    rig, spec = load_rig("paper"), load_spec(None)
    check_settling(1.5, rig, spec, ("pitch",))  # a plausible target: not refused
    with pytest.raises(InputError, match="unit slip"):
        check_settling(600.0, rig, spec, ("pitch", "yaw"))
    with pytest.raises(InputError, match="at most 15 s"):  # yaw's horizon is 15 s: 20 s is beyond it
        check_settling(20.0, rig, spec, ("yaw",))
    check_settling(600.0, rig, spec, ("pitch", "yaw"), force=True)


def test_watchdog_50_is_refused_as_milliseconds() -> None:
    line = one_line(tune("virtual-rig", "--watchdog", "50", "--duration", "0.5", "--no-realtime"))
    assert line.startswith("tune: error: option: --watchdog = 50.0: expected the rig's command timeout in seconds, at most 1 s")
    assert "50 ms would be 0.05 s" in line and "--force" in line


def test_watchdog_50_with_force_runs_the_rig() -> None:
    run = tune("virtual-rig", "--watchdog", "50", "--force", "--duration", "0.5", "--no-realtime", timeout=120)
    assert run.returncode == 0, run.stderr
    assert Path(run.stdout.splitlines()[0]).as_posix().startswith("/dev/pts/")  # a real pseudo-terminal was opened
