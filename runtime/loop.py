"""The 100 Hz loop: sense, check, estimate, control, mix, send, log; one tick per sample period.

It reads like PX4's ``Run()``: the arithmetic lives in the modules it calls (the estimator, the laws,
the mixer, safety), the loop owns the order, the timing and the phases of a run::

    preflight  sensor samples arrive, the filter settles; heartbeats keep the link alive, once a STATUS has said
               DISARMED (a rig found ARMED is fed nothing: ``rig_armed_at_start``, DISARM, refused)
    arming     ARM sent; waiting for the rig's STATUS ARMED
    ramp       motors spun up from 0 to hover together (no torque: the thrust acts at the pivot)
    spin_check a doublet per axis at hover, no law running: each response must have the model's sign
               (:mod:`runtime.spin_check`; only when the loop is given one); an axis unstable without its
               law is pulsed first, in a short window, then held at 0 by its law
    run        the profile plays: every axis with a law tracks its reference; each measured response is
               watched against its prediction and the yaw rate against the rig's ceiling (:mod:`runtime.runaway`)
    stopping   a fault or the end: every motor to min(command, idle)            (one tick)
    disarming  DISARM sent: motors off (the next tick); then waiting for the rig's STATUS DISARMED, DISARM sent
               again every tick meanwhile and nothing that feeds the rig's watchdog (no HEARTBEAT, no MOTORS)
    disarmed   the tick the rig's STATUS DISARMED arrived on: done
    unconfirmed  no STATUS DISARMED within ``disarm_timeout`` (a frozen rig, a dead link): done, with a fault
    lost       the link failed: nothing can be sent; a rig this run armed may still be armed, and only its own
               watchdog stops the motors (the fault says so)

The log says "disarmed" only on the tick the rig itself reported DISARMED. ARM waits for a first
STATUS (a rig left in FAILSAFE by an earlier run is reported as such, before anything is armed), and
the rig's periodic STATUS is watched as its SENSOR frames are (``SafetyLimits.status_silence``).

Deadlines are absolute (:func:`runtime.clock.next_tick`); the clock is injected. On a backend that
can be aligned to (a serial rig: :meth:`runtime.backends.serial_rig.SerialRig.align`), the ticks are
timed from the rig's own sample instants, ``LoopConfig.sample_offset`` after them, so that every
command reaches the rig before its next sample (docs/protocol.md §4.2; docs/decisions.md, issue 10).
A clock that warms (:class:`runtime.clock.RealtimeClock` with a lead) has the loop rehearse each run
tick on shadow copies just before it (:meth:`Loop._rehearse`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any, TypeAlias

if TYPE_CHECKING:
    from runtime.mpc import MpcGains
    from runtime.robust_ff import RobustFfGains

import numpy as np

from runtime.backends import Backend, Command, LinkError, Reading
from runtime.clock import Clock, next_tick
from runtime.estimator import TIME_CONSTANT, Attitude, filter_step, measurement
from runtime.laws import Law, LawOutput, LawTick, ServoGains, ServoLaw, SolvedLaw
from runtime.mixer import HOVER_PWM, Motors4, clamp, mix
from runtime.model_following import ModelFollowingGains, ModelFollowingLaw
from runtime.profile import Profile
from runtime.protocol import Arm, Disarm, Encoder, Heartbeat, Motors, RigState, Sensor, Status
from runtime.protocol import Fault as ProtocolFault
from runtime.runaway import RunawayWatch, over_ceiling
from runtime.runlog import RunLog, TickRecord
from runtime.safety import (
    Fault,
    LinkMonitor,
    SafetyLimits,
    armed_at_start,
    bad_sample,
    failsafe_at_start,
    idle_commands,
    may_still_be_armed,
    outside_envelope,
    silent,
    status_silent,
)
from runtime.spin_check import UNSTABLE_BOUND, Refusal, SpinCheck, verdict
from runtime.stamps import StampWatch

__all__ = ["AXES", "LawSpec", "Loop", "LoopConfig", "Phase", "SolverUse", "Stats", "Summary"]

AXES = ("pitch", "roll", "yaw")
_OFF: Motors4 = (0.0, 0.0, 0.0, 0.0)
_NAN3 = (math.nan, math.nan, math.nan)


class Phase(Enum):
    """Phases of a run, in order (module docstring)."""

    PREFLIGHT = "preflight"
    ARMING = "arming"
    RAMP = "ramp"
    SPIN_CHECK = "spin_check"
    RUN = "run"
    STOPPING = "stopping"
    DISARMING = "disarming"
    DISARMED = "disarmed"
    UNCONFIRMED = "unconfirmed"
    LOST = "lost"
    DONE = "done"


_SPINNING = (Phase.RAMP, Phase.SPIN_CHECK, Phase.RUN)


@dataclass(frozen=True)
class LoopConfig:
    """How a run is paced; times in s."""

    sample_time: float = 0.01  #: loop period Ts
    hover: float = HOVER_PWM  #: base throttle the axis commands are mixed around [PWM]
    connect_timeout: float = 2.0  #: longest wait for the first sample (a board that resets on open boots meanwhile)
    preflight: float = 0.5  #: samples received before ARM is sent, from the first one
    arm_timeout: float = 0.5  #: longest wait for STATUS ARMED
    ramp: float = 1.0  #: spin-up from 0 to hover
    disarm_timeout: float = 0.5  #: longest wait for STATUS DISARMED after DISARM (then the fault ``disarm_unconfirmed``)
    time_constant: float = TIME_CONSTANT  #: complementary filter t_c (Eq. 2)
    rig_attitude: bool = False  #: control on the rig's own attitude estimate when it sends one
    sample_offset: float = 2e-3  #: on a rig that can be aligned to, each tick this long after the rig's sample instant


@dataclass(frozen=True)
class Stats:
    """Median, 99th percentile and maximum of a timing series [s]."""

    p50: float
    p99: float
    max: float

    @classmethod
    def of(cls, values: list[float]) -> Stats:
        """Statistics of ``values`` (nan if empty)."""
        if not values:
            return cls(math.nan, math.nan, math.nan)
        a = np.asarray(values)
        return cls(float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max()))


@dataclass(frozen=True)
class Summary:
    """What a run did: timing, faults and link health."""

    ticks: int  #: ticks served
    duration: float  #: first to last tick [s]
    period: Stats  #: between consecutive wake-ups [s]
    jitter: Stats  #: wake-up minus deadline [s]
    compute: Stats  #: wake-up to command sent [s]
    overruns: int  #: deadlines missed (skipped, never run late in a burst)
    faults: tuple[Fault, ...]  #: the first one stopped the run
    completed: bool  #: the profile played to its end without a fault
    run_start: float  #: time the profile started [s from the loop's start], nan if it never did
    stop_tick: int | None  #: tick on which DISARM was sent
    crc_errors: int
    dropped_frames: int
    log: str | None = None  #: path of the run log
    solver: dict[str, SolverUse] = dataclasses.field(default_factory=dict)  #: per axis with an MPC law
    refusal: Refusal | None = None  #: the spin check's, if it refused the run (runtime.spin_check)


@dataclass(frozen=True)
class SolverUse:
    """How an MPC law's commands were made over a run: each fallback's uses, the time limit's firings, OSQP's solve times [s]."""

    fallbacks: dict[str, int]  #: uses of each of :data:`runtime.mpc.FALLBACKS`
    time_limits: int  #: solves the wall-clock safety net stopped
    solve: Stats  #: OSQP's run time of the ticks that called it [s]


LawSpec: TypeAlias = "ServoGains | ModelFollowingGains | MpcGains | RobustFfGains | Law"
"""What the loop accepts per axis: a law, or gains it builds the law from once (:class:`Loop`)."""


def _runnable(law: LawSpec, sample_time: float) -> Law:
    if isinstance(law, ServoGains):
        return ServoLaw(law, sample_time)
    if isinstance(law, ModelFollowingGains):
        return ModelFollowingLaw(law, sample_time)
    if not isinstance(law, Law):  # an MPC or robust-ff law's gains (not imported here: they need scipy, and osqp)
        return law.law(sample_time)
    return law


class Loop:
    """One run of the profile on one backend.

    Parameters
    ----------
    backend : the rig or the simulator
    clock : real-time for a rig, lock-step for the simulator and tests
    laws : per axis, a :class:`runtime.laws.Law`, canonical gains (run as a :class:`runtime.laws.ServoLaw`) or
        a 2-DOF law's gains (run as a :class:`runtime.model_following.ModelFollowingLaw`) or an MPC law's
        (run as a :class:`runtime.mpc.MpcLaw`: its solver status, iterations, solve time and fallback are logged
        per tick, and their counts summarised); axes without a law get only the profile's excitation
    profile : references and excitations to play
    log : the run log, written every tick
    config, limits : pacing and safety limits
    watch : the predicted responses the run is watched against (:mod:`runtime.runaway`); None watches only the
        yaw-rate ceiling of ``limits``
    spin_check : the doublets played between the ramp and the run (:mod:`runtime.spin_check`); None flies none
    """

    def __init__(
        self,
        backend: Backend,
        clock: Clock,
        laws: Mapping[str, LawSpec],
        profile: Profile,
        *,
        log: RunLog | None = None,
        config: LoopConfig | None = None,
        limits: SafetyLimits | None = None,
        watch: RunawayWatch | None = None,
        spin_check: SpinCheck | None = None,
    ) -> None:
        self._backend = backend
        self._watch = watch
        self._spin_check = spin_check
        self._spin_start = math.nan  # when the spin check began [s, loop time]
        self._spin_served: list[list[tuple[int, float]]] = [[] for _ in (spin_check.pulses if spin_check else ())]
        self._spin_base: dict[int, float] = {}
        self._spin_judged = 0
        self._held: list[str] = []  # unstable axes whose pulse passed: held at 0 by their law for the rest of the check
        self._refusal: Refusal | None = None
        self._clock = clock
        self._config = config or LoopConfig()
        self._axes = {a: _runnable(g, self._config.sample_time) for a, g in laws.items()}
        self._shadows: dict[str, Law] = {}  # rehearsal copies (:meth:`_rehearse`), for a clock that warms
        self._rehearsal = Encoder()
        if callable(getattr(clock, "on_warm", None)) and getattr(clock, "lead", 0.0) > 0.0:
            self._shadows = {a: _runnable(g, self._config.sample_time) for a, g in laws.items() if not isinstance(g, Law)}
            clock.on_warm(self._rehearse)  # type: ignore[attr-defined]
        self._profile = profile
        self._log = log
        self._limits = limits or SafetyLimits()
        self._link = LinkMonitor(self._limits)
        self._stamps = StampWatch(self._config.sample_time)
        self._phase = Phase.PREFLIGHT
        self._tick = 0
        self._start = 0.0
        self._phase_start = 0.0
        self._run_start = math.nan
        self._heartbeats = 0
        self._disarms = 0  # DISARM frames sent in this run's stop
        self._rig_state: int | None = None  # the state of the newest STATUS, None before the first
        self._sample: Sensor | None = None
        self._sample_at = 0.0
        self._first_sample_at = math.nan
        self._status_at = math.nan  # when the newest STATUS arrived
        self._arm_sent = math.nan  # when ARM was sent
        self._attitude: Attitude | None = None
        self._reading = Reading((), None)
        self._motors: Motors4 = _OFF
        self._outputs: dict[str, LawOutput] = {}
        self._solved = {a: law for a, law in self._axes.items() if isinstance(law, SolvedLaw)}
        self._ticks: dict[str, LawTick] = {}
        self._solve_times: dict[str, list[float]] = {a: [] for a in self._solved}
        self._commands: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._references: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._faults: list[Fault] = []
        self._tick_fault = ""
        self._acted = Phase.PREFLIGHT
        self._finished = False
        self._stop_tick: int | None = None
        self._wakes: list[float] = []
        self._jitter: list[float] = []
        self._compute: list[float] = []
        self._overruns = 0

    # ------------------------------------------------------------------ the run

    def run(self) -> Summary:
        """Open the backend, play the profile, stop safely, and summarise (never raises for a fault)."""
        try:
            self._backend.open()  # inside: a port that fails to open still closes the log (and drops a pending one)
            self._start = self._clock.now()
            align = getattr(self._backend, "align", None)
            if align is not None and align(self._config.connect_timeout):
                # tick 0 (and so every tick) a fixed offset after the rig's sample instant: a command
                # then reaches the rig well before its next sample, the protocol's one sample of delay
                self._start = self._clock.now() + self._config.sample_offset
            self._sample_at = self._start
            while self._phase not in (Phase.DONE, Phase.LOST):
                try:
                    self._serve_tick()
                except KeyboardInterrupt:  # between the guarded parts of a tick (logging its row, the next deadline)
                    self._fault("interrupt", "Ctrl-C or SIGTERM")  # the safe stop goes on over the next ticks
        finally:
            self._backend.close()
            if self._log is not None:
                self._log.close()
        return self._summary()

    def _serve_tick(self) -> None:
        deadline = self._start + self._tick * self._config.sample_time
        try:
            self._clock.sleep_until(deadline)
        except KeyboardInterrupt:
            self._fault("interrupt", "Ctrl-C or SIGTERM")
        wake = self._clock.now()
        began = time.perf_counter()
        self._tick_fault = ""
        self._outputs, self._commands, self._references = {}, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        self._ticks = {}
        try:
            self._sense(wake)
            self._check(wake)
            self._act(wake)
        except KeyboardInterrupt:
            self._fault("interrupt", "Ctrl-C or SIGTERM")
            self._act_safely(wake)
        except LinkError as exc:
            confirmed = self._acted is Phase.DISARMED or self._phase is Phase.DONE
            armed = not math.isnan(self._arm_sent) and not confirmed
            self._fault("disconnect", f"{exc}{may_still_be_armed(self._limits) if armed else ''}")
            self._phase = self._acted = Phase.LOST
            self._motors = (math.nan, math.nan, math.nan, math.nan)
        except Exception as exc:  # any fault of our own must still end in a safe stop
            self._fault("exception", f"{type(exc).__name__}: {exc}")
            self._act_safely(wake)
        compute = time.perf_counter() - began
        self._record(deadline, wake, compute)
        self._tick, missed = next_tick(self._tick, self._clock.now() - self._start, self._config.sample_time)
        self._overruns += missed

    # ------------------------------------------------------------------ sense and check

    def _sense(self, now: float) -> None:
        self._reading = self._backend.read()
        for sample in self._reading.samples:
            problem = bad_sample(sample, self._limits)
            if problem:
                self._fault("bad_sample", problem)
                return
            problem = self._stamps.update(sample.timestamp_us)
            if problem and self._stop_tick is None:
                self._fault("bad_stamps", problem)
                return
        newest = self._reading.sample
        if newest is not None:
            self._estimate(newest)
            self._sample, self._sample_at = newest, now
            if math.isnan(self._first_sample_at):
                self._first_sample_at = now

    def _estimate(self, sample: Sensor) -> None:
        if self._config.rig_attitude and sample.attitude is not None:
            self._attitude = Attitude(roll=sample.attitude[0], pitch=sample.attitude[1])
            return
        dt = self._config.sample_time
        if self._sample is not None:
            # the rig's own timestamps give the true interval; a bad one is clamped, never trusted
            elapsed = ((sample.timestamp_us - self._sample.timestamp_us) % (1 << 32)) * 1e-6
            dt = min(max(elapsed, 0.5 * dt), 5.0 * dt)
        self._attitude = filter_step(self._attitude, sample.accel, sample.gyro, dt, self._config.time_constant)

    def _check(self, now: float) -> None:
        reading = self._reading
        if self._stop_tick is not None or self._phase is Phase.DONE:
            return  # DISARM sent: only its acknowledgement matters now
        if reading.status is not None:
            self._status_at = now
        if self._sample is not None:
            complaint = silent(now, self._sample_at, self._limits)
        elif now - self._start > self._config.connect_timeout:
            complaint = f"no sensor sample within {self._config.connect_timeout:g} s of opening the link"
        else:
            complaint = None
        if complaint:
            self._fault("sensor_silence", complaint)
        elif self._sample is not None:  # while SENSOR frames come, so must STATUS
            last = self._first_sample_at if math.isnan(self._status_at) else self._status_at
            complaint = status_silent(self._sample_at, last, self._limits)
            if complaint:
                self._fault("status_silence", complaint)
        if self._attitude is not None:
            complaint = outside_envelope(self._attitude, self._limits)
            if complaint:
                self._fault("envelope", complaint)
        self._check_runaway()
        link = self._link.update(now, reading.crc_errors, reading.dropped_frames, reading.sequence_resets)
        if link:
            self._fault(*link)
        if reading.status is not None:
            self._rig_status(reading.status)

    def _check_runaway(self) -> None:
        """The yaw-rate ceiling while the motors spin, and the divergence from the prediction while the profile plays."""
        if self._phase not in _SPINNING:
            return
        for sample in self._reading.samples:
            complaint = over_ceiling(sample.gyro[2], self._limits.yaw_rate_ceiling)
            if complaint:
                self._fault("runaway", complaint)
                return
        if self._phase is Phase.RUN and self._watch is not None and self._sample is not None:
            at = self._start + self._tick * self._config.sample_time
            n = round((at - self._run_start) / self._config.sample_time)
            measured = {a: self._measurement(a)[0] for a in self._watch.tubes}
            complaint = self._watch.check(at, n, measured)
            if complaint:
                self._fault("runaway", complaint)

    def _rig_status(self, status: Status) -> None:
        self._rig_state = status.state
        if status.state == RigState.FAILSAFE and self._phase is Phase.PREFLIGHT:
            self._fault("rig_failsafe_at_start", failsafe_at_start(status))
            return
        if status.state == RigState.ARMED and self._phase is Phase.PREFLIGHT:
            self._fault("rig_armed_at_start", armed_at_start(status))  # not armed by this run: someone else drives it
            return
        state, fault = (getattr(v, "name", v) for v in (status.state, status.fault))  # a bare int if unknown
        if status.state == RigState.FAILSAFE and self._phase in (Phase.ARMING, *_SPINNING):
            self._fault("rig_failsafe", f"rig reports state {state}, fault {fault}")
        elif status.state == RigState.DISARMED and self._phase in _SPINNING:
            why = " (it restarted)" if status.fault == ProtocolFault.BOOT else ""
            self._fault("rig_disarmed", f"rig reports state {state}, fault {fault}{why}: it disarmed itself mid-run")

    # ------------------------------------------------------------------ act

    def _act(self, now: float) -> None:
        phase = self._acted = self._phase
        if phase is Phase.PREFLIGHT:
            self._preflight(now)
        elif phase is Phase.ARMING:
            self._arming(now)
        elif phase is Phase.RAMP:
            self._ramp(now)
        elif phase is Phase.SPIN_CHECK:
            self._spin(now)
        elif phase is Phase.RUN:
            self._control(now)
        elif phase is Phase.STOPPING:
            self._motors = idle_commands(self._motors, self._limits)
            self._send(Motors(self._motors))
            self._phase = Phase.DISARMING
        elif phase is Phase.DISARMING and self._stop_tick is None:
            self._disarm(now)
        elif phase is Phase.DISARMING:
            self._confirm(now)

    def _act_safely(self, now: float) -> None:
        """After a fault inside a tick: the stop sequence's step for this tick, whatever happens."""
        try:
            self._act(now)
        except Exception:
            self._phase = self._acted = Phase.LOST

    def _preflight(self, now: float) -> None:
        if self._rig_state == RigState.DISARMED:  # never to a rig not yet heard, which may be armed (fed by it)
            self._heartbeat()
        # False while there is no sample (nan); and the rig's state must be known: a STATUS first
        if now - self._first_sample_at >= self._config.preflight and not math.isnan(self._status_at):
            self._send(Arm())
            self._arm_sent = now
            self._enter(Phase.ARMING, now)

    def _arming(self, now: float) -> None:
        status = self._reading.status
        if status is not None and status.state == RigState.ARMED:
            self._enter(Phase.RAMP, now)
            self._ramp(now)
            return
        self._heartbeat()
        if now - self._phase_start > self._config.arm_timeout:
            self._fault("arm_refused", f"no STATUS ARMED within {self._config.arm_timeout:g} s")

    def _ramp(self, now: float) -> None:
        fraction = min(1.0, (now - self._phase_start) / self._config.ramp)
        level = fraction * self._config.hover
        self._motors = (level, level, level, level)
        self._send(Motors(self._motors))
        if fraction >= 1.0 and self._spin_check is not None and self._spin_check.pulses:
            self._spin_start = self._start + self._tick * self._config.sample_time
            self._enter(Phase.SPIN_CHECK, now)
        elif fraction >= 1.0:
            self._begin_run(now)

    def _begin_run(self, now: float) -> None:
        for law in (*self._axes.values(), *self._shadows.values()):
            law.reset()
        if self._watch is not None:
            self._watch.reset()
        self._run_start = self._start + self._tick * self._config.sample_time
        self._enter(Phase.RUN, now)

    def _spin(self, now: float) -> None:
        """One tick of the spin check: record the response of the pulse under way, judge the ones that ended, command.

        A pulse is judged once its judged ticks (its ``predicted``) are over: a stable axis's at its end, an unstable
        axis's at the end of its open-loop window, or sooner if it has moved :data:`UNSTABLE_BOUND` from where the
        window began; from then on its own law holds it at 0 (:mod:`runtime.spin_check`).
        """
        check = self._spin_check
        assert check is not None
        k = round((self._start + self._tick * self._config.sample_time - self._spin_start) / self._config.sample_time)
        i, j = check.at(k)
        escaped = False
        if i < len(check.pulses) and i >= self._spin_judged and j < len(check.pulses[i].predicted):
            pulse = check.pulses[i]
            y = self._measurement(pulse.axis)[0]
            base = self._spin_base.setdefault(i, y)
            self._spin_served[i].append((j, y - base))
            escaped = pulse.unstable and abs(y - base) > math.radians(UNSTABLE_BOUND)
        while self._spin_judged < len(check.pulses):  # every pulse whose window is over, judged once
            n = self._spin_judged
            if n > i or (n == i and j < len(check.pulses[n].predicted) and not escaped):
                break
            self._spin_judged += 1
            refusal = verdict(check.pulses[n], self._spin_served[n], check.rig)
            if refusal:
                self._refusal = refusal
                if self._log is not None:
                    self._log.refused()  # an existing log (--overwrite) is kept: the profile never played
                self._fault("spin_check", refusal.line())
                self._act(now)
                return
            if check.pulses[n].unstable:
                self._held.append(check.pulses[n].axis)
        if i >= len(check.pulses):
            self._begin_run(now)
            self._control(now)
            return
        pulse = check.pulses[i]
        commands = [
            self._step_law(axis, 0.0) if axis in self._held else pulse.commands[j] if axis == pulse.axis else 0.0 for axis in AXES
        ]
        self._commands = (commands[0], commands[1], commands[2])
        motors = clamp(mix(*self._commands, base=self._config.hover))
        if not all(math.isfinite(m) for m in motors):  # a holding law's output
            self._fault("bad_output", f"non-finite motor command {motors}")
            self._act(now)
            return
        self._motors = motors
        self._send(Motors(motors))

    def _control(self, now: float) -> None:
        elapsed = self._start + self._tick * self._config.sample_time - self._run_start
        if elapsed >= self._profile.end - 1e-9:
            self._finished = True
            self._stop()
            self._act(now)
            return
        i = self._profile.index(elapsed)
        ref = self._profile.reference
        self._references = (ref("pitch", i), ref("roll", i), ref("yaw", i))
        commands = []
        for n, axis in enumerate(AXES):
            u = self._profile.excitation(axis, i)
            if axis in self._axes:
                u += self._step_law(axis, self._references[n])
            commands.append(u)
        self._commands = (commands[0], commands[1], commands[2])
        motors = clamp(mix(*self._commands, base=self._config.hover))
        if not all(math.isfinite(m) for m in motors):
            self._fault("bad_output", f"non-finite motor command {motors}")
            self._act(now)
            return
        self._motors = motors
        self._send(Motors(motors))

    def _step_law(self, axis: str, reference: float) -> float:
        y, ydot = self._measurement(axis)
        out = self._axes[axis].step(y, ydot, reference)
        self._outputs[axis] = out
        solved = self._solved.get(axis)
        if solved is not None:
            self._ticks[axis] = solved.last
            if solved.last.iterations > 0:
                self._solve_times[axis].append(solved.last.solve_us * 1e-6)
        return out.u

    def _measurement(self, axis: str) -> tuple[float, float]:
        """The law's ``(y, ydot)``: angle and Euler rate for pitch and roll, the gyro's r for yaw (:func:`measurement`)."""
        gyro = self._sample.gyro if self._sample is not None else (0.0, 0.0, 0.0)
        return measurement(axis, self._attitude or Attitude(0.0, 0.0), gyro)

    def _disarm(self, now: float) -> None:
        self._motors = _OFF
        self._stop_tick = self._tick
        for law in (*self._axes.values(), *self._shadows.values()):
            law.reset()  # integrators (and any reference model) reset on disarm
        self._phase_start = now
        self._disarms = 1
        self._send(Disarm())

    def _confirm(self, now: float) -> None:
        """Done when the rig reports DISARMED; a rig that says nothing (frozen, or the link dead) is not.

        Any STATUS of the tick counts: a rig whose IMU is dead confirms DISARMED, then trips again at once.
        """
        statuses = (*self._reading.statuses, self._reading.status)
        if any(s is not None and s.state == RigState.DISARMED for s in statuses):
            self._phase = Phase.DONE
            self._acted = Phase.DISARMED
            return
        if now - self._phase_start > self._config.disarm_timeout:
            self._phase = Phase.DONE
            self._acted = Phase.UNCONFIRMED
            if math.isnan(self._arm_sent):
                return  # never armed by this run: nothing to confirm but the log's word
            self._fault(
                "disarm_unconfirmed",
                f"the rig did not confirm DISARM within {self._config.disarm_timeout:g} s ({self._disarms} DISARM frames "
                f"sent, nothing else): it may still be armed; only its own watchdog "
                f"({self._limits.rig_watchdog * 1e3:.0f} ms) stops its motors (check the rig before going near it)",
            )
            return
        # DISARM again, every tick, and nothing that feeds the rig's watchdog (a HEARTBEAT would): a lost DISARM,
        # or a lost idle MOTORS frame before it, costs one tick, and a rig that never hears one trips its watchdog
        self._disarms += 1
        self._send(Disarm())

    def _rehearse(self) -> None:
        """Warm the caches just before a run tick (:class:`runtime.clock.RealtimeClock` with a lead).

        The same arithmetic as the tick, on the last tick's inputs, with nothing of the run's state
        touched: the complementary filter's result is dropped, the laws stepped are shadow copies
        (reset with the real ones, fed the same measurements and references one tick behind), the
        mixed command is framed by an encoder of its own and never sent. Outside the tick's compute
        time; a failure here is ignored (the real tick does the work that matters).
        """
        if self._phase is not Phase.RUN:
            return
        try:
            sample = self._sample
            if sample is not None and not self._config.rig_attitude:
                filter_step(self._attitude, sample.accel, sample.gyro, self._config.sample_time, self._config.time_constant)
            for n, axis in enumerate(AXES):
                shadow = self._shadows.get(axis)
                if shadow is not None:
                    shadow.step(*self._measurement(axis), self._references[n])
            self._rehearsal.encode(Motors(clamp(mix(*self._commands, base=self._config.hover))))
        except Exception:
            pass

    # ------------------------------------------------------------------ helpers

    def _stop(self) -> None:
        """Begin the safe stop: idle first if the motors spin, else straight to DISARM."""
        if self._phase in _SPINNING:
            self._phase = Phase.STOPPING
        elif self._phase in (Phase.PREFLIGHT, Phase.ARMING):
            self._phase = Phase.DISARMING

    def _fault(self, kind: str, detail: str) -> None:
        """Record a fault (each kind once per run) and begin the safe stop."""
        if all(f.kind != kind for f in self._faults):
            self._faults.append(Fault(kind, self._tick, self._clock.now() - self._start, detail))
            self._tick_fault = self._tick_fault or kind
        self._stop()

    def _enter(self, phase: Phase, now: float) -> None:
        self._phase = phase
        self._phase_start = now

    def _heartbeat(self) -> None:
        self._send(Heartbeat(self._heartbeats % (1 << 32)))
        self._heartbeats += 1

    def _send(self, command: Command) -> None:
        self._backend.send(command)

    def _record(self, deadline: float, wake: float, compute: float) -> None:
        self._wakes.append(wake)
        self._jitter.append(wake - deadline)
        self._compute.append(compute)
        if self._log is None:
            return
        s = self._sample
        accel, gyro = (s.accel, s.gyro) if s is not None else (_NAN3, _NAN3)
        rig = s.attitude if s is not None and s.attitude is not None else _NAN3
        att = self._attitude or Attitude(math.nan, math.nan)
        demand = {a: o.demand for a, o in self._outputs.items()}
        ref, u, m = self._references, self._commands, self._motors
        self._log.write(
            TickRecord(
                tick=self._tick, t=deadline - self._start, wake=wake - self._start, phase=self._acted.value,
                ref_pitch=ref[0], ref_roll=ref[1], ref_yaw=ref[2],
                pitch=att.pitch, roll=att.roll, pitch_rate=gyro[1], roll_rate=gyro[0], yaw_rate=gyro[2],
                accel_x=accel[0], accel_y=accel[1], accel_z=accel[2], gyro_x=gyro[0], gyro_y=gyro[1], gyro_z=gyro[2],
                rig_roll=rig[0], rig_pitch=rig[1], rig_yaw=rig[2],
                u_pitch=u[0], u_roll=u[1], u_yaw=u[2],
                demand_pitch=demand.get("pitch", math.nan), demand_roll=demand.get("roll", math.nan),
                demand_yaw=demand.get("yaw", math.nan),
                m1=m[0], m2=m[1], m3=m[2], m4=m[3],
                sample_age=wake - self._sample_at, compute_us=compute * 1e6, fault=self._tick_fault,
                rig_stamp=float(s.timestamp_us) if s is not None else math.nan,
                **self._solver_columns(),
            )
        )  # fmt: skip

    def _solver_columns(self) -> dict[str, Any]:
        """The run log's MPC columns of this tick (:mod:`runtime.runlog`)."""
        out: dict[str, Any] = {}
        for axis, tick in self._ticks.items():
            if axis in ("pitch", "roll"):
                out |= {f"qp_status_{axis}": tick.status, f"qp_iter_{axis}": float(tick.iterations),
                        f"qp_us_{axis}": tick.solve_us, f"fallback_{axis}": tick.fallback}  # fmt: skip
        return out

    def _summary(self) -> Summary:
        wakes = self._wakes
        periods = [b - a for a, b in itertools.pairwise(wakes)]
        return Summary(
            ticks=len(wakes),
            duration=wakes[-1] - wakes[0] if wakes else 0.0,
            period=Stats.of(periods),
            jitter=Stats.of(self._jitter),
            compute=Stats.of(self._compute),
            overruns=self._overruns,
            faults=tuple(self._faults),
            completed=self._finished and not self._faults,
            run_start=self._run_start - self._start,
            stop_tick=self._stop_tick,
            crc_errors=self._reading.crc_errors,
            dropped_frames=self._reading.dropped_frames,
            log=str(self._log.path) if self._log is not None else None,
            refusal=self._refusal,
            solver={
                a: SolverUse(dict(law.counters), law.time_limits, Stats.of(self._solve_times[a]))
                for a, law in self._solved.items()
            },
        )
