"""The spin check on an axis unstable without its law (issue 20): the inverted example rig's pitch and roll.

Such an axis is pulsed first, open loop for a short window only (:data:`runtime.spin_check.UNSTABLE_PULSE`
each half, no rest), judged at once, then held at 0 by its own law. The bound its excursion keeps,
:data:`runtime.spin_check.UNSTABLE_BOUND`, is checked here against python-control's responses of the
rig's uncertainty set, and against the simulated rig's own attitude (its state, not the PC's estimate):
lock-step on the nonlinear simulator, healthy and with the pitch and roll torques reversed; in real time
against `tune virtual-rig` (a process of its own) over a real pty with its IMU turned round (`--fault imu-rotated`)
and with its motors spinning the other way (`--fault spin-reversed`). A real-time run asserts the verdict always
(an attempt the machine held beyond the relaxed limits is run again), and the bound only where the machine
scheduled the rig and the loop at every period of the check: a period the PC missed leaves the rig on the
pulse's last command, which is the machine's doing, not the check's.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import Rig, load_rig
from plant.simulator import sim_params
from plant.uncertainty import scenarios
from realtime_runs import HeldUp, until_scheduled, virtual_rig
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock
from runtime.loop import Loop, LoopConfig
from runtime.mixer import HOVER_PWM
from runtime.profile import Profile, write_profile
from runtime.runlog import RunLog, read_log
from runtime.safety import SafetyLimits
from runtime.spin_check import UNSTABLE_BOUND, UNSTABLE_HOLD, UNSTABLE_PULSE
from support import EXAMPLE_RIGS, write_paper_designs
from tuner.deploy.prediction import spin_check
from tuner.deploy.session import deploy
from tuner.deploy.validate import law_for
from tuner.gainfile import load_gain_file

DEG = math.radians(1.0)
BOUND = UNSTABLE_BOUND * DEG
RELAXED = SafetyLimits(silence=1.0, status_silence=2.0)
CONFIG = LoopConfig(preflight=0.2, ramp=0.3)


@pytest.fixture(scope="module")
def rig() -> Rig:
    rig = load_rig(EXAMPLE_RIGS / "inverted.toml")
    assert max(np.roots(rig.nominal_model("pitch")[1].den).real) > 0  # open-loop unstable
    return rig


@pytest.fixture(scope="module")
def gains(rig: Rig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's designs judged on the inverted rig: they hold it, but miss the spec on its worst scenarios (overshoot),
    so every deploy here is forced (``force=True``, `--force`): what is tested is the check, not the design."""
    return write_paper_designs(tmp_path_factory.mktemp("gains"), rig)


def _files(gains: Path, *axes: str) -> list[Path]:
    names = {"pitch": "paper-lqr-ff-pitch", "roll": "paper-lqr-ff-roll", "yaw": "paper-pi-yaw"}
    return [gains / f"{names[a]}.json" for a in axes]


def _pitch_step(tmp_path: Path) -> Path:
    """0.5 s at rest, a 10 deg pitch step held 3 s, back to 0 for 3 s."""
    return write_profile(tmp_path / "pitch.csv", Profile((0.0, 0.5, 3.5), 6.5, references={"pitch": (0.0, 10 * DEG, 0.0)}))


def test_an_unstable_axis_is_pulsed_first_in_a_window_whose_excursion_is_bounded_on_every_scenario(rig: Rig) -> None:
    check = spin_check(rig, ["yaw", "roll", "pitch"])
    assert [(p.axis, p.unstable) for p in check.pulses] == [("pitch", True), ("roll", True), ("yaw", False)]
    ts = rig.sample_time
    for p in check.pulses[:2]:
        window = len(p.predicted)
        assert window == round(2 * UNSTABLE_PULSE / ts) and len(p.commands) == window + round(UNSTABLE_HOLD / ts)
        u = np.array(p.commands[:window])
        assert np.all(np.abs(u) == p.amplitude) and p.amplitude <= 0.2 * rig.u_max and np.all(np.array(p.commands[window:]) == 0)
        t = np.arange(window + 1) * ts
        worst = 0.0
        for sc in scenarios(rig, p.axis):  # python-control's ZOH of each scenario, the delay as samples of z^-1
            axis = control.tf([sc.actuator.gain], [sc.actuator.tau, 1.0]) * control.tf(list(sc.plant.num), list(sc.plant.den))
            delayed = control.c2d(axis, ts, "zoh") * control.tf([1.0], [1.0] + [0.0] * sc.delay, ts)
            y = control.forced_response(delayed, T=t, U=np.append(u, 0.0)).outputs
            worst = max(worst, float(np.max(np.abs(y))))
        assert 2.5 * DEG < worst <= BOUND  # the stated bound holds on every scenario, and is not loose by far
        # the nominal prediction the verdict fits to: python-control's response of the nominal model
        nominal = rig.nominal_model(p.axis)[1]
        plant = control.tf([rig.thrust.gain], [rig.thrust.tau, 1.0]) * control.tf(list(nominal.num), list(nominal.den))
        y0 = control.forced_response(control.c2d(plant, ts, "zoh") * control.tf([1.0], [1.0] + [0.0] * rig.delay, ts),
                                     T=t[:-1], U=u).outputs  # fmt: skip
        assert np.allclose(y0, p.predicted, atol=1e-4 * DEG) and abs(max(map(abs, p.predicted)) - 3 * DEG) < 1e-9


def test_on_the_simulator_the_inverted_rig_passes_the_check_and_flies_every_step_without_a_runaway(
    rig: Rig, gains: Path, tmp_path: Path
) -> None:
    result = deploy(_files(gains, "pitch", "roll", "yaw"), rig, log=tmp_path / "run.csv", noise=True, force=True)
    summary = result.sessions[0].summary
    assert summary.completed and summary.faults == (), summary.faults
    log = read_log(tmp_path / "run.csv")
    check = log["phase"] == "spin_check"
    assert check.any() and (log["phase"] == "run").any()
    for axis in ("pitch", "roll"):  # the simulator's own attitude: held within the bound through the whole check
        assert np.max(np.abs(log[f"rig_{axis}"][check])) <= BOUND, axis
    assert {s.axis for s in result.sessions[0].steps} == {"pitch", "roll", "yaw"}


def test_on_the_simulator_a_reversed_pitch_is_refused_at_its_pulse_inside_the_bound(
    rig: Rig, gains: Path, tmp_path: Path, check_safe_stop: object
) -> None:
    """The simulator's pitch and roll torques reversed (thrust per PWM negated about hover), lock-step: refused on pitch."""
    clock = LockstepClock()
    params = sim_params(rig, hover=HOVER_PWM)
    backend = SimRig(rig, clock, params=dataclasses.replace(params, thrust_gain=-params.thrust_gain), send_attitude=True)
    laws = {a: law_for(load_gain_file(f), rig) for a, f in zip(("pitch", "roll"), _files(gains, "pitch", "roll"), strict=True)}
    profile = Profile((0.0, 1.0), 4.0, references={"pitch": (0.0, 10 * DEG)})
    config = LoopConfig(sample_time=rig.sample_time)
    loop = Loop(backend, clock, laws, profile, log=RunLog(tmp_path / "run.csv"), config=config,
                spin_check=spin_check(rig, ["pitch", "roll"]))  # fmt: skip
    summary = loop.run()
    assert [f.kind for f in summary.faults] == ["spin_check"], summary.faults
    assert summary.refusal is not None and summary.refusal.axis == "pitch" and summary.refusal.gain < 0
    assert "raising motors 1, 2 and lowering 3, 4" in summary.refusal.line()
    log = read_log(tmp_path / "run.csv")
    assert "run" not in set(log["phase"])
    i = check_safe_stop(tmp_path / "run.csv", "spin_check", lockstep=True)  # type: ignore[operator]
    assert np.max(np.abs(log["rig_pitch"][: i + 1])) <= BOUND  # up to the refusal: the open-loop window only
    assert np.max(np.abs(log["rig_pitch"][: i + 1])) > 1 * DEG  # and it did move


def _scheduled(report: dict[str, float], summary_period_max: float, sample_time: float) -> bool:
    """Whether the machine served the rig and the loop at every period once the PC spoke (a 1.5-period slack)."""
    return max(report["longest_contact_gap"], summary_period_max) <= 1.5 * sample_time


@pytest.mark.parametrize(
    ("fault", "axes", "refused", "motors"),
    [
        ("imu-rotated", ("pitch", "roll"), "pitch", "raising motors 1, 2 and lowering 3, 4"),  # refused at the pitch pulse
        # pitch and roll pass their windows and their laws hold them through yaw's doublet; refused at yaw
        ("spin-reversed", ("pitch", "roll", "yaw"), "yaw", "raising motors 1, 3 and lowering 2, 4"),
    ],
)
def test_on_the_virtual_rig_a_misbuilt_rig_is_refused_at_its_axis_inside_the_bound(
    rig: Rig, gains: Path, tmp_path: Path, request: pytest.FixtureRequest, fault: str, axes: tuple[str, ...], refused: str,
    motors: str,
) -> None:  # fmt: skip
    """`tune virtual-rig --fault imu-rotated` (the IMU turned round) and `--fault spin-reversed`, in a process of its own.

    An attempt not refused with the rig or the loop held beyond the relaxed limits is run again (tests/realtime_runs.py).
    """

    profile = _pitch_step(tmp_path)

    def attempt(n: int) -> tuple[InputError, str, Path, dict[str, float]]:
        log = tmp_path / f"run-{n}.csv"
        caught: InputError | None = None
        with virtual_rig(tmp_path, "--fault", fault, "--watchdog", "0.5", rig=EXAMPLE_RIGS / "inverted.toml") as vr:
            try:
                deploy(_files(gains, *axes), rig, port=vr.path, profile=profile, log=log, limits=RELAXED,
                       config=CONFIG, realtime=False, force=True)  # fmt: skip
            except InputError as exc:
                caught = exc
        t = read_log(log)["t"]
        held = vr.report["longest_contact_gap"] + float(np.max(np.diff(t), initial=0.0))  # back to back, at worst
        if caught is None and held >= min(RELAXED.silence, 0.5):
            raise HeldUp(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms")
        if caught is not None and f"spin check {refused} " not in str(caught) and held > 1.5 * rig.sample_time:
            # refused on another axis, or for a response too small: a pulse the machine did not play out in time
            raise HeldUp(f"refused with the check's periods held up ({held * 1e3:.0f} ms): {str(caught)[:80]}")
        assert caught is not None, f"the run was not refused: faults {set(read_log(log)['fault'].tolist())}"
        return caught, vr.path, log, vr.report

    caught, port, path, report = until_scheduled(request, attempt)
    log = read_log(path)
    assert str(caught).startswith(f"{port}: spin check {refused} (response / predicted) = -")
    assert motors in str(caught) and "wrong way" in str(caught)
    assert "run" not in set(log["phase"]) and log["phase"][-1] == "disarmed"
    period = float(np.max(np.diff(log["t"]))) if log["t"].size > 1 else 0.0
    if _scheduled(report, period, rig.sample_time):  # the bound only where every period of the check was served
        assert report["peak_tilt_armed"] <= BOUND  # the rig's own tilt while armed: the window, the refusal, the stop
