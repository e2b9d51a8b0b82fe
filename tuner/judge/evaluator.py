"""The batched closed-loop evaluator: candidates × scenarios × time steps on the sampled loop.

Each (candidate, scenario) pair is the 100 Hz loop that really runs: the ZOH plant with actuator
lag (:class:`plant.models.DiscretePlant`), the computational delay, and the law of
:mod:`runtime.laws` — the same :func:`runtime.laws.servo_step`, compiled with numba — with its
±u_max clamp and anti-windup. A unit step of size ``r`` is applied at t = 0 from rest.

A model-following 2-DOF law (:mod:`runtime.model_following`) brings its reference model as a
*profile* ``(r, rdot, u_ff)`` per sample of a unit step (:mod:`tuner.judge.feedforward`): it
depends on the candidate's T and the nominal model only, so it is computed once per candidate and
scaled by each scenario's step; the kernel runs the feedback with it. A constant-reference law's
profile is ``(1, 0, 0)``, which leaves its arithmetic bit for bit as before.

The response is scored as :func:`tuner.judge.metrics.metrics_into` scores the sampled output ``y`` and the
law's demand ``u`` before the clamp (so a design that saturates shows ``peak_u > u_max``), bit for bit, but
inside the simulation loop: no trajectory is stored unless asked for. The kernel is
:func:`tuner.judge.lanes.lane_blocks`: :data:`tuner.judge.lanes.LANES` scenarios of one candidate in lock
step, vectorised, bit for bit the one-pair-at-a-time :func:`_pairs` (kept as its readable reference and
tested against it). Small calls run on one thread (:data:`SERIAL_STEPS`), large ones on numba's threads.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.rig import MAX_DELAY
from plant.uncertainty import Scenario
from runtime.laws import ServoGains, servo_step
from runtime.model_following import ModelFollowingGains
from tuner.judge.feedforward import constant_profile, law_profiles
from tuner.judge.lanes import Pairs, blocks, lane_blocks
from tuner.judge.metrics import crossing_at, final_window_start, settling_after

__all__ = [
    "SERIAL_STEPS", "Evaluation", "ScenarioBatch", "evaluate", "gains_array", "plant_step", "scenario_batch", "step_arrays",
]  # fmt: skip

_servo = numba.njit(inline="always")(servo_step)
_NX = 3  # states: up to a second-order plant plus the actuator


@dataclass(frozen=True)
class ScenarioBatch:
    """Scenarios packed into arrays for the kernel (states padded to 3)."""

    phi: NDArray[np.float64]  #: (S, 3, 3)
    gamma: NDArray[np.float64]  #: (S, 3)
    cy: NDArray[np.float64]  #: (S, 3)
    cd: NDArray[np.float64]  #: (S, 3)
    delay: NDArray[np.int64]  #: (S,) samples
    sample_time: float  #: [s]

    def __len__(self) -> int:
        return int(self.delay.shape[0])


@dataclass(frozen=True)
class Evaluation:
    """Metrics of every (candidate, scenario) pair; trajectories when asked for.

    ``metrics`` has shape (C, S, 5) in :data:`tuner.judge.metrics.METRICS` order; ``t`` (N,) [s];
    ``y`` (C, S, N) output and ``u`` (C, S, N) demand [PWM] if ``trajectories=True``.
    """

    metrics: NDArray[np.float64]
    t: NDArray[np.float64]
    y: NDArray[np.float64] | None = None
    u: NDArray[np.float64] | None = None


def scenario_batch(scenarios: Sequence[Scenario], sample_time: float) -> ScenarioBatch:
    """Discretise and pack scenarios at ``sample_time`` [s]."""
    s = len(scenarios)
    phi = np.zeros((s, _NX, _NX))
    gamma = np.zeros((s, _NX))
    cy = np.zeros((s, _NX))
    cd = np.zeros((s, _NX))
    delay = np.zeros(s, dtype=np.int64)
    for i, sc in enumerate(scenarios):
        d = sc.discrete(sample_time)
        n = d.phi.shape[0]
        phi[i, :n, :n] = d.phi
        gamma[i, :n] = d.gamma
        cy[i, :n] = d.cy
        cd[i, :n] = d.cd
        if not 0 <= d.delay <= MAX_DELAY:
            raise ValueError(f"delay {d.delay} outside 0..{MAX_DELAY}")
        delay[i] = d.delay
    return ScenarioBatch(phi, gamma, cy, cd, delay, sample_time)


@numba.njit(inline="always")
def plant_step(
    f: NDArray[np.float64],
    g: NDArray[np.float64],
    ring: NDArray[np.float64],
    k: int,
    delay: int,
    u: float,
    x0: float,
    x1: float,
    x2: float,
) -> tuple[float, float, float]:
    """Put the law's output ``u`` of sample ``k`` on the delay line and advance the ZOH plant ``(f, g)`` one sample."""
    ring[k % (MAX_DELAY + 1)] = u
    ua = ring[(k - delay) % (MAX_DELAY + 1)] if k >= delay else 0.0
    return (
        f[0, 0] * x0 + f[0, 1] * x1 + f[0, 2] * x2 + g[0] * ua,
        f[1, 0] * x0 + f[1, 1] * x1 + f[1, 2] * x2 + g[1] * ua,
        f[2, 0] * x0 + f[2, 1] * x1 + f[2, 2] * x2 + g[2] * ua,
    )


def gains_array(gains: Sequence[ServoGains | ModelFollowingGains]) -> NDArray[np.float64]:
    """Candidates as a (C, 6) array ``[kr, ky, ki, kd, tf, u_max]`` (a 2-DOF law: its feedback)."""
    rows = [g.feedback if isinstance(g, ModelFollowingGains) else g for g in gains]
    return np.array([[g.kr, g.ky, g.ki, g.kd, g.tf, g.u_max] for g in rows], dtype=np.float64).reshape(-1, 6)


@numba.njit(cache=True)
def _pairs(lo: int, hi: int, pairs: Pairs) -> None:
    """Simulate and score the pairs ``lo..hi-1`` (pair p = candidate p // S, scenario p % S), metrics fused into the loop.

    The scalar reference of :func:`tuner.judge.lanes.lane_blocks`, which :func:`evaluate` runs (tests/tuner/judge/test_lanes.py).

    Bit for bit what :func:`tuner.judge.metrics.metrics_into` (and, with ``guard < 1``,
    :func:`tuner.judge.metrics.guarded_settling`) give on the stored trajectory, without storing it:
    first crossings of 10 % and 90 %, running peaks, the last sample outside each band with z there
    and after it, the last turning point beyond the guard band, and the final window (summed
    backwards at the end, in the reference's order). The delay line is a shift register.
    """
    gains, profiles, phi, gamma, cy, cd, delay, r, ts, t, band, guard, metrics, y_out, u_out, store = pairs
    n_s = phi.shape[0]
    n = t.shape[0]
    k0 = final_window_start(t)
    window = np.empty(n - k0)
    guarded = guard < 1.0
    gband = guard * band
    for p in range(lo, hi):
        c = p // n_s
        s = p % n_s
        kr, ky, ki, kd, tf, u_max = gains[c, 0], gains[c, 1], gains[c, 2], gains[c, 3], gains[c, 4], gains[c, 5]
        f00, f01, f02 = phi[s, 0, 0], phi[s, 0, 1], phi[s, 0, 2]
        f10, f11, f12 = phi[s, 1, 0], phi[s, 1, 1], phi[s, 1, 2]
        f20, f21, f22 = phi[s, 2, 0], phi[s, 2, 1], phi[s, 2, 2]
        g0, g1, g2 = gamma[s, 0], gamma[s, 1], gamma[s, 2]
        c0, c1, c2 = cy[s, 0], cy[s, 1], cy[s, 2]
        d0, d1, d2 = cd[s, 0], cd[s, 1], cd[s, 2]
        dl = delay[s]
        ref = r[s]
        prof = profiles[c if profiles.shape[0] > 1 else 0]
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        integ = 0.0
        deriv = 0.0
        u1 = 0.0  # the commands of the last MAX_DELAY samples, newest first
        u2 = 0.0
        u3 = 0.0
        u4 = 0.0
        z_prev = 0.0
        z_prev2 = 0.0
        t10 = math.inf
        t90 = math.inf
        peak = 0.0
        peak_u = 0.0
        out = -1  # last sample outside the band, z there and after it
        z_out = 0.0
        z_next = 0.0
        g_out = -1  # the same for the guard band
        gz_out = 0.0
        gz_next = 0.0
        turn = -1  # last turning point farther than the guard band from the reference
        for k in range(n):
            y = c0 * x0 + c1 * x1 + c2 * x2
            ydot = d0 * x0 + d1 * x1 + d2 * x2
            u, demand, integ, deriv = _servo(
                kr, ky, ki, kd, tf, u_max, ts, integ, deriv, y, ydot, ref * prof[k, 0], ref * prof[k, 1], ref * prof[k, 2]
            )
            ua = u if dl == 0 else u1 if dl == 1 else u2 if dl == 2 else u3 if dl == 3 else u4
            x0, x1, x2 = (
                f00 * x0 + f01 * x1 + f02 * x2 + g0 * ua,
                f10 * x0 + f11 * x1 + f12 * x2 + g1 * ua,
                f20 * x0 + f21 * x1 + f22 * x2 + g2 * ua,
            )
            u4, u3, u2, u1 = u3, u2, u1, u
            if store:
                y_out[c, s, k] = y
                u_out[c, s, k] = demand
            # the step metrics of the sample
            z = y / ref
            if math.isinf(t10) and z >= 0.1:
                t10 = crossing_at(t, k, z_prev, z, 0.1)
            if math.isinf(t90) and z >= 0.9:
                t90 = crossing_at(t, k, z_prev, z, 0.9)
            if k == 0:
                peak = z
            peak = max(peak, z)
            peak_u = max(peak_u, abs(demand))
            if abs(z - 1.0) > band:
                out = k
                z_out = z
            elif out == k - 1:
                z_next = z
            if guarded:
                if abs(z - 1.0) > gband:
                    g_out = k
                    gz_out = z
                elif g_out == k - 1:
                    gz_next = z
                if k >= 2 and (z_prev - z_prev2) * (z - z_prev) <= 0.0 and abs(z_prev - 1.0) > gband:
                    turn = k - 1
            if k >= k0:
                window[k - k0] = z
            z_prev2 = z_prev
            z_prev = z
        m = metrics[c, s]
        m[0] = math.inf if math.isinf(t90) else t90 - t10
        m[1] = settling_after(t, n, out, z_out, z_next, band)
        if guarded and not math.isinf(m[1]) and turn >= max(out + 1, 1):
            m[1] = settling_after(t, n, g_out, gz_out, gz_next, gband)
        m[2] = max(0.0, (peak - 1.0) * 100.0)
        total = 0.0
        for j in range(n - k0 - 1, -1, -1):
            total += window[j]
        m[3] = abs(1.0 - total / (n - k0)) * 100.0
        m[4] = peak_u


@numba.njit(cache=True, parallel=True)
def _kernel_parallel(pairs: Pairs) -> None:
    n_blocks = pairs.gains.shape[0] * blocks(pairs.phi.shape[0])
    chunks = min(n_blocks, _CHUNKS)
    for j in numba.prange(chunks):
        lane_blocks(j * n_blocks // chunks, (j + 1) * n_blocks // chunks, pairs)


_CHUNKS = 64  # chunks of lane blocks the threads share out
SERIAL_STEPS = 2_000_000
"""Below this many closed-loop steps a call runs on one thread (:func:`tuner.judge.lanes.lane_blocks` directly).

On a busy machine waking numba's second thread costs milliseconds (median 16 ms for 1 candidate × 66
scenarios under load, against 0.5 ms on one thread: docs/benchmarks.md); a design calls the evaluator
hundreds of times with one candidate."""


def step_arrays(
    candidates: int, scenarios: ScenarioBatch, reference: ArrayLike, horizon: float, trajectories: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """What a kernel of a step from rest reads and fills: ``(t, r, metrics, y, u)``.

    ``t`` (N,) the sample times [s], ``round(horizon / Ts) + 1`` of them from 0; ``r`` (S,) the step of each
    scenario (``reference`` broadcast); ``metrics`` (C, S, 5) and the trajectories ``y``, ``u`` (C, S, N),
    (1, 1, 1) placeholders unless ``trajectories``, all uninitialised.
    """
    ts = scenarios.sample_time
    n = round(horizon / ts) + 1
    t = np.arange(n, dtype=np.float64) * ts
    s = len(scenarios)
    r = np.broadcast_to(np.asarray(reference, dtype=np.float64), (s,)).copy()
    shape = (candidates, s, n) if trajectories else (1, 1, 1)
    return t, r, np.empty((candidates, s, 5)), np.empty(shape), np.empty(shape)


def evaluate(
    gains: NDArray[np.float64] | Sequence[ServoGains | ModelFollowingGains],
    scenarios: ScenarioBatch | Sequence[Scenario],
    reference: ArrayLike,
    horizon: float,
    band: float = 0.05,
    *,
    guard: float = 1.0,
    sample_time: float | None = None,
    trajectories: bool = False,
    profiles: NDArray[np.float64] | None = None,
) -> Evaluation:
    """Simulate every candidate on every scenario and score the step responses.

    Parameters
    ----------
    gains : (C, 6) array from :func:`gains_array`, or a sequence of :class:`ServoGains` and
        :class:`runtime.model_following.ModelFollowingGains` (their profiles are then built here)
    scenarios : a packed :class:`ScenarioBatch` (reuse it across calls) or a sequence of scenarios
    reference : step size r [rad] (yaw: [rad/s]); a scalar or one per scenario
    horizon : simulated time [s]; ``round(horizon / Ts) + 1`` samples from t = 0
    band : settling band, fraction of r
    guard : below 1, settling times are :func:`tuner.judge.metrics.guarded_settling` (the search's), not the plain ones
    sample_time : Ts [s], needed when ``scenarios`` is not packed yet
    trajectories : also return y and u for every pair (memory C × S × N × 16 bytes)
    profiles : with an array of gains, the unit-step reference profiles (C or 1, N', 3), N' >= N, of
        :mod:`tuner.judge.feedforward`; None for constant-reference laws
    """
    if not isinstance(scenarios, ScenarioBatch):
        if sample_time is None:
            raise ValueError("sample_time is required to pack scenarios")
        scenarios = scenario_batch(scenarios, sample_time)
    ts = scenarios.sample_time
    n = round(horizon / ts) + 1
    if isinstance(gains, np.ndarray):
        g = gains
        prof = constant_profile(n) if profiles is None else profiles
    else:
        g = gains_array(gains)
        prof = law_profiles(gains, n)
    g = np.ascontiguousarray(g, dtype=np.float64)
    if prof.shape[0] not in (1, g.shape[0]) or prof.shape[1] < n or prof.shape[2] != 3:
        raise ValueError(f"profiles of shape {prof.shape} for {g.shape[0]} candidates and {n} samples")
    prof = np.ascontiguousarray(prof, dtype=np.float64)
    s = len(scenarios)
    t, r, metrics, y, u = step_arrays(g.shape[0], scenarios, reference, horizon, trajectories)
    if np.any(r == 0.0):
        raise ValueError("reference must be non-zero")  # the lanes divide without a check (numba's numpy error model)
    pairs = Pairs(
        g, prof, scenarios.phi, scenarios.gamma, scenarios.cy, scenarios.cd, scenarios.delay, r, ts, t, band, guard,
        metrics, y, u, trajectories,
    )  # fmt: skip
    if g.shape[0] * s * n < SERIAL_STEPS:
        lane_blocks(0, g.shape[0] * blocks(s), pairs)
    else:
        _kernel_parallel(pairs)
    return Evaluation(metrics, t, y if trajectories else None, u if trajectories else None)
