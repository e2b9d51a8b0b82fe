"""The nonlinear sweep path: every drawn scenario flown on the 3-DoF rig simulator of :mod:`plant.simulator`, batched.

The simulator keeps what the linear axis model drops: the coupling terms of Eq. 3, the pendulum
torque ``m g r sin(theta)``, X-frame mixing onto four motors with their own lag, and the 0..180 PWM
motor limits, so large steps are judged honestly. Its small-angle linearisation is the rig's
nominal model (:func:`plant.simulator.sim_params`); a drawn scenario scales it the way the linear
path scales the transfer function (Eq. 13, 19):

- plant gain ``g``: the inertia of the stepped axis becomes ``I / g`` (the numerator ``4 R cos(alpha) / I``
  or ``1 / I_z`` grows by ``g``), and damping and restoring torque are divided by ``g`` too, so the
  denominator is untouched by it;
- damping and stiffness (yaw: pole) factors multiply ``b`` and ``k = m g r``;
- actuator gain and time constant replace those of the thrust (pitch, roll) or torque (yaw) actuator.

Each tick: measure (the true state, or with ``--noise`` the simulator's IMU plus the sweep's noise
through the complementary filter, as in :mod:`tuner.sweep.noise`; the laws of pitch and roll get
the Euler rate of their angle, the gyro's body rates converted at the true or the estimated
attitude by :func:`runtime.estimator.euler_rates`, as the runtime loop does; yaw gets the gyro's
r), step the law (the one
:func:`runtime.laws.servo_step`, compiled; an MPC gain file's law through :mod:`tuner.sweep.mpc_law`,
the runtime's tick with its QP solved exactly), delay by the drawn number of samples, mix to the four
motors (:func:`runtime.mixer.mix`), and advance the simulator one sample period with the commands held (its
step compiled, :mod:`plant.sim_kernel`, one scenario per thread).

Single-axis (``--nonlinear``): only the stepped axis's law runs; the other axes get no command.
Coupled (``--nonlinear --coupled``): every axis with a partner design (:attr:`Design.partners`) is
closed-loop in the same flight and stepped at t = 0 too, so the products of body rates in Eq. 3,
the Euler kinematics and the motors' 0..180 limit on the *sum* of the axis commands all act. A
partner's scenario is the judged design's: the same drawn factors (the same uniforms of
``(seed, block)``, as :func:`tuner.sweep.sampling.draw` gives for the partner's space at the same
spread) on the partner's nominal model, step and actuator (:func:`partner_draws`). With noise the
coupled flight draws six channels per sample (accelerometer x, y, z, gyro p, q, r): one
accelerometer feeds both angle filters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from plant.sim_kernel import advance_packed
from plant.sim_kernel import packed as packed_params
from plant.simulator import NX, SimParams, imu
from runtime.estimator import blend, euler_rates
from runtime.laws import servo_step
from runtime.mixer import mix
from tuner.judge.evaluator import Evaluation
from tuner.judge.metrics import step_metrics_batch
from tuner.judge.mpc_twin import MpcBatch
from tuner.sweep.flight_kernel import fly_servo
from tuner.sweep.mpc_law import MpcState, packed
from tuner.sweep.noise import AXIS_CODE, noise_for
from tuner.sweep.plan import Design, Plan
from tuner.sweep.sampling import BLOCK, Draws, Space, by_block, noise_block

__all__ = [
    "COUPLED_CHANNELS",
    "Flight",
    "Loop",
    "accel_angles",
    "fly",
    "loops_of",
    "partner_draws",
    "perturbed",
    "perturbed_all",
    "simulate_nonlinear",
]

COUPLED_CHANNELS = 6
"""Noise numbers per scenario and sample of a coupled flight: accelerometer x, y, z, then gyro p, q, r."""

_BLOCKS = 4  # random blocks stepped together without noise
_CONSTANT = np.array([1.0, 0.0, 0.0])  # the profile sample of a constant-reference law
_servo = numba.njit(inline="always")(servo_step)


@numba.njit(cache=True)
def _law(
    gains: NDArray[np.float64],
    ts: float,
    integral: NDArray[np.float64],
    derivative: NDArray[np.float64],
    y: NDArray[np.float64],
    ydot: NDArray[np.float64],
    r: NDArray[np.float64],
    profile: NDArray[np.float64],
    u: NDArray[np.float64],
    demand: NDArray[np.float64],
) -> None:
    """One sample of the law for every scenario (state in place); ``profile``: this sample's (r, rdot, u_ff) per unit step."""
    kr, ky, ki, kd, tf, u_max = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    pr, prd, pff = profile[0], profile[1], profile[2]
    for i in range(y.shape[0]):
        u[i], demand[i], integral[i], derivative[i] = _servo(
            kr, ky, ki, kd, tf, u_max, ts, integral[i], derivative[i], y[i], ydot[i], r[i] * pr, r[i] * prd, r[i] * pff
        )


@dataclass(frozen=True)
class Loop:
    """A closed axis of a flight: its axis, law ``[kr, ky, ki, kd, tf, u_max]``, drawn scenarios and reference profile.

    mpc: an MPC gain file's packed law (:func:`tuner.sweep.mpc_law.packed`), which then runs instead of the servo law.
    """

    axis: str
    gains: NDArray[np.float64]
    draws: Draws
    profile: NDArray[np.float64] | None = None  #: a 2-DOF law's unit-step (r, rdot, u_ff) per sample (N, 3)
    mpc: MpcBatch | None = None


@dataclass(frozen=True)
class Flight:
    """What a flight of a batch of s scenarios over n samples logged.

    y: true output (s, n) of each flown axis [rad, yaw rad/s]; u: its law's demand (s, n) [PWM],
    before the law's ±u_max clamp (an MPC's: the command, within its box); motors: the four motor
    commands (s, n, 4) [PWM] sent in each sample period, before the motors' 0..180 clamp (only when
    asked for: it is the largest array).
    """

    y: dict[str, NDArray[np.float64]]
    u: dict[str, NDArray[np.float64]]
    motors: NDArray[np.float64] | None


def _scale(fields: dict[str, NDArray[np.float64]], base: SimParams, axis: str, draws: Draws) -> None:
    """Set the fields of ``axis`` to ``base``'s scaled by its draws (module docstring), in place.

    Each field is set from ``base``, never scaled again, so an actuator that two axes share
    (the thrust of pitch and roll) carries one draw's factor, not the product of two.
    """
    g = draws.gain
    if axis == "yaw":
        fields["inertia_yaw"] = float(base.inertia_yaw) / g
        fields["damping_yaw"] = float(base.damping_yaw) * draws.stiffness / g
        fields["torque_gain"] = float(base.torque_gain) * draws.actuator_gain
        fields["torque_tau"] = draws.actuator_tau.copy()
    else:
        fields[f"inertia_{axis}"] = float(getattr(base, f"inertia_{axis}")) / g
        fields[f"damping_{axis}"] = float(getattr(base, f"damping_{axis}")) * draws.damping / g
        fields[f"restoring_{axis}"] = float(getattr(base, f"restoring_{axis}")) * draws.stiffness / g
        fields["thrust_gain"] = float(base.thrust_gain) * draws.actuator_gain
        fields["thrust_tau"] = draws.actuator_tau.copy()


def _fields(base: SimParams, n: int) -> dict[str, NDArray[np.float64]]:
    return {f.name: np.full(n, float(getattr(base, f.name))) for f in dataclasses.fields(SimParams)}


def perturbed(base: SimParams, axis: str, draws: Draws) -> SimParams:
    """``base`` with the stepped axis scaled by the draws (module docstring); every field an array (n,)."""
    fields = _fields(base, len(draws))
    _scale(fields, base, axis, draws)
    return SimParams(**fields)


def perturbed_all(base: SimParams, loops: Sequence[Loop]) -> SimParams:
    """``base`` with every flown axis scaled by its draws; the judged (first) loop sets a shared actuator.

    Pitch and roll share the thrust actuator. A partner's draws carry the judged design's factors
    (:func:`partner_draws`), so either axis sets it to the same value.
    """
    fields = _fields(base, len(loops[0].draws))
    for loop in reversed(loops):
        _scale(fields, base, loop.axis, loop.draws)
    return SimParams(**fields)


def partner_draws(draws: Draws, own: Space, partner: Space) -> Draws:
    """The judged design's scenarios ``draws`` (over ``own``) as scenarios of a partner axis (over ``partner``).

    The same factors on the partner's nominal model: every factor is kept, the actuator time
    constant [s] and the step [rad or rad/s] are rescaled to the partner's nominal ones. This is
    :func:`tuner.sweep.sampling.draw` for the partner's space at the same spread and distribution
    (the same uniforms), to rounding, whatever spread the draws were made at.
    """
    assert partner.delays == own.delays, "every axis draws its delay from the spec's one robustness.delay"
    return dataclasses.replace(
        draws,
        actuator_tau=draws.actuator_tau * (partner.actuator.tau / own.actuator.tau),
        step=draws.step * (partner.step / own.step),
    )


def loops_of(design: Design, draws: Draws, coupled: bool) -> list[Loop]:
    """The loops a design is flown with: its own first, then (coupled) each partner on the same scenarios."""

    def loop(d: Design, on: Draws) -> Loop:
        return Loop(d.axis, d.gains, on, d.profile, None if d.mpc is None else packed(d.mpc, d.mpc.model.sample_time))

    own = loop(design, draws)
    if not coupled:
        return [own]
    return [own, *(loop(p, partner_draws(draws, design.space, p.space)) for p in design.partners)]


_OUTPUT = {"roll": 0, "pitch": 1, "yaw": 5}  # state index of y: the angle, or the body yaw rate r
_EULER = {"roll": 0, "pitch": 1}  # index of the axis's Euler rate in runtime.estimator.euler_rates's result


def accel_angles(axis: str, accel: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pitch or roll [rad] from accelerometer readings (s, 3), as :func:`runtime.estimator.accel_attitude` computes it."""
    ax, ay, az = accel[:, 0], accel[:, 1], accel[:, 2]
    return np.arctan2(ax, np.hypot(ay, az)) if axis == "pitch" else np.arctan2(-ay, -az)


def _noise(loops: Sequence[Loop], plan: Plan, n: int) -> tuple[NDArray[np.float64] | None, dict[str, int]]:
    """The standard normal noise (s, n, channels) of a flight and the channel of each axis's gyro rate."""
    if plan.noise is None:
        return None, {}
    index = loops[0].draws.index
    if len(loops) == 1:  # the single-axis layout of tuner.sweep.noise: accelerometer x, y, z, the axis's gyro
        return noise_for(loops[0].draws, plan.seed, n), {loops[0].axis: 3}
    noise = by_block(index, lambda b: noise_block(plan.seed, b, n, COUPLED_CHANNELS))
    return noise, {loop.axis: 3 + AXIS_CODE[loop.axis] for loop in loops}


def _sensed(
    x: NDArray[np.float64], params: SimParams, plan: Plan, noise: NDArray[np.float64], k: int, channel: dict[str, int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The noisy IMU at sample ``k``: accelerometer (s, 3) [m/s^2] and gyro (s, 3) [rad/s].

    A gyro axis with a noise channel carries its noise and bias; one without (the other axes of a
    single-axis flight, which stay at rest) reads the true rate.
    """
    assert plan.noise is not None
    imu_noise = plan.noise.imu
    accel, gyro = imu(x, params)
    for axis, c in channel.items():
        i = AXIS_CODE[axis]
        gyro[:, i] += imu_noise.gyro * noise[:, k, c] + imu_noise.gyro_bias[i]
    return accel + imu_noise.accel * noise[:, k, 0:3], gyro


def fly(loops: Sequence[Loop], params: SimParams, n: int, plan: Plan, *, log_motors: bool = False) -> Flight:
    """Fly a batch with every loop closed and stepped at t = 0, for ``n`` samples; axes without a loop get no command.

    ``params`` are the simulator's, one value per scenario (:func:`perturbed`); ``loops[0].draws``
    numbers the scenarios (the noise is drawn by them).
    """
    s, ts = len(loops[0].draws), plan.sample_time
    hover = np.asarray(params.hover)
    x = np.zeros((s, NX))  # level, at rest, every motor settled at hover (zero thrust and torque deviation)
    noise, channel = _noise(loops, plan, n)
    rows = np.arange(s)
    zero = np.zeros(s)
    state = [(np.zeros(s), np.zeros(s), np.zeros((MAX_DELAY + 1, s))) for _ in loops]  # I, D, ring
    roll_est, pitch_est = np.zeros(s), np.zeros(s)  # the complementary filter's estimates (with noise)
    mpcs = [None if loop.mpc is None else MpcState(loop.mpc, s) for loop in loops]
    u, demand = np.empty(s), np.empty(s)
    y_out = {loop.axis: np.empty((s, n)) for loop in loops}
    u_out = {loop.axis: np.empty((s, n)) for loop in loops}
    motors_out = np.empty((s, n, 4)) if log_motors else None
    table = packed_params(params, s)  # the simulator's parameters for its compiled step (plant.sim_kernel)
    for k in range(n):
        if noise is None:
            angles, gyro = {"roll": x[:, 0], "pitch": x[:, 1]}, x[:, 3:6]
        else:
            assert plan.noise is not None
            accel, gyro = _sensed(x, params, plan, noise, k, channel)
            roll_m, pitch_m = accel_angles("roll", accel), accel_angles("pitch", accel)
            if k == 0:  # the filter starts from the accelerometer alone, as runtime.estimator.filter_step does
                roll_est, pitch_est = roll_m, pitch_m
            else:  # filter_step: the body rates integrated as Euler rates at the last estimate
                tc = plan.noise.time_constant
                roll_rate, pitch_rate, _ = euler_rates(roll_est, pitch_est, gyro[:, 0], gyro[:, 1], gyro[:, 2])
                roll_est = blend(roll_est, roll_rate, roll_m, tc, ts)  # type: ignore[arg-type, assignment]
                pitch_est = blend(pitch_est, pitch_rate, pitch_m, tc, ts)  # type: ignore[arg-type, assignment]
            angles = {"roll": roll_est, "pitch": pitch_est}
        # The laws' ydot: Euler rates at the current attitude (true, or estimated), as runtime.loop gives them.
        rates = euler_rates(angles["roll"], angles["pitch"], gyro[:, 0], gyro[:, 1], gyro[:, 2])
        commands = {}
        for loop, (integral, derivative, ring), mpc in zip(loops, state, mpcs, strict=True):
            y_true = x[:, _OUTPUT[loop.axis]].copy()
            if loop.axis == "yaw":
                y, ydot = gyro[:, 2].copy(), zero  # the gyro's r; kd = 0 on yaw: no rate of the rate is measured
            else:
                y, ydot = angles[loop.axis].copy(), rates[_EULER[loop.axis]]
            if mpc is not None:  # the command is within the box: the box is the law's clamp, so demand = command
                mpc.step(y, ydot, loop.draws.step, u)
                demand[:] = u
            else:
                prof = _CONSTANT if loop.profile is None else loop.profile[min(k, loop.profile.shape[0] - 1)]
                _law(loop.gains, ts, integral, derivative, y, ydot, loop.draws.step, prof, u, demand)
            y_out[loop.axis][:, k] = y_true
            u_out[loop.axis][:, k] = demand
            ring[k % (MAX_DELAY + 1)] = u
            commands[loop.axis] = np.where(k >= loop.draws.delay, ring[(k - loop.draws.delay) % (MAX_DELAY + 1), rows], 0.0)
        # The motors carry the sum of the axis commands (runtime.mixer.mix); the simulator clamps each to 0..180.
        pitch, roll, yaw = (commands.get(a, zero) for a in ("pitch", "roll", "yaw"))
        motors: NDArray[np.float64] = np.stack(mix(pitch, roll, yaw, hover), axis=-1)  # type: ignore[arg-type]
        if motors_out is not None:
            motors_out[:, k] = motors
        if k < n - 1:
            x = advance_packed(x, motors, table, ts)
    return Flight(y_out, u_out, motors_out)


def simulate_nonlinear(plan: Plan, members: list[Design], draws: Draws, *, trajectories: bool = False) -> Evaluation:
    """Metrics (C, n, 5) of the designs (all of one axis) on the drawn scenarios, flown on the simulator.

    With ``plan.coupled`` each design is flown with its partners (module docstring); its metrics
    are those of its own axis's response.
    """
    assert plan.nonlinear is not None
    req = members[0].requirements
    axis = members[0].axis
    n = round(req.horizon / plan.sample_time) + 1
    t = np.arange(n, dtype=np.float64) * plan.sample_time
    s = len(draws)
    metrics = np.empty((len(members), s, 5))
    ys = np.empty((len(members), s, n)) if trajectories else None
    us = np.empty((len(members), s, n)) if trajectories else None
    if plan.noise is None and all(d.mpc is None and all(p.mpc is None for p in d.partners) for d in members):
        return _compiled(plan, members, draws, t, trajectories)
    # Several random blocks per piece amortise numpy's per-call cost; one block with noise bounds its memory. The pieces
    # fly on threads (the simulator's compiled step releases the GIL, plant.sim_kernel), one per core numba may use.
    threads = max(1, numba.get_num_threads())
    blocks = 1 if plan.noise is not None else max(1, min(_BLOCKS, math.ceil(s / BLOCK / threads)))
    parts = list(draws.parts(blocks))

    def flown(part: Draws) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        out = []
        for d in members:
            loops = loops_of(d, part, plan.coupled)
            flight = fly(loops, perturbed_all(plan.nonlinear, loops), n, plan)  # type: ignore[arg-type]
            out.append((flight.y[axis], flight.u[axis]))
        return out

    if len(parts) > 1 and threads > 1:
        with ThreadPoolExecutor(min(threads, len(parts))) as pool:
            flights = list(pool.map(flown, parts))
    else:
        flights = [flown(part) for part in parts]
    lo = 0
    for part, flight in zip(parts, flights, strict=True):
        sl = slice(lo, lo + len(part))
        for c, (y, u) in enumerate(flight):
            metrics[c, sl] = step_metrics_batch(t, y, u, part.step, req.settling_band)
            if ys is not None and us is not None:
                ys[c, sl], us[c, sl] = y, u
        lo += len(part)
    return Evaluation(metrics, t, ys, us)


def _compiled(
    plan: Plan, members: list[Design], draws: Draws, t: NDArray[np.float64], trajectories: bool
) -> Evaluation:  # fmt: skip
    """:func:`simulate_nonlinear` of noise-free servo laws: each scenario flown whole by the compiled kernel
    (:mod:`tuner.sweep.flight_kernel`), the same flight as :func:`fly`."""
    assert plan.nonlinear is not None
    req = members[0].requirements
    n = t.size
    metrics = np.empty((len(members), len(draws), 5))
    ys, us = [], []
    for c, d in enumerate(members):
        loops = loops_of(d, draws, plan.coupled)
        table = packed_params(perturbed_all(plan.nonlinear, loops), len(draws))
        profiles = [np.tile(_CONSTANT, (n, 1)) if lp.profile is None else lp.profile for lp in loops]
        width = max(p.shape[0] for p in profiles)
        prof = np.stack([np.vstack([p, np.repeat(p[-1:], width - p.shape[0], axis=0)]) for p in profiles])
        y, u = fly_servo(
            [lp.axis for lp in loops], np.stack([lp.gains for lp in loops]), prof,
            np.stack([lp.draws.step for lp in loops]), np.stack([lp.draws.delay for lp in loops]), table, n,
            plan.sample_time,
        )  # fmt: skip
        metrics[c] = step_metrics_batch(t, y, u, draws.step, req.settling_band)
        ys.append(y)
        us.append(u)
    return Evaluation(metrics, t, np.stack(ys) if trajectories else None, np.stack(us) if trajectories else None)
