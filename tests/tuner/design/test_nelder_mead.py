"""The lockstep Nelder-Mead (tuner.design.nelder_mead) against scipy's own, run start by start: the same points."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from tuner.design.nelder_mead import minimize
from tuner.design.search import _simplex


def _rosenbrock(x: np.ndarray) -> float:
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


def _terraced(x: np.ndarray) -> float:
    """Plateaus (ties between vertices, shrinks) and a kink: the branches a smooth bowl never takes."""
    return float(np.round(4.0 * np.sum(np.abs(x - 0.3)), 0) + 0.01 * np.sum(x**2))


@pytest.mark.parametrize("fn", [_rosenbrock, _terraced])
@pytest.mark.parametrize("dim", [2, 3, 6])
def test_the_same_runs_as_scipy(fn, dim: int) -> None:
    rng = np.random.default_rng(dim)
    starts = [rng.uniform(0.0, 1.0, dim) for _ in range(5)]
    for maxfev in (1, dim + 1, dim + 2, 17, 60, 250):
        seen: list[np.ndarray] = []

        def batch(points: np.ndarray, seen: list[np.ndarray] = seen) -> np.ndarray:
            seen.append(points)
            return np.array([fn(p) for p in points])

        got = minimize(batch, [_simplex(x0, 0.05) for x0 in starts], maxfev, 1e-4, 1e-5)
        calls = 0
        for x0, (x, f) in zip(starts, got, strict=True):
            counted = [0]

            def one(p: np.ndarray, counted: list[int] = counted) -> float:
                counted[0] += 1
                return fn(p)

            res = scipy.optimize.minimize(one, x0, method="Nelder-Mead", options={
                "maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-5, "initial_simplex": _simplex(x0, 0.05)})  # fmt: skip
            assert np.array_equal(x, res.x), (fn.__name__, dim, maxfev)
            assert f == res.fun
            calls += counted[0]
        assert sum(p.shape[0] for p in seen) == calls  # every point scipy evaluated, and no other
        assert len(seen) < calls or maxfev <= 1  # in fewer calls: the starts' points share them
