"""The PC against a hostile or broken rig over a real pty (issue 20's hostile trial): judged by the frames it sent.

Each rig is :class:`scripted_rig.ScriptedRig` (tests/scripted_rig.py) in a process of its own, keeping the protocol
except where the test bends it. What is asserted is what the PC sent and what it said (faults, the log's
phases), never how long anything took: the limits that are not under test are relaxed (a silence of 1 s),
so the verdicts hold with both cores busy.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import Rig, load_rig
from runtime.backends.serial_rig import SerialRig
from runtime.clock import RealtimeClock
from runtime.laws import LQRGains
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import multistep
from runtime.protocol import Arm, Disarm, Heartbeat, Motors, RigState
from runtime.runlog import RunLog, read_log
from runtime.safety import SafetyLimits
from scripted_rig import Script, ScriptedRig

LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
CONFIG = LoopConfig(preflight=0.2, ramp=0.2, disarm_timeout=3.0, connect_timeout=5.0)
"""A long DISARM wait where a confirmation is expected (bounded: a rig that never confirms ends it)."""
RELAXED = SafetyLimits(silence=1.0, status_silence=2.0)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


def _fly(script: Script, path: Path, config: LoopConfig = CONFIG, seconds: float = 1.0) -> tuple[Summary, ScriptedRig]:
    profile = multistep({"pitch": (math.radians(2.0), seconds)}, quiet=0.2).until(seconds)
    rig = ScriptedRig(script).start()
    try:
        summary = Loop(SerialRig(rig.path), RealtimeClock(), {"pitch": LQR_FF}, profile, log=RunLog(path), config=config,
                       limits=RELAXED).run()  # fmt: skip
    finally:
        rig.stop()
    return summary, rig


def _after_first_disarm(rig: ScriptedRig) -> list[object]:
    kinds = [r.message for r in rig.received]
    first = next(i for i, m in enumerate(kinds) if isinstance(m, Disarm))
    return kinds[first:]


def test_a_lost_disarm_is_sent_again_and_nothing_feeds_the_watchdog_meanwhile(tmp_path: Path) -> None:
    """H1: the rig loses the first two DISARMs; the PC repeats DISARM, sends no HEARTBEAT or MOTORS, and is confirmed."""
    summary, rig = _fly(Script(ignore_disarms=2), tmp_path / "log.csv")
    after = _after_first_disarm(rig)
    assert not any(isinstance(m, (Heartbeat, Motors)) for m in after), [type(m).__name__ for m in after]
    assert sum(isinstance(m, Disarm) for m in after) >= 3
    assert rig.state == RigState.DISARMED
    assert "disarm_unconfirmed" not in [f.kind for f in summary.faults], summary.faults
    assert read_log(tmp_path / "log.csv")["phase"][-1] == "disarmed"


def test_a_rig_that_never_confirms_is_sent_disarm_until_the_wait_ends_never_a_heartbeat(tmp_path: Path) -> None:
    """H1: DISARM every tick for the bounded wait, then ``disarm_unconfirmed`` saying the rig may still be armed."""
    config = LoopConfig(preflight=0.2, ramp=0.2, disarm_timeout=0.3, connect_timeout=5.0)
    summary, rig = _fly(Script(ignore_disarms=math.inf), tmp_path / "log.csv", config)
    after = _after_first_disarm(rig)
    assert not any(isinstance(m, (Heartbeat, Motors)) for m in after), [type(m).__name__ for m in after]
    assert sum(isinstance(m, Disarm) for m in after) >= 2
    assert [f.kind for f in summary.faults][-1] == "disarm_unconfirmed" and "may still be armed" in summary.faults[-1].detail
    assert read_log(tmp_path / "log.csv")["phase"][-1] == "unconfirmed"


def test_a_rig_found_armed_is_disarmed_never_fed_and_the_run_refused(tmp_path: Path) -> None:
    """H2: a rig ARMED before this run armed it gets DISARM and nothing else: no HEARTBEAT, no ARM, no MOTORS."""
    summary, rig = _fly(Script(boot_state=RigState.ARMED), tmp_path / "log.csv")
    kinds = [type(r.message).__name__ for r in rig.received]
    assert not rig.sent(Heartbeat) and not rig.sent(Arm) and not rig.sent(Motors), kinds
    assert rig.sent(Disarm) and rig.state == RigState.DISARMED
    assert [f.kind for f in summary.faults] == ["rig_armed_at_start"], summary.faults
    assert "already ARMED" in summary.faults[0].detail and math.isnan(summary.run_start)


def test_a_disconnect_after_arm_says_the_rig_may_still_be_armed(tmp_path: Path) -> None:
    """M2: the cable pulled while the motors spin: the fault says what §7 says of a dead link."""
    summary, _ = _fly(Script(close_after=0.3), tmp_path / "log.csv", seconds=3.0)
    assert [f.kind for f in summary.faults] == ["disconnect"], summary.faults
    assert "may still be armed" in summary.faults[0].detail and "watchdog (50 ms)" in summary.faults[0].detail
    assert read_log(tmp_path / "log.csv")["phase"][-1] == "lost"


def test_a_rig_that_disarms_itself_mid_run_is_rig_disarmed_not_rig_failsafe(tmp_path: Path) -> None:
    """M4: STATUS DISARMED while the motors spin has its own fault name."""
    summary, _ = _fly(Script(disarm_after=0.3), tmp_path / "log.csv", seconds=3.0)
    assert [f.kind for f in summary.faults][:1] == ["rig_disarmed"], summary.faults
    assert "rig_disarmed" in set(read_log(tmp_path / "log.csv")["fault"])


def test_a_status_period_shorter_than_a_sample_is_refused_at_hello_quoting_it(rig: Rig, tmp_path: Path) -> None:
    """M3: a rig declaring a STATUS every 1 ms is refused with one line (exit 2), nothing logged or armed."""
    from runtime.profile import Profile, write_profile
    from tuner.deploy.session import deploy

    profile = write_profile(tmp_path / "quiet.csv", Profile((0.0,), 1.0, excitations={"pitch": (0.0,)}))
    scripted = ScriptedRig(Script(status_period_ms=1)).start()
    try:
        with pytest.raises(InputError) as caught:
            deploy([], rig, port=scripted.path, profile=profile, log=tmp_path / "run.csv", realtime=False)
    finally:
        scripted.stop()
    assert "status_period_ms = 1: expected 10..200 ms" in str(caught.value)
    assert not scripted.sent(Arm) and not (tmp_path / "run.csv").exists()


@pytest.mark.parametrize(
    ("name", "stamp", "says"),
    [
        ("frozen", lambda k, since_arm: 1000, "did not advance"),  # every sample the same stamp
        ("replayed", lambda k, since_arm: (k // 2) * 10_000, "did not advance"),  # every sample sent twice
        ("backwards", lambda k, since_arm: k * 10_000 - (1_000_000 if since_arm > 0.3 else 0), "went back"),
        ("quarter_rate", lambda k, since_arm: k * 40_000, "advance 4.00 sample periods"),  # 25 Hz declaring 100 Hz
        ("double_rate", lambda k, since_arm: k * 5_000, "advance 0.50 sample periods"),
    ],
)
def test_sensor_stamps_that_do_not_advance_at_the_declared_rate_stop_the_run(
    tmp_path: Path, name: str, stamp: object, says: str
) -> None:
    """M1: stamps frozen, replayed, gone back, or at a rate far from the declared period are the fault ``bad_stamps``."""
    summary, rig = _fly(Script(stamp=stamp), tmp_path / "log.csv", seconds=3.0)  # type: ignore[arg-type]
    assert [f.kind for f in summary.faults][:1] == ["bad_stamps"], summary.faults
    assert says in summary.faults[0].detail and not summary.completed
    if name == "frozen":
        assert not rig.sent(Arm)  # judged from the second sample on, in preflight


def test_repeated_sequence_resets_stop_the_run(tmp_path: Path) -> None:
    """M1b: a rig whose sequence numbers restart every 10th frame is not flown to the end."""
    summary, _ = _fly(Script(seq=lambda n: n % 10), tmp_path / "log.csv", seconds=3.0)
    assert [f.kind for f in summary.faults][:1] == ["sequence_resets"], summary.faults
    assert not summary.completed


def test_a_rig_that_keeps_the_protocol_flies_to_the_end(tmp_path: Path) -> None:
    """The scripted rig unbent: no fault, DISARM confirmed (the checks above do not trip on a healthy link)."""
    summary, rig = _fly(Script(), tmp_path / "log.csv", seconds=3.0)
    assert summary.completed and summary.faults == (), summary.faults
    assert rig.state == RigState.DISARMED and read_log(tmp_path / "log.csv")["phase"][-1] == "disarmed"


def test_the_log_has_the_rigs_stamp_of_the_sample_each_tick_used(tmp_path: Path) -> None:
    """M1: the rig's stamps (multiples of 10 ms from 0, as the scripted rig sends them) are in the log, never going back."""
    _, _ = _fly(Script(), tmp_path / "log.csv")
    stamps = read_log(tmp_path / "log.csv")["rig_stamp"]
    seen = stamps[np.isfinite(stamps)]
    assert seen.size > 0 and np.all(np.diff(seen) >= 0) and np.all(seen % 10_000 == 0)
