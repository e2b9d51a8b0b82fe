"""Two LOW findings of issue 20's hostile trial: what an open-loop run says of the spin check (L1), the silence's digit (L8)."""

from __future__ import annotations

from pathlib import Path

from plant.rig import load_rig
from runtime.profile import Profile, write_profile
from runtime.safety import SafetyLimits, silent


def test_an_open_loop_profile_says_there_is_no_gain_file_to_check_not_skip_spin_check(tmp_path: Path) -> None:
    from tuner.deploy.session import deploy

    notes: list[str] = []
    profile = write_profile(tmp_path / "quiet.csv", Profile((0.0,), 1.0, excitations={"pitch": (0.0,)}))
    result = deploy([], load_rig("paper"), profile=profile, log=tmp_path / "run.csv",
                    notify=lambda kind, line: notes.append(line))  # fmt: skip
    plan = next(n for n in notes if n.startswith("run 1:"))
    assert "--skip-spin-check" not in plan and "no gain file" in plan, plan
    outcome = result.sessions[0].spin_check
    assert "--skip-spin-check" not in outcome and "no gain file" in outcome, outcome


def test_a_sensor_silence_just_over_its_limit_reads_as_over_it() -> None:
    """50.4 ms against a 50 ms limit: the message must not say "50 ms (limit 50 ms)"."""
    assert silent(1.0504, 1.0, SafetyLimits(silence=0.050)) == "no sensor sample for 50.4 ms (limit 50 ms)"
