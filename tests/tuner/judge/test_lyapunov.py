"""The one discrete-Lyapunov sum (command noise, one loop or a batch) against scipy's solver."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from tuner.judge.lyapunov import lyapunov_sum


def _stable(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    m = rng.standard_normal((n, n))
    return radius * m / np.abs(np.linalg.eigvals(m)).max()


def test_one_loop_and_a_batch_agree_with_scipys_discrete_lyapunov() -> None:
    rng = np.random.default_rng(7)
    a = np.stack([np.stack([_stable(rng, 6, r) for r in (0.3, 0.9, 0.999)]) for _ in range(2)])  # (2, 3, 6, 6)
    b = rng.standard_normal((2, 3, 6, 2))
    q = b @ np.swapaxes(b, -1, -2)
    p = lyapunov_sum(a, q)
    for i in range(2):
        for j in range(3):
            want = scipy.linalg.solve_discrete_lyapunov(a[i, j], q[i, j])
            np.testing.assert_allclose(p[i, j], want, rtol=1e-8, atol=1e-10 * np.abs(want).max())
            np.testing.assert_allclose(lyapunov_sum(a[i, j], q[i, j]), p[i, j], rtol=1e-12, atol=0)  # one loop = its row


def test_an_unstable_loop_diverges_without_a_warning() -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = lyapunov_sum(np.array([[1.5]]), np.array([[1.0]]))
    assert not np.isfinite(p).all()
