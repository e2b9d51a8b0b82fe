"""Closed-loop identification (`tune identify --closed-loop GAIN_FILE`): the simulated rig under a known law, IMU noise on.

The plant is known because the simulator is built from it (:func:`plant.simulator.sim_params` makes the
nonlinear rig's small-angle pitch axis equal the rig file's model exactly): a rig whose pitch differs
from the paper's by +30 % in gain and stiffness, and the inverted rig (open-loop unstable, a pole at
+2.8 1/s). Each run is a reference PRBS of ±4 deg under the paper's LQR-FF gains (Fig. 17) or a
stiffer LQR for the inverted rig, 12 s of simulated flight, lock-step, seeded.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from plant import excitation
from plant.rig import Rig, load_rig, rig_from_text
from plant.simulator import MPU6050_NOISE
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock
from runtime.loop import Loop, LoopConfig
from runtime.profile import Profile
from runtime.runlog import RunLog
from tuner.gainfile import GainFile, write_gain_file
from tuner.identify.identification import identify_logs

ROOT = Path(__file__).resolve().parents[3]
PAPER_PITCH = "num = [60.0], den = [1.0, 3.3, 13.6]"
OFF = "num = [78.0], den = [1.0, 3.3, 17.68]"  # Eq. 15 with gain and stiffness +30 %


def off_rig() -> Rig:
    return rig_from_text((ROOT / "plant" / "rigs" / "paper.toml").read_text().replace(PAPER_PITCH, OFF), "off.toml")


def fly(true: Rig, gains: dict[str, object], out: Path, *, seed: int = 1, duration: float = 12.0) -> tuple[Path, Path]:
    """A reference PRBS under the law of ``gains`` on the simulated ``true`` rig: (gain file, run log)."""
    gain_file = write_gain_file(out / "law.json", GainFile("pitch", "lqr-ff", 0.01, 50.0, gains, {}))
    t, r = excitation.prbs(duration, 0.01, math.radians(4.0), seed=seed, min_hold=0.3)
    changes = np.flatnonzero(np.r_[True, np.diff(r[:-1]) != 0.0])
    profile = Profile((0.0, *(1.0 + float(t[i]) for i in changes)), 1.0 + duration,
                      references={"pitch": (0.0, *(float(r[i]) for i in changes))})  # fmt: skip
    clock = LockstepClock()
    log = out / "run.csv"
    law = GainFile("pitch", "lqr-ff", 0.01, 50.0, gains, {}).servo()
    summary = Loop(SimRig(true, clock, noise=MPU6050_NOISE, seed=seed), clock, {"pitch": law}, profile, log=RunLog(log),
                   config=LoopConfig(sample_time=true.sample_time)).run()  # fmt: skip
    assert summary.completed, summary.faults
    return gain_file, log


def errors(found: tuple[float, ...], true: tuple[float, ...]) -> list[float]:
    return [abs(a / b - 1.0) for a, b in zip(found, true, strict=True)]


def test_a_plant_30_percent_off_the_rig_file_is_identified_within_5_percent_under_feedback(tmp_path: Path) -> None:
    true = off_rig()
    gain_file, log = fly(true, {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, tmp_path)
    ident = identify_logs(log, "pitch", load_rig("paper"), closed_loop=gain_file)  # the rig file the user has: Eq. 15
    m = ident.model
    assert max(errors((*m.num, *m.den[1:]), (78.0, 3.3, 17.68))) < 0.05, (m.num, m.den)
    assert ident.estimation.fit > 80.0  # the noise-free closed loop predicts the run
    assert all(0.05 <= v < 0.2 for v in ident.spreads.values())  # the data's range, floored at ±5 %


def test_the_open_loop_unstable_inverted_rig_is_identified_within_5_percent(tmp_path: Path) -> None:
    inverted = load_rig(ROOT / "examples" / "rigs" / "inverted.toml")
    _, plant = inverted.nominal_model("pitch")  # the first-principles model of Eq. 13 with cg_offset < 0
    assert max(np.roots(plant.den).real) > 2.0
    gain_file, log = fly(inverted, {"K": [60.0, 9.0], "ki": 50.0, "kff": 20.0}, tmp_path)
    m = identify_logs(log, "pitch", inverted, closed_loop=gain_file).model
    assert max(errors((*m.num, *m.den[1:]), (*plant.num, *plant.den[1:]))) < 0.05, (m.num, m.den)
    assert max(p.real for p in m.poles) > 2.0  # the unstable pole is found


def test_tune_identify_closed_loop_writes_the_rig_file_and_refuses_another_axis_law(tmp_path: Path) -> None:
    gain_file, log = fly(off_rig(), {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, tmp_path, seed=2, duration=8.0)
    env = {"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, "-m", "tuner", "identify", str(log), "--axis", "pitch", "--closed-loop",
                          str(gain_file), "--write", str(tmp_path / "rig.toml")],
                         capture_output=True, text=True, env=env, cwd=tmp_path, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    data = tomllib.loads((tmp_path / "rig.toml").read_text())
    model = data["models"]["pitch"]["identified"]
    assert max(errors((*model["num"], *model["den"][1:]), (78.0, 3.3, 17.68))) < 0.05
    assert data["identification"]["pitch"]["method"] == "closed-loop instrumental variables"
    roll_law = GainFile("roll", "lqr-ff", 0.01, 50.0, {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, {})
    roll = write_gain_file(tmp_path / "roll.json", roll_law)
    refused = subprocess.run([sys.executable, "-m", "tuner", "identify", str(log), "--axis", "pitch", "--closed-loop",
                              str(roll)], capture_output=True, text=True, env=env, cwd=tmp_path, check=False)  # fmt: skip
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "roll.json: axis = 'roll'" in refused.stderr


@pytest.mark.parametrize("column", ["ref_pitch", "demand_pitch"])
def test_a_log_without_the_loops_columns_is_one_line(tmp_path: Path, column: str) -> None:
    gain_file, log = fly(off_rig(), {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, tmp_path, duration=3.0)
    lines = log.read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index(column)
    log.write_text("\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != drop) for line in lines) + "\n")
    from plant.errors import InputError

    with pytest.raises(InputError) as err:
        identify_logs(log, "pitch", load_rig("paper"), closed_loop=gain_file)
    assert err.value.field == column


def test_ticks_the_loop_missed_are_filled_and_too_many_refused(tmp_path: Path) -> None:
    """A real-time loop held up past a deadline skips a tick (no row): a few are filled in, a long gap is refused."""
    gain_file, log = fly(off_rig(), {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, tmp_path)
    lines = log.read_text().splitlines()
    run = [i for i, line in enumerate(lines) if ",run," in line]
    skipped = {run[300], run[700], run[701], run[1100]}  # overruns: one tick, two in a row, one
    log.write_text("\n".join(line for i, line in enumerate(lines) if i not in skipped) + "\n")
    m = identify_logs(log, "pitch", load_rig("paper"), closed_loop=gain_file).model
    assert max(errors((*m.num, *m.den[1:]), (78.0, 3.3, 17.68))) < 0.05, (m.num, m.den)
    gap = set(run[500:510])
    log.write_text("\n".join(line for i, line in enumerate(lines) if i not in gap) + "\n")
    from plant.errors import InputError

    with pytest.raises(InputError) as err:
        identify_logs(log, "pitch", load_rig("paper"), closed_loop=gain_file)
    assert err.value.field == "t" and "10 of" in str(err.value.value)


def test_an_open_loop_log_given_a_law_says_it_ran_without_one(tmp_path: Path) -> None:
    law = GainFile("pitch", "lqr-ff", 0.01, 50.0, {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, {})
    gain_file = write_gain_file(tmp_path / "law.json", law)
    clock = LockstepClock()
    profile = Profile((0.0, 1.0, 2.0), 3.0, excitations={"pitch": (0.0, 1.0, -1.0)})
    log = tmp_path / "open.csv"
    Loop(SimRig(load_rig("paper"), clock), clock, {}, profile, log=RunLog(log), config=LoopConfig(sample_time=0.01)).run()
    from plant.errors import InputError

    with pytest.raises(InputError) as err:
        identify_logs(log, "pitch", load_rig("paper"), closed_loop=gain_file)
    assert err.value.field == "demand_pitch" and "without a law" in err.value.expected
