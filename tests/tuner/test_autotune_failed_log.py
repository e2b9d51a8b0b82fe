"""`tune autotune` keeps the log of a flight that faulted (issue 20's hostile trial, M5), and writes nothing else.

The staging directory goes with a failed autotune; the faulted flight's log is moved out of it first, beside
the output directory, and named in the failure. The fault is made by a yaw-rate ceiling of 0.01 °/s, which the
simulated gyro's noise crosses as soon as the motors spin (the runaway check); the run is the lock-step
simulator's: no timing in it.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from plant.rig import load_rig
from runtime.runlog import read_log
from runtime.safety import SafetyLimits
from support import write_paper_designs
from tuner.autotune.session import StageFailed, run_autotune


def test_a_faulted_excite_flight_leaves_its_log_beside_the_output_and_nothing_else(tmp_path: Path) -> None:
    rig = load_rig("paper")
    hold = write_paper_designs(tmp_path / "gains", rig) / "paper-lqr-ff-pitch.json"
    work = tmp_path / "work"
    work.mkdir()
    with pytest.raises(StageFailed) as caught:
        run_autotune("pitch", rig, work / "out", hold_files=[hold], limits=SafetyLimits(yaw_rate_ceiling=math.radians(0.01)))
    kept = work / "out.excite-failed.csv"
    assert caught.value.stage == "excite" and "fault runaway" in caught.value.reason
    assert f"its log: {kept}" in caught.value.reason
    assert sorted(p.name for p in work.iterdir()) == [kept.name]  # no output set, no staging directory
    log = read_log(kept)
    assert "runaway" in set(log["fault"]) and log["phase"][-1] in ("disarmed", "unconfirmed")
