"""The screening's Sobol' points are scipy's, bit for bit, without importing scipy.stats in the tuner."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy.stats import qmc

from tuner.design.sobol import scrambled_sobol


@pytest.mark.parametrize(
    ("dim", "n", "seed"),
    [(1, 8, 0), (2, 512, 1), (4, 8192, 0), (5, 100, 0), (6, 2048, 3), (7, 64, 12345), (12, 256, 0)],
)
def test_equals_scipy_scrambled_sobol(dim: int, n: int, seed: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns that n = 100 is not a power of 2
        expected = qmc.Sobol(dim, scramble=True, seed=seed).random(n)
    got = scrambled_sobol(dim, n, seed)
    assert got.shape == (n, dim)
    np.testing.assert_array_equal(got, expected)


def test_design_search_does_not_import_scipy_stats() -> None:
    # the reason for the module: importing tuner.design.job (every `tune design`) must not pay for scipy.stats
    code = "import sys, tuner.design.job; print('scipy.stats' in sys.modules, 'casadi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
