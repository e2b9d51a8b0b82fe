"""The stationary covariance of a stable discrete loop: ``P = A P A' + Q`` by doubling (Smith's method), batched.

``P = sum_k A^k Q A'^k``; each doubling step adds the next ``2^j`` terms at once (``P += A_j P A_j'``,
``A_j+1 = A_j^2``), so 64 steps cover any loop whose spectral radius is below 1 by more than rounding.
Well conditioned however the loop's states are scaled, unlike a solve of the Kronecker form.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["lyapunov_sum"]

_STEPS = 64
_NEGLIGIBLE = 1e-18  # stop once every A^(2^j) entry is below this: the terms left add nothing in float64


def lyapunov_sum(a: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``P = sum_k A^k Q A'^k`` for ``a`` (..., n, n) and ``q`` (..., n, n), any leading (batch) shape.

    For an unstable ``a`` the sum diverges to inf or nan (no warning): the caller reports such a loop itself.
    """
    p, ak = np.array(q, dtype=np.float64, copy=True), np.array(a, dtype=np.float64, copy=True)
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(_STEPS):
            p = p + ak @ p @ np.swapaxes(ak, -1, -2)
            ak = ak @ ak
            if not np.any(np.abs(ak) > _NEGLIGIBLE):
                break
    return p
