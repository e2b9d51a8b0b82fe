"""Scrambled Sobol' points, bit for bit those of ``scipy.stats.qmc.Sobol(d, scramble=True, seed=seed).random(n)``.

The screening stage draws its candidates from a scrambled Sobol' sequence (:func:`tuner.design.search.screen`).
``scipy.stats.qmc`` makes them, but importing ``scipy.stats`` costs 0.65 s (1.1 s on a loaded machine) of every
`tune design` command, most of it formatting the docstrings of ~130 distributions the tuner never uses: a third of
the 2 s budget of an interactive single design. This module draws the same points from the same data: the Joe-Kuo
direction numbers scipy ships (``scipy/stats/_sobol_direction_numbers.npz``, read without importing
``scipy.stats``), the same linear matrix scramble and digital shift from ``numpy.random.default_rng(seed)`` in the
same order, and the same Gray-code order of the points (Bratley and Fox 1988, Algorithm 659; Joe and Kuo 2008).
``tests/tuner/design/test_sobol.py`` checks it against scipy's own, so the designs are the ones scipy's points gave.
"""

from __future__ import annotations

import functools
from importlib.util import find_spec
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["BITS", "scrambled_sobol"]

BITS = 30
"""Bits of each coordinate (scipy's default for ``Sobol``): points are multiples of 2**-30."""


@functools.cache
def _direction_data() -> tuple[NDArray[np.uint64], NDArray[np.uint64]]:
    """The primitive polynomials (d,) and initial direction numbers (d, 18) of scipy's table."""
    spec = find_spec("scipy")
    if spec is None or spec.origin is None:  # pragma: no cover - scipy is a dependency
        raise ModuleNotFoundError("scipy")
    with np.load(Path(spec.origin).parent / "stats" / "_sobol_direction_numbers.npz") as f:
        return f["poly"].astype(np.uint64), f["vinit"].astype(np.uint64)


def _direction_numbers(dim: int) -> NDArray[np.uint64]:
    """The unscrambled direction numbers v (dim, BITS), column j scaled by 2**(BITS - 1 - j) (scipy's ``_initialize_v``)."""
    poly, vinit = _direction_data()
    v = np.zeros((dim, BITS), dtype=np.uint64)
    v[0, :] = 1
    for d in range(1, dim):
        p = int(poly[d])
        m = p.bit_length() - 1
        row = [int(x) for x in vinit[d, :m]]
        for j in range(m, BITS):
            new = row[j - m]
            for k in range(m):
                if (p >> (m - 1 - k)) & 1:
                    new ^= row[j - k - 1] << (k + 1)
            row.append(new)
        v[d, :] = row[:BITS]
    return v << np.arange(BITS - 1, -1, -1, dtype=np.uint64)[None, :]


def _scrambled(v: NDArray[np.uint64], ltm: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """Owen's linear matrix scramble of the direction numbers by lower-triangular bit matrices (scipy's ``_cscramble``).

    Bit p of the scrambled number is the parity of (row BITS-1-p of the matrix, read as a number whose bit k is its entry
    BITS-1-k) AND the direction number."""
    dim = v.shape[0]
    ltm = ltm.copy()
    ltm[:, np.arange(BITS), np.arange(BITS)] = 1
    weights = np.uint64(1) << np.arange(BITS - 1, -1, -1, dtype=np.uint64)
    rows = (ltm * weights[None, None, :]).sum(axis=2, dtype=np.uint64)  # (dim, BITS): row p as a number
    out = np.zeros_like(v)
    for d in range(dim):
        for j in range(BITS):
            anded = rows[d] & v[d, j]  # (BITS,), one per p
            parity = np.array([bin(int(a)).count("1") & 1 for a in anded], dtype=np.uint64)
            out[d, j] = int((parity << np.arange(BITS, dtype=np.uint64)[::-1]).sum())
    return out


def scrambled_sobol(dim: int, n: int, seed: int) -> NDArray[np.float64]:
    """The first ``n`` points (n, dim) in [0, 1) of the scrambled Sobol' sequence of ``seed`` (module docstring)."""
    rng = np.random.default_rng(seed)
    shift = rng.integers(2, size=(dim, BITS), dtype=np.uint32).astype(np.uint64) @ (
        np.uint64(1) << np.arange(BITS, dtype=np.uint64)
    )
    ltm = np.tril(rng.integers(2, size=(dim, BITS, BITS), dtype=np.uint32)).astype(np.uint64)
    v = _scrambled(_direction_numbers(dim), ltm)
    k = np.arange(n, dtype=np.uint64)
    gray = k ^ (k >> np.uint64(1))  # point k is the shift XOR the direction numbers of gray(k)'s set bits
    quasi = np.broadcast_to(shift, (n, dim)).copy()
    for b in range(BITS):
        on = ((gray >> np.uint64(b)) & np.uint64(1)).astype(bool)
        if not on.any():
            break
        quasi[on] ^= v[:, b]
    return quasi.astype(np.float64) / 2.0**BITS
