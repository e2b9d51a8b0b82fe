"""Drawing Monte Carlo scenarios around an axis's nominal plant, reproducibly, in blocks of a fixed size.

A scenario is a set of factors on the nominal model of the rig (plant gain, damping, stiffness or,
for the first-order yaw model, the pole), the actuator gain and time constant (Eq. 21-23), the
computational delay and the step size. Each is drawn from seven uniform numbers per scenario;
the uniforms of scenario ``i`` come from the block ``i // BLOCK``, whose generator is keyed by
``(seed, block)`` alone. So scenario ``i`` is the same whatever the chunking, the engine or the
total number of samples, and the same uniforms serve every spread (common random numbers: the
yield against spread is a smooth curve and its bisection is well posed).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.special
from numpy.typing import NDArray

from plant.models import TransferFunction
from plant.rig import Actuator
from plant.uncertainty import Scenario

__all__ = [
    "BLOCK",
    "DISTRIBUTIONS",
    "PARAMETERS",
    "Distribution",
    "Draws",
    "Space",
    "by_block",
    "draw",
    "draw_at",
    "noise_block",
    "uniforms",
]

BLOCK = 1024
"""Scenarios per random block; chunks of work are whole numbers of blocks."""

PARAMETERS = ("gain", "damping", "stiffness", "actuator_gain", "actuator_tau", "delay", "step")
"""The drawn quantities, one uniform column each. For yaw, ``stiffness`` is the pole and ``damping`` is unused."""

DISTRIBUTIONS = ("uniform", "normal")
Distribution = Literal["uniform", "normal"]

_PARAM_STREAM = 0  # generator keys (stream, block): parameters and IMU noise never share numbers
_NOISE_STREAM = 1
_NORMAL_TAIL = 2.0  # the normal draw is truncated at ±2σ, so both distributions span 1 ± spread


@dataclass(frozen=True)
class Space:
    """What one axis's scenarios are drawn around, and how widely.

    plant: nominal model (actuator output -> axis output); actuator: nominal actuator;
    delays: the computational delays [samples] drawn with equal probability; step: nominal
    reference step [rad] (yaw: [rad/s]); spread: relative half-width of every factor, in [0, 1);
    distribution: ``uniform`` on ``1 ± spread``, or ``normal`` with σ = spread / 2 truncated to
    ``1 ± spread``.
    """

    axis: str
    model: str
    plant: TransferFunction
    actuator: Actuator
    delays: tuple[int, ...]
    step: float
    spread: float
    distribution: Distribution


@dataclass(frozen=True)
class Draws:
    """Scenarios ``index[0] .. index[-1]`` of a sweep, as arrays of length n.

    gain, damping, stiffness: factors on the nominal model's numerator, ``s`` and ``s^0``
    coefficients (yaw: ``stiffness`` scales the pole); actuator_gain: factor on the actuator gain;
    actuator_tau: actuator time constant [s]; delay: computational delay [samples]; step: the
    reference step [rad] (yaw: [rad/s]).
    """

    index: NDArray[np.int64]
    gain: NDArray[np.float64]
    damping: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    actuator_gain: NDArray[np.float64]
    actuator_tau: NDArray[np.float64]
    delay: NDArray[np.int64]
    step: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def rows(self, lo: int, hi: int) -> Draws:
        """Rows ``lo .. hi - 1``."""
        return Draws(*(getattr(self, f.name)[lo:hi] for f in dataclasses.fields(Draws)))

    def parts(self, blocks: int = 1) -> Iterator[Draws]:
        """The draws in pieces of at most ``blocks * BLOCK`` rows."""
        size = blocks * BLOCK
        for lo in range(0, len(self), size):
            yield self.rows(lo, lo + size)

    @staticmethod
    def joined(parts: Sequence[Draws]) -> Draws:
        """Several draws as one (for one batched simulation); scenario numbers may repeat."""
        return Draws(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(Draws)))

    def table(self) -> NDArray[np.float64]:
        """The draws as an (n, 7) array in :data:`PARAMETERS` order."""
        return np.column_stack([np.asarray(getattr(self, p), dtype=np.float64) for p in PARAMETERS])

    def scenario(self, j: int, space: Space) -> Scenario:
        """Row ``j`` as a :class:`plant.uncertainty.Scenario` (for re-simulation and labels)."""
        damping = float(self.damping[j]) if space.plant.order == 2 else 1.0
        plant = space.plant.scaled(float(self.gain[j]), damping, float(self.stiffness[j]))
        actuator = Actuator(space.actuator.gain * float(self.actuator_gain[j]), float(self.actuator_tau[j]))
        return Scenario(
            space.axis,
            space.model,
            plant,
            actuator,
            int(self.delay[j]),
            f"sample {int(self.index[j])}: " + self.describe(j, space),
        )

    def describe(self, j: int, space: Space) -> str:
        """Row ``j`` in words, e.g. ``gain x1.18 damping x0.91 ... delay=1 step=0.17``."""
        names = ("gain", "damping", "stiffness") if space.plant.order == 2 else ("gain", "pole")
        columns = (self.gain, self.damping, self.stiffness) if space.plant.order == 2 else (self.gain, self.stiffness)
        text = " ".join(f"{n} x{float(c[j]):.3f}" for n, c in zip(names, columns, strict=True))
        return (
            f"{text} actuator_gain x{float(self.actuator_gain[j]):.3f} tau={float(self.actuator_tau[j]):.4f}s "
            f"delay={int(self.delay[j])} step={float(self.step[j]):.4g}"
        )


def uniforms(seed: int, block: int) -> NDArray[np.float64]:
    """The (BLOCK, 7) uniform numbers in [0, 1) of one block, keyed by ``(seed, block)`` only."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_PARAM_STREAM, block)))
    return rng.random((BLOCK, len(PARAMETERS)))


def noise_block(seed: int, block: int, samples: int, channels: int) -> NDArray[np.float64]:
    """Standard normal IMU noise of one block, shape (BLOCK, samples, channels), keyed by ``(seed, block)`` only."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_NOISE_STREAM, block)))
    return rng.standard_normal((BLOCK, samples, channels))


def _factors(u: NDArray[np.float64], spread: float, distribution: Distribution) -> NDArray[np.float64]:
    """Map uniforms to factors on ``1 ± spread`` (uniform, or the truncated normal of :class:`Space`)."""
    if distribution == "uniform":
        return 1.0 + spread * (2.0 * u - 1.0)
    lo = scipy.special.ndtr(-_NORMAL_TAIL)
    z = scipy.special.ndtri(lo + u * (1.0 - 2.0 * lo))
    return 1.0 + (spread / _NORMAL_TAIL) * np.asarray(z, dtype=np.float64)


def by_block(indices: NDArray[np.int64], block: Callable[[int], NDArray[np.float64]]) -> NDArray[np.float64]:
    """Rows ``indices`` of the per-block arrays ``block(b)`` (row ``i`` is row ``i % BLOCK`` of block ``i // BLOCK``).

    One block is generated at a time and dropped once its rows are taken.
    """
    blocks = indices // BLOCK
    out: NDArray[np.float64] | None = None
    for b in np.unique(blocks):
        rows = np.flatnonzero(blocks == b)
        values = block(int(b))[indices[rows] - b * BLOCK]
        if out is None:
            out = np.empty((indices.shape[0], *values.shape[1:]))
        out[rows] = values
    assert out is not None, "no scenarios asked for"
    return out


def draw(space: Space, seed: int, start: int, stop: int) -> Draws:
    """Scenarios ``start .. stop - 1`` of the sweep with ``seed`` over ``space``."""
    return draw_at(space, seed, np.arange(start, stop, dtype=np.int64))


def draw_at(space: Space, seed: int, indices: NDArray[np.int64]) -> Draws:
    """Scenarios number ``indices`` (any order) of the sweep with ``seed`` over ``space``."""
    u = by_block(indices, lambda b: uniforms(seed, b))
    f = _factors(u, space.spread, space.distribution)
    delays = np.asarray(space.delays, dtype=np.int64)
    pick = np.minimum((u[:, 5] * len(delays)).astype(np.int64), len(delays) - 1)
    return Draws(
        index=indices.copy(),
        gain=f[:, 0],
        damping=f[:, 1],
        stiffness=f[:, 2],
        actuator_gain=f[:, 3],
        actuator_tau=space.actuator.tau * f[:, 4],
        delay=delays[pick],
        step=space.step * f[:, 6],
    )
