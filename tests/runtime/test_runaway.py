"""The runaway stop and the spin check (issue 20): the reversed-spin virtual rig over a real pty, and the tube of predictions.

Real time against `tune virtual-rig` in a process of its own (both at the ordinary priority), with limits
relaxed (1 s) where they are not what is tested; what is asserted is which fault ended the run, the rig's own
yaw rate (the simulator's state, from its ``--report``, not the PC's log), and the safe stop, never a timing.
An attempt in which the machine held the rig or the loop up beyond those limits is run again (at most three in
all, tests/realtime_runs.py); the verdict is the first scheduled attempt's.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import control
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import Rig, load_rig
from realtime_runs import HeldUp, RigProcess, until_scheduled, virtual_rig
from runtime.loop import LoopConfig
from runtime.profile import Profile, multistep, write_profile
from runtime.runaway import MARGIN, RunawayWatch, Tube
from runtime.runlog import read_log
from runtime.safety import Fault, SafetyLimits
from support import write_paper_designs
from tuner.deploy.prediction import tube
from tuner.deploy.session import deploy
from tuner.deploy.validate import judge
from tuner.gainfile import load_gain_file

CONFIG = LoopConfig(preflight=0.2, ramp=0.3)
RELAXED = SafetyLimits(silence=1.0, status_silence=2.0)
DEG = math.radians(1.0)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


@pytest.fixture(scope="module")
def gains(rig: Rig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_paper_designs(tmp_path_factory.mktemp("gains"), rig)


def _yaw_steps(tmp_path: Path) -> Path:
    """1 s at rest, then a 30 deg/s yaw-rate step held 4 s."""
    return write_profile(tmp_path / "yaw.csv", Profile((0.0, 1.0), 5.0, references={"yaw": (0.0, 30 * DEG)}))


WATCHDOG = "0.5"  # the rig's, relaxed as the PC's silence is: s


def _held(vr: RigProcess, log: Path) -> float:
    """The longest the machine held the rig (from the PC's first frame on) plus the longest it held the loop (between two
    ticks) [s]: the two can fall back to back, and a silence the PC sees is then their sum.

    Only the hold-ups from the PC's first frame on count: before it (this process judging the gain files, the rig
    disarmed and nobody listening) nothing of the run could be affected.
    """
    t = read_log(log)["t"] if log.exists() else np.zeros(1)
    return float(vr.report["longest_contact_gap"]) + float(np.max(np.diff(t), initial=0.0))


def _judge_only_what_was_scheduled(vr: RigProcess, log: Path, faults: tuple[Fault, ...] = ()) -> None:
    """Raise :class:`HeldUp` for a run the machine held up beyond the relaxed limits (and something else stopped)."""
    held = _held(vr, log)
    if held >= min(RELAXED.silence, float(WATCHDOG)) and not any(f.kind == "runaway" for f in faults):
        raise HeldUp(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms")


def test_a_reversed_spin_is_refused_at_the_spin_check_before_any_step(
    rig: Rig, gains: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    profile = _yaw_steps(tmp_path)

    def attempt(n: int) -> tuple[InputError, str, Path]:
        log = tmp_path / f"run-{n}.csv"
        caught: InputError | None = None
        with virtual_rig(tmp_path, "--fault", "spin-reversed", "--watchdog", WATCHDOG) as vr:
            try:
                deploy([gains / "paper-pi-yaw.json"], rig, port=vr.path, profile=profile, log=log,
                       limits=RELAXED, config=CONFIG, realtime=False)  # fmt: skip
            except InputError as exc:
                caught = exc
        if caught is None:
            _judge_only_what_was_scheduled(vr, log)
        elif "spin check yaw (response / predicted) = -" not in str(caught) and (held := _held(vr, log)) > 1.5 * rig.sample_time:
            # refused for a response too small: a pulse the machine did not play out in time
            raise HeldUp(f"refused with the check's periods held up ({held * 1e3:.0f} ms): {str(caught)[:80]}")
        assert caught is not None, "the run was not refused"
        return caught, vr.path, log

    caught, port, log_path = until_scheduled(request, attempt)
    line = str(caught)
    assert "\n" not in line and line.startswith(f"{port}: spin check yaw (response / predicted) = -")
    assert "raising motors 1, 3 and lowering 2, 4" in line and "wrong way" in line and "--skip-spin-check" in line
    log = read_log(log_path)  # written: the check's ticks and the safe stop
    assert "run" not in set(log["phase"]) and "spin_check" in set(log["phase"])  # no step was flown
    assert log["phase"][-1] == "disarmed" and list(log["fault"]).count("spin_check") == 1


def test_with_the_check_skipped_a_reversed_spin_is_stopped_as_a_runaway_below_180_deg_s(
    rig: Rig, gains: Path, tmp_path: Path, check_safe_stop: object, request: pytest.FixtureRequest
) -> None:
    """A stop the loop could not make in time (deadlines it missed in the half second before it, the rig holding the
    last command meanwhile) is the machine's, and that attempt is run again; any other peak at 180 deg/s fails."""

    profile = _yaw_steps(tmp_path)

    def attempt(n: int) -> tuple[tuple[Fault, ...], float, Path]:
        log = tmp_path / f"run-{n}.csv"
        with virtual_rig(tmp_path, "--fault", "spin-reversed", "--watchdog", WATCHDOG) as vr:
            result = deploy([gains / "paper-pi-yaw.json"], rig, port=vr.path, profile=profile, log=log,
                            limits=RELAXED, config=CONFIG, spin_check=False, realtime=False)  # fmt: skip
            time.sleep(1.0)  # the rig coasts on after the stop: its peak rate is taken from its own state
        faults = result.sessions[0].summary.faults
        _judge_only_what_was_scheduled(vr, log, faults)
        peak = math.degrees(float(vr.report["peak_yaw_rate"]))
        rows = read_log(log)
        stop = np.nonzero(rows["fault"] == "runaway")[0]
        if peak >= 180.0 and stop.size and (missed := _missed_before(rows, int(stop[0]), 0.5, rig.sample_time)):
            raise HeldUp(f"the loop missed {missed} deadlines in the 0.5 s before the runaway stop (peak {peak:.0f} deg/s)")
        return faults, peak, log

    faults, peak, log = until_scheduled(request, attempt)
    assert [f.kind for f in faults] == ["runaway"], faults
    assert peak < 180.0  # the bound; unstopped it runs to some 440 deg/s
    check_safe_stop(log, "runaway")  # type: ignore[operator]


def test_a_healthy_run_with_imu_noise_raises_no_runaway(rig: Rig, gains: Path, tmp_path: Path) -> None:
    """The nonlinear simulator, lock-step, noise on, a step on every axis: nothing diverges from the tubes."""
    files = [gains / f"{name}.json" for name in ("paper-lqr-ff-pitch", "paper-lqr-ff-roll", "paper-pi-yaw")]
    profile = write_profile(tmp_path / "steps.csv", Profile((0.0, 1.0, 4.0, 7.0, 10.0), 14.0, references={
        "pitch": (0.0, 10 * DEG, 0.0, 0.0, 0.0), "roll": (0.0, 0.0, -10 * DEG, 0.0, 0.0),
        "yaw": (0.0, 0.0, 0.0, 30 * DEG, -30 * DEG)}))  # fmt: skip
    result = deploy(files, rig, profile=profile, noise=True, log=tmp_path / "run.csv")
    summary = result.sessions[0].summary
    assert summary.completed and summary.faults == (), summary.faults
    assert "spin_check" in set(read_log(tmp_path / "run.csv")["phase"])  # the check ran, and passed


def _missed_before(log: dict[str, np.ndarray], row: int, window: float, sample_time: float) -> int:
    """Deadlines the loop missed in the ``window`` [s] before ``row`` of its log (gaps between the ticks it served)."""
    t = log["t"]
    inside = (t > t[row] - window - 1e-9) & (np.arange(t.size) <= row)
    gaps = np.diff(t[inside])
    return int(np.sum(np.maximum(np.round(gaps / sample_time) - 1, 0)))


def test_the_default_steps_on_the_simulator_with_imu_noise_raise_no_runaway(rig: Rig, gains: Path, tmp_path: Path) -> None:
    """`tune deploy --sim --noise`'s default: the full steps profile (4 steps per axis at the spec's size), lock-step."""
    files = [gains / f"{name}.json" for name in ("paper-lqr-ff-pitch", "paper-lqr-ff-roll", "paper-pi-yaw")]
    result = deploy(files, rig, noise=True, log=tmp_path / "run.csv")
    summary = result.sessions[0].summary
    assert summary.completed and summary.faults == (), summary.faults
    assert len(result.sessions[0].steps) == 12  # every step of the profile was flown, and watched against its tube


def test_the_default_steps_over_the_pty_against_the_noisy_virtual_rig_raise_no_runaway(
    rig: Rig, gains: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """`tune deploy --port` against `tune virtual-rig --noise`, the full steps profile in real time (about 105 s).

    A runaway is judged only where the machine served the loop: a stop that came after deadlines the loop missed in
    the half second before it (the rig held the last command meanwhile) measured the machine, and so does any other
    fault that ended the run with the rig or the loop held beyond the relaxed limits: such an attempt is run again.
    """
    files = [gains / f"{name}.json" for name in ("paper-lqr-ff-pitch", "paper-lqr-ff-roll", "paper-pi-yaw")]

    def attempt(n: int) -> tuple[object, int]:
        log = tmp_path / f"run-{n}.csv"
        with virtual_rig(tmp_path, "--noise", "--watchdog", WATCHDOG) as vr:
            result = deploy(files, rig, port=vr.path, log=log, limits=RELAXED, config=CONFIG, realtime=False)
        summary = result.sessions[0].summary
        rows = read_log(log)
        runaway = np.nonzero(rows["fault"] == "runaway")[0]
        if runaway.size and (missed := _missed_before(rows, int(runaway[0]), 0.5, rig.sample_time)):
            raise HeldUp(f"the loop missed {missed} deadlines in the 0.5 s before the runaway stop")
        assert "runaway" not in {f.kind for f in summary.faults}, summary.faults
        _judge_only_what_was_scheduled(vr, log, summary.faults)
        return summary, len(result.sessions[0].steps)

    summary, steps = until_scheduled(request, attempt)
    assert summary.completed and summary.faults == (), summary.faults  # type: ignore[attr-defined]
    assert steps == 12


def test_the_nominal_closed_loop_lies_inside_the_tube(rig: Rig, gains: Path) -> None:
    """python-control's closed loop of the yaw PI on the nominal Eq. 20 model, played over a multistep, inside the tube."""
    gf = load_gain_file(gains / "paper-pi-yaw.json")
    profile = multistep({"yaw": (30 * DEG, 15.0)})
    t_run = tube(judge(gf, rig), profile, rig.sample_time)
    ts, kp, ki = rig.sample_time, gf.gains["kp"], gf.gains["ki"]
    plant = control.tf([306.0 * rig.torque.gain], [rig.torque.tau * 1.0, 1.0 + rig.torque.tau * 1.196, 1.196])
    discrete = control.c2d(plant, ts, "zoh") * control.tf([1.0], [1.0, 0.0], ts)  # one sample of computational delay
    law = control.tf([kp + ki * ts, -kp], [1.0, -1.0], ts)  # u = kp e + I, I += ki Ts e (integrate first)
    loop = control.feedback(law * discrete, 1)
    n = t_run.lower.size
    t = np.arange(n) * ts
    r = np.array([profile.reference("yaw", profile.index(x)) for x in t])
    y = control.forced_response(loop, T=t, U=r).outputs
    assert np.all(y >= t_run.lower - 1e-6) and np.all(y <= t_run.upper + 1e-6)
    assert (t_run.upper - t_run.lower).max() > 1 * DEG  # the uncertainty set widens it: not a single line
    assert t_run.margin == MARGIN["yaw"]


def test_a_divergence_must_last_the_hold_time_to_be_a_runaway() -> None:
    flat = Tube(np.zeros(10), np.zeros(10), margin=0.1)
    watch = RunawayWatch({"yaw": flat}, hold=0.05)
    assert watch.check(0.00, 0, {"yaw": 0.2}) is None  # outside, but only just begun
    assert watch.check(0.03, 3, {"yaw": 0.05}) is None  # back inside: the count starts again
    assert watch.check(0.04, 4, {"yaw": -0.2}) is None
    assert watch.check(0.08, 8, {"yaw": -0.3}) is None  # 40 ms outside
    complaint = watch.check(0.09, 9, {"yaw": -0.3})  # 50 ms
    assert complaint is not None and complaint.startswith("yaw rate -17.2 deg/s for 50 ms outside")
