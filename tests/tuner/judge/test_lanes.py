"""The evaluator's lane kernel against the scalar one, and its branch-free law against :func:`runtime.laws.servo_step`.

Both references are outside the lane code: :func:`runtime.laws.servo_step` is the law the rig runs, and
:func:`tuner.judge.evaluator._pairs` is the one-pair-at-a-time kernel the evaluator ran before the lanes
(itself checked against :mod:`tuner.judge.metrics` on stored trajectories and python-control in
test_fused_metrics.py and test_evaluator.py). Equality is bit for bit: same bits, NaN where NaN.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.rig import MAX_DELAY, load_rig
from plant.uncertainty import scenarios
from runtime.laws import servo_step
from tuner.design.families import family
from tuner.judge import evaluator, lanes
from tuner.judge.evaluator import scenario_batch
from tuner.judge.spec import load_spec

RIG = load_rig()
SPEC = load_spec()


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal as IEEE doubles bit for bit (so -0.0 differs from 0.0; any NaN equals any NaN)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    nan = np.isnan(a) & np.isnan(b)
    return bool(np.all(nan | (a.view(np.int64) == b.view(np.int64))))


def test_servo_lane_equals_servo_step_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    n = 20_000
    cols = [
        rng.uniform(-50, 50, n),  # kr
        rng.uniform(-50, 80, n),  # ky
        rng.uniform(-5, 100, n),  # ki
        rng.uniform(-2, 10, n),  # kd
        np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0, 0.1, n)),  # tf
        np.where(rng.random(n) < 0.5, rng.uniform(0.0, 5.0, n), rng.uniform(0, 300, n)),  # u_max: often saturating
        np.full(n, 0.01),  # Ts
        rng.normal(0, 50, n),  # integral
        rng.normal(0, 20, n),  # derivative
        rng.normal(0, 0.3, n),  # y
        rng.normal(0, 3, n),  # ydot
        rng.normal(0, 0.3, n),  # r
        rng.normal(0, 1, n),  # rdot
        rng.normal(0, 20, n),  # u_ff
    ]
    rows = np.stack(cols, axis=1)
    # the edges: zero error, zero limits, signed zeros, infinities and NaN in the measurement
    special = rows[:8].copy()
    special[0, 9] = special[0, 11]  # e = 0
    special[1, 5] = 0.0
    special[2, 7:9] = -0.0
    special[3, 9] = np.inf
    special[4, 9] = -np.inf
    special[5, 9] = np.nan
    special[6, 10] = np.nan
    special[7, 5] = -1.0  # a negative limit: both clamps apply, the upper one wins
    rows = np.vstack([rows, special])
    compiled = evaluator._servo  # the law as the evaluator compiled it before the lanes

    def lane(args: tuple[float, ...]) -> tuple[float, float, float, float]:
        """servo_lane on servo_step's arguments: the gains and the state grouped, Ts last."""
        return lanes.servo_lane(args[:6], args[7:9], *args[9:], args[6])  # type: ignore[arg-type]

    for row in rows:
        args = tuple(float(v) for v in row)
        want = servo_step(*args)
        got = lane(args)
        assert _same_bits(np.array(got), np.array(want)), (args, got, want)
    first = tuple(map(float, rows[0]))
    assert _same_bits(np.array(lane(first)), np.array(compiled(*first)))
    # the set is not trivial: saturated and unsaturated, integrator held and advanced
    u_max = rows[:n, 5]
    demand = np.array([servo_step(*map(float, r))[1] for r in rows[:200]])
    assert (np.abs(demand) > u_max[:200]).any() and (np.abs(demand) < u_max[:200]).any()


def _candidates(controller: str, axis: str, n: int) -> np.ndarray:
    fam = family(controller, axis, RIG)
    rng = np.random.default_rng(5)
    rows = fam.servo_rows(fam.from_unit(rng.random((n, fam.dim))))
    return np.ascontiguousarray(rows[np.all(np.isfinite(rows), axis=1)])


@pytest.mark.parametrize("guard", [1.0, 0.9])
@pytest.mark.parametrize("shared_profile", [True, False])
def test_lane_kernel_equals_the_scalar_kernel(guard: float, shared_profile: bool) -> None:
    """Every delay 0..MAX_DELAY, a last block padded (37 scenarios), reference profiles, stored trajectories."""
    req = SPEC.requirements("pitch")
    base = scenarios(RIG, "pitch", SPEC.robustness)
    cases = [dataclasses.replace(sc, delay=i % (MAX_DELAY + 1)) for i, sc in enumerate(base[:37])]
    batch = scenario_batch(cases, RIG.sample_time)
    gains = _candidates("pid", "pitch", 6)
    ts = RIG.sample_time
    n = round(req.horizon / ts) + 1
    t = (np.arange(n) * ts).astype(np.float64)
    rng = np.random.default_rng(7)
    # a profile that moves: r, rdot and u_ff all vary in time (a 2-DOF law's reference model)
    c_prof = 1 if shared_profile else gains.shape[0]
    prof = np.empty((c_prof, n + 3, 3))
    prof[..., 0] = 1.0 - np.exp(-np.arange(n + 3) * ts / rng.uniform(0.05, 0.3, (c_prof, 1)))
    prof[..., 1] = np.gradient(prof[..., 0], ts, axis=1)
    prof[..., 2] = rng.uniform(-30, 30, (c_prof, 1)) * np.exp(-np.arange(n + 3) * ts / 0.1)
    r = rng.uniform(0.05, 0.3, len(cases)) * np.where(rng.random(len(cases)) < 0.3, -1.0, 1.0)
    results = []
    for kernel, count in (
        (evaluator._pairs, gains.shape[0] * len(cases)),
        (lanes.lane_blocks, gains.shape[0] * lanes.blocks(len(cases))),
    ):
        metrics = np.full((gains.shape[0], len(cases), 5), -7.0)
        y = np.full((gains.shape[0], len(cases), n), -7.0)
        u = np.full((gains.shape[0], len(cases), n), -7.0)
        kernel(
            0, count,
            lanes.Pairs(gains, prof, batch.phi, batch.gamma, batch.cy, batch.cd, batch.delay, r, ts, t,
                        req.settling_band, guard, metrics, y, u, True),
        )  # fmt: skip
        results.append((metrics, y, u))
    (m0, y0, u0), (m1, y1, u1) = results
    assert _same_bits(m1, m0)
    assert _same_bits(y1, y0)
    assert _same_bits(u1, u0)
    # not trivial: settled and unsettled pairs, saturating ones, never-rising ones
    assert np.isfinite(m0[..., 1]).any() and np.isinf(m0[..., 1]).any()
    assert (m0[..., 4] > gains[:, None, 5]).any()


def test_evaluate_rejects_a_zero_reference() -> None:
    cases = scenarios(RIG, "pitch", SPEC.robustness)[:3]
    with pytest.raises(ValueError, match="non-zero"):
        evaluator.evaluate(_candidates("pid", "pitch", 1), cases, [0.1, 0.0, 0.1], 1.0, sample_time=RIG.sample_time)
