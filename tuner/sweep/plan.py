"""What a sweep simulates: the designs (gain files), the space each is drawn over, and how many samples, in picklable form."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.judge.spec import Requirements
from tuner.sweep.imu_noise import Noise
from tuner.sweep.sampling import BLOCK, Space

if TYPE_CHECKING:
    from plant.simulator import SimParams

__all__ = ["CHUNK", "Design", "Plan"]

CHUNK = 16 * BLOCK
"""Scenarios per unit of work. Fixed, so that the work split never depends on the engine or its workers."""


@dataclass(frozen=True)
class Design:
    """One gain file in a sweep.

    label: the file's name; gains: ``[kr, ky, ki, kd, tf, u_max]`` (see :mod:`runtime.laws`);
    requirements: the spec for its axis; space: what its scenarios are drawn over; partners: in a
    coupled sweep, the designs flown on the other axes at the same time (the first file given for
    each other axis; none for an axis without a file), each without partners of its own;
    profile: a 2-DOF law's unit-step reference profile (N, 3) over the horizon
    (:mod:`tuner.judge.feedforward`), None for a constant-reference law; mpc: an MPC law (its ``gains`` row
    is then nan: the law is judged by its batched twin, :func:`tuner.judge.mpc_twin.evaluate_mpc`, on the linear
    path, and by :mod:`tuner.sweep.mpc_law`'s tick on the noisy and nonlinear ones).
    """

    label: str
    path: str
    axis: str
    controller: str
    gains: NDArray[np.float64]
    requirements: Requirements
    space: Space
    partners: tuple[Design, ...] = ()
    profile: NDArray[np.float64] | None = None
    mpc: MpcGains | None = None
    robust: RobustFfGains | None = None  #: a robust-ff law (gains row nan: judged by its twin, linear path only)


@dataclass(frozen=True)
class Plan:
    """A whole sweep: every design on scenarios ``0 .. samples - 1`` of ``seed``.

    sample_time: Ts [s]; noise: IMU noise through the complementary filter, or None;
    nonlinear: the rig simulator's nominal parameters to fly every scenario on the nonlinear
    3-DoF rig, or None for the linear axis model; coupled: fly each design with its partners
    closed-loop and stepped at the same time (nonlinear only), rather than its axis alone.
    """

    designs: tuple[Design, ...]
    samples: int
    seed: int
    sample_time: float
    noise: Noise | None = None
    nonlinear: SimParams | None = None
    coupled: bool = False

    def chunks(self) -> list[tuple[int, int]]:
        """The ``(start, stop)`` scenario ranges of the units of work, in order."""
        return [(s, min(s + CHUNK, self.samples)) for s in range(0, self.samples, CHUNK)]

    def only(self, index: int, *, spread: float | None = None) -> Plan:
        """The plan of one design (its partners come with it), optionally at another spread."""
        d = self.designs[index]
        if spread is not None:
            d = dataclasses.replace(d, space=dataclasses.replace(d.space, spread=spread))
        return dataclasses.replace(self, designs=(d,))
