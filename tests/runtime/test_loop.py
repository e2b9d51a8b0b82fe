"""The 100 Hz loop and its parts (clock, mixer, estimator, profile, log), in lock-step on the simulator.

The loop is checked against the tuner's batched evaluator (an independent implementation of the
sampled loop: exact ZOH matrices, numba) and against hand derivations: the mixer against DESIGN.md's
sign table, the complementary filter's bias error against its fixed point, the computational delay
by counting ticks.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from plant.rig import Rig, load_rig, rig_from_text
from plant.uncertainty import nominal_scenario
from runtime.backends import Reading
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock, next_tick
from runtime.estimator import Attitude, accel_attitude, filter_step
from runtime.laws import LawState, LQRGains, PIDGains, ServoGains
from runtime.loop import Loop, LoopConfig, Summary
from runtime.mixer import clamp, mix
from runtime.model_following import ModelFollowingGains
from runtime.profile import Profile, ProfileError, multistep, read_profile, write_profile
from runtime.runlog import COLUMNS, RunLog, TickRecord, read_log
from tuner.judge.evaluator import evaluate
from tuner.judge.feedforward import nominal_model

TS = 0.01
LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)  # paper §4.3-4.4, pitch and roll
PI_YAW = PIDGains(10.0, 50.0, 0.0).servo(50.0)  # paper Table 2, yaw
FAST = LoopConfig(preflight=0.1, ramp=0.2)  # short spin-up: the tests are about what follows


def run(rig: Rig, laws: dict[str, ServoGains], profile: Profile, log: Path, config: LoopConfig = FAST, **sim: object) -> Summary:
    clock = LockstepClock()
    return Loop(SimRig(rig, clock, send_attitude=True, **sim), clock, laws, profile, log=RunLog(log), config=config).run()  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


# ---------------------------------------------------------------------- the loop is the evaluator's loop


@pytest.mark.parametrize(
    ("axis", "gains", "column"), [("pitch", LQR_FF, "rig_pitch"), ("yaw", PI_YAW, "yaw_rate"), ("pitch", "2dof", "rig_pitch")]
)
def test_loop_on_the_simulator_is_the_evaluators_nominal_loop(
    rig: Rig, tmp_path: Path, axis: str, gains: ServoGains | str, column: str
) -> None:
    if gains == "2dof":  # the model-following law runs through the same Law interface (issue 10)
        gains = ModelFollowingGains(PIDGains(20.0, 30.0, 4.0, 0.01).servo(50.0), 0.655, nominal_model(rig, axis))
    size, horizon = 0.01, 5.0  # small: the simulator is then its linearisation
    profile = multistep({axis: (size, horizon)}, quiet=0.5)
    config = LoopConfig(preflight=0.1, ramp=0.2, rig_attitude=True)  # exact attitude: the evaluator has no filter
    summary = run(rig, {axis: gains}, profile, tmp_path / "log.csv", config)
    log = read_log(tmp_path / "log.csv")
    t = log["t"] - summary.run_start
    window = (t >= 0.5 - 1e-9) & (t <= 0.5 + horizon + 1e-9)
    expected = evaluate([gains], [nominal_scenario(rig, axis)], size, horizon, sample_time=TS, trajectories=True)
    assert expected.y is not None and expected.u is not None
    np.testing.assert_allclose(log[column][window], expected.y[0, 0], atol=0.01 * size)
    # the window's last command already answers the next step of the profile
    np.testing.assert_allclose(log[f"demand_{axis}"][window][:-1], expected.u[0, 0, :-1], atol=0.01 * np.abs(expected.u).max())


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_a_command_shows_in_the_gyro_delay_plus_one_ticks_later(tmp_path: Path, delay: int) -> None:
    text = (Path(__file__).resolve().parents[2] / "plant" / "rigs" / "paper.toml").read_text()
    rig = rig_from_text(text.replace("delay = 1 ", f"delay = {delay} "), "test")
    assert rig.delay == delay
    profile = Profile((0.0, 0.3), 0.6, excitations={"pitch": (0.0, 5.0)})  # open loop, no law
    run(rig, {}, profile, tmp_path / "log.csv")
    log = read_log(tmp_path / "log.csv")
    running = log["phase"] == "run"
    sent = int(np.argmax(running & (log["u_pitch"] != 0.0)))
    seen = int(np.argmax(running & (np.abs(log["pitch_rate"]) > 0.0)))
    # sent after the sample of tick k, on the motors from tick k + delay, in the sample of k + delay + 1
    assert log["tick"][seen] - log["tick"][sent] == delay + 1


def test_a_run_goes_through_its_phases_and_arms_only_after_preflight(rig: Rig, tmp_path: Path) -> None:
    profile = multistep({"pitch": (0.1, 0.5)}, quiet=0.2)
    clock = LockstepClock()
    loop = Loop(SimRig(rig, clock), clock, {"pitch": LQR_FF}, profile, log=RunLog(tmp_path / "log.csv"), config=FAST)
    summary = loop.run()
    assert summary.completed and summary.faults == ()
    log = read_log(tmp_path / "log.csv")
    phases = [p for i, p in enumerate(log["phase"]) if i == 0 or p != log["phase"][i - 1]]
    assert phases == ["preflight", "arming", "ramp", "run", "stopping", "disarming", "disarmed"]
    np.testing.assert_array_equal(log["tick"], np.arange(log["tick"].size))  # every tick logged
    before_ramp = np.isin(log["phase"], ["preflight", "arming"])
    assert np.all(np.stack([log[m][before_ramp] for m in ("m1", "m2", "m3", "m4")]) == 0.0)
    assert log["t"][np.argmax(log["phase"] == "arming")] >= FAST.preflight
    ramp = log["phase"] == "ramp"
    assert np.all(log["m1"][ramp] == log["m3"][ramp]) and np.all(np.diff(log["m1"][ramp]) > 0)
    assert summary.period.max == pytest.approx(TS) and summary.jitter.max == 0.0 and summary.overruns == 0
    assert loop._axes["pitch"].state == LawState()  # integrators reset on disarm


class _SlowRig(SimRig):
    """Spends 35 ms of (simulated) time inside one read, as a tick that overruns would."""

    def __init__(self, rig: Rig, clock: LockstepClock, at: int) -> None:
        super().__init__(rig, clock)
        self._lockstep, self._at, self._reads = clock, at, 0

    def read(self) -> Reading:
        out = super().read()
        self._reads += 1
        if self._reads == self._at:
            self._lockstep.sleep_until(self._lockstep.now() + 0.035)
        return out


def test_an_overrun_skips_the_missed_deadlines_instead_of_bursting(rig: Rig, tmp_path: Path) -> None:
    clock = LockstepClock()
    profile = multistep({"pitch": (0.05, 0.3)}, quiet=0.1)
    summary = Loop(
        _SlowRig(rig, clock, at=60), clock, {"pitch": LQR_FF}, profile, log=RunLog(tmp_path / "l.csv"), config=FAST
    ).run()
    ticks = read_log(tmp_path / "l.csv")["tick"]
    assert summary.overruns == 3 and summary.faults == ()
    assert np.count_nonzero(np.diff(ticks) != 1) == 1 and np.diff(ticks).max() == 4  # tick 59 + 35 ms: next is 63
    assert summary.period.max == pytest.approx(0.04)
    assert next_tick(10, 0.105, TS) == (11, 0) and next_tick(10, 0.135, TS) == (14, 3)


class _Watching(SimRig):
    """Counts the rows of the log while the run is still going."""

    def __init__(self, rig: Rig, clock: LockstepClock, path: Path, at: int) -> None:
        super().__init__(rig, clock)
        self._path, self._at, self._reads, self.rows = path, at, 0, -1

    def read(self) -> Reading:
        self._reads += 1
        if self._reads == self._at + 1:
            self.rows = len(self._path.read_text().splitlines()) - 1
        return super().read()


class _InterruptedLog(RunLog):
    """A Ctrl-C that lands while a run tick's row is logged: Python raises KeyboardInterrupt wherever the loop is."""

    def __init__(self, path: Path, at: int) -> None:
        super().__init__(path)
        self._at, self._runs = at, 0

    def write(self, record: TickRecord) -> None:
        super().write(record)
        self._runs += record.phase == "run"
        if self._runs == self._at:
            self._runs += 1
            raise KeyboardInterrupt


def test_a_ctrl_c_while_a_tick_is_logged_still_stops_the_rig_safely(rig: Rig, tmp_path: Path) -> None:
    # a fresh-clone run: the signal landed outside the guarded parts of a tick, left run(), skipped the safe stop
    clock = LockstepClock()
    profile = multistep({"pitch": (0.05, 0.3)}, quiet=0.1)
    log = _InterruptedLog(tmp_path / "l.csv", at=10)
    summary = Loop(SimRig(rig, clock), clock, {"pitch": LQR_FF}, profile, log=log, config=FAST).run()
    assert [f.kind for f in summary.faults] == ["interrupt"]
    rows = read_log(tmp_path / "l.csv")
    phases = list(dict.fromkeys(rows["phase"]))
    assert phases[phases.index("run") :] == ["run", "stopping", "disarming", "disarmed"]
    assert all(rows[m][-1] == 0.0 for m in ("m1", "m2", "m3", "m4"))


def test_the_log_is_on_disk_as_each_tick_is_written(rig: Rig, tmp_path: Path) -> None:
    clock = LockstepClock()
    path = tmp_path / "log.csv"
    backend = _Watching(rig, clock, tmp_path / "log.csv.partial", at=40)  # the rows go there while the run goes on
    Loop(backend, clock, {}, Profile((0.0,), 0.1), log=RunLog(path), config=FAST).run()
    assert backend.rows == 40
    assert read_log(path).keys() == set(COLUMNS)  # the run ended: the log took its name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_runtime_imports_neither_tuner_nor_casadi_nor_cvxpy() -> None:
    probe = textwrap.dedent(
        """
        import sys
        import runtime.backends, runtime.backends.serial_rig, runtime.clock, runtime.estimator, runtime.laws
        import runtime.loop, runtime.mixer, runtime.profile, runtime.protocol, runtime.runlog, runtime.safety
        light = sorted(m for m in sys.modules if m.split(".")[0] in ("tuner", "casadi", "cvxpy", "plant", "scipy"))
        import runtime.backends.sim_rig, runtime.virtual_rig
        sim = sorted(m for m in sys.modules if m.split(".")[0] in ("tuner", "casadi", "cvxpy"))
        print(light, sim)
        """
    )
    src = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env={"PYTHONPATH": str(src)}, check=True)
    assert out.stdout.strip() == "[] []"


# ---------------------------------------------------------------------- the parts


def test_mixer_follows_the_sign_table_of_design_md() -> None:
    base = 90.0
    pitch, roll, yaw = mix(1.0, 0.0, 0.0, base), mix(0.0, 1.0, 0.0, base), mix(0.0, 0.0, 1.0, base)
    assert [m - base for m in pitch] == [1, 1, -1, -1]  # pitch raises 1, 2 and lowers 3, 4
    assert [m - base for m in roll] == [-1, 1, 1, -1]  # roll raises 2, 3 and lowers 1, 4
    assert [m - base for m in yaw] == [1, -1, 1, -1]  # yaw raises the diagonal 1, 3
    assert clamp(mix(50.0, 50.0, 50.0, base)) == (140.0, 140.0, 140.0, 0.0)
    assert clamp((200.0, -5.0, 90.0, 180.0)) == (180.0, 0.0, 90.0, 180.0)


def test_complementary_filter_converges_to_gravity_and_errs_by_bias_times_tc() -> None:
    tilt, bias, tc = math.radians(5.0), 0.02, 0.5
    accel = (9.81 * math.sin(tilt), 0.0, -9.81 * math.cos(tilt))
    assert accel_attitude(accel).pitch == pytest.approx(tilt, rel=1e-12)
    state: Attitude | None = None
    for _ in range(3000):  # 30 s, 60 time constants
        state = filter_step(state, accel, (0.0, bias, 0.0), TS, tc)
    assert state is not None
    # fixed point of Eq. 1 with a = tc/(tc + dt): e = a (e + b dt) => e = a b dt / (1 - a) = b tc
    assert state.pitch - tilt == pytest.approx(bias * tc, rel=1e-9)
    assert state.roll == pytest.approx(0.0, abs=1e-12)


def test_profile_files_round_trip_and_bad_ones_name_the_line(tmp_path: Path) -> None:
    profile = multistep({"pitch": (math.radians(10.0), 5.0), "yaw": (math.radians(30.0), 15.0)})
    path = write_profile(tmp_path / "p.csv", profile)
    again = read_profile(path)
    assert again.times == pytest.approx(profile.times) and again.end == pytest.approx(profile.end)
    assert again.references["yaw"] == pytest.approx(profile.references["yaw"])
    assert [(s.axis, s.start, s.stop) for s in again.steps()][:2] == [("pitch", 1.0, 6.0), ("pitch", 6.0, 11.0)]
    assert [s.axis for s in again.steps()].count("yaw") == 4
    (tmp_path / "bad.csv").write_text("t,pitch\n0,0\n1,ten\n2,0\n")
    with pytest.raises(ProfileError, match="line 3: pitch"):
        read_profile(tmp_path / "bad.csv")
    (tmp_path / "order.csv").write_text("t,u_roll\n0,0\n2,1\n1,0\n")
    with pytest.raises(ProfileError, match="strictly increasing"):
        read_profile(tmp_path / "order.csv")
