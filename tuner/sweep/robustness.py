"""The robustness requirements of a sweep's scenarios: the loop's stability margins and command noise, per scenario.

A gain file passes a sweep's scenario only if it meets every requirement its spec states, not the
step's five alone. On the linear path (and the noisy one, whose plant is the same linear model) each
drawn scenario's sampled loop is built as the judge builds it (:func:`tuner.sweep.zoh.scenario_batch`)
and judged, all at once with numpy:

- the margin floors ``gain_margin_db``, ``phase_margin_deg``, ``delay_margin_ms`` and ``disk_margin``
  of the loop broken at the actuator input (:func:`tuner.judge.margins.loop_margins`, the law as a linear
  controller, :func:`tuner.judge.linear_law.linear_law`), as relative margins
  (:func:`tuner.judge.robust_verdict.robust_margins`);
- ``command_noise`` (PWM RMS, at most): the stationary RMS of the demand from the IMU noise that
  ``tune sweep --noise`` applies (:func:`tuner.sweep.noise.default_noise`, on 9.81 m/s^2) through the
  complementary filter (:func:`tuner.judge.loop_stability.command_noise_batch`); a loop unstable with the
  filter in it fails it whatever the limit. Not judged for an MPC gain file (its noise loop has no batched
  form; its claim in the gain file judges it on the design's scenario set).

The disturbance requirement is not judged per scenario (it is a second simulation per scenario; the
gain file's own verdict holds it). The nonlinear path has no per-scenario linear loop of its own and
judges the step alone: :func:`robust_judge` returns None there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from runtime.laws import ServoGains
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.linear_law import LinearLaw, linear_law
from tuner.judge.loop_stability import command_noise_batch
from tuner.judge.margins import LoopMargins, loop_margins
from tuner.judge.robust_verdict import robust_margins
from tuner.judge.spec import Requirements
from tuner.sweep.imu_noise import default_noise
from tuner.sweep.plan import Design, Plan
from tuner.sweep.robust_kernel import LoopTables, judge_batch, loop_tables
from tuner.sweep.sampling import Draws, Space
from tuner.sweep.zoh import scenario_batch

__all__ = ["PART", "RobustJudge", "draws_of", "robust_judge"]

PART = 1024
"""Scenarios judged per piece on the MPC's path (the margins' kernel, :mod:`tuner.judge.loop_frequency`, works one
scenario at a time; a piece bounds the closed loops' eigenvalue problem, 1,024 small matrices). The servo laws' path
(:mod:`tuner.sweep.robust_kernel`) needs no pieces: it keeps nothing per scenario but its results."""


@dataclass(frozen=True)
class RobustJudge:
    """The robustness requirements of one design, ready to judge drawn scenarios.

    names: the active requirements in spec spelling (the columns :meth:`judge` returns); law: the
    loop's linear controller; noise_row: the law's canonical row (1, 6) for the command noise, or None
    when it is not judged; sample_time: Ts [s].
    """

    names: tuple[str, ...]
    requirements: Requirements
    law: LinearLaw
    noise_row: NDArray[np.float64] | None
    sample_time: float
    angle: bool
    tables: LoopTables | None = None
    """The compiled judge's per-file tables (:mod:`tuner.sweep.robust_kernel`); None for an MPC law."""

    def judge(self, draws: Draws, space: Space) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Values (n, k) in each requirement's unit, relative margins (n, k) and strictness (k,) on ``draws``.

        A relative margin is ``(value - floor) / floor`` for a margin floor and ``(limit - rms) / limit`` for
        the command noise (``-inf`` where the loop with the filter is unstable), as the gain file's verdict.
        """
        if self.tables is not None:
            v, r = self.judge_batch(scenario_batch(draws, space, self.sample_time))
            return v, r, np.zeros(len(self.names), dtype=bool)
        values, rel = [], []
        for lo in range(0, len(draws), PART):
            v, r = self._part(draws.rows(lo, lo + PART), space)
            values.append(v)
            rel.append(r)
        k = len(self.names)
        strict = np.zeros(k, dtype=bool)  # floors and the noise limit are met at equality
        if not values:
            return np.zeros((0, k)), np.zeros((0, k)), strict
        return np.concatenate(values), np.concatenate(rel), strict

    def judge_batch(self, batch: ScenarioBatch) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Values and relative margins (n, k) on scenarios already discretised (the simulation's own batch); the
        compiled path (:attr:`tables` set)."""
        assert self.tables is not None
        out = judge_batch(self.tables, batch)
        nan = np.full(len(batch), np.nan)
        margins = LoopMargins(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 6] > 0.5, nan, nan, nan)
        return self._columns(margins, out[:, 5] if self.noise_row is not None else None, len(batch))

    def _columns(
        self, margins: LoopMargins, rms: NDArray[np.float64] | None, n: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        req = self.requirements
        names, rel, _ = robust_margins(req, margins, None, nominal_first=False)  # random plants: no nominal one
        values = [margins.value(n) for n in names]
        cols = [rel[:, j] for j in range(rel.shape[1])]
        if rms is not None:
            values.append(rms)
            with np.errstate(invalid="ignore"):
                cols.append(np.where(np.isfinite(rms), (req.command_noise - rms) / req.command_noise, -math.inf))
        return (np.stack(values, axis=1) if values else np.zeros((n, 0)), np.stack(cols, axis=1) if cols else np.zeros((n, 0)))

    def _part(self, draws: Draws, space: Space) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        batch = scenario_batch(draws, space, self.sample_time)
        margins = loop_margins(self.law, batch)
        rms = None
        if self.noise_row is not None:
            nz = default_noise()
            var = ((nz.imu.accel / nz.gravity) ** 2, nz.imu.gyro**2)
            rms = command_noise_batch(self.noise_row, batch, var, nz.time_constant, angle=self.angle)[0]
        return self._columns(margins, rms, len(draws))


def draws_of(params: NDArray[np.float64], start: int) -> Draws:
    """A chunk's drawn parameter table (n, 7) (:meth:`tuner.sweep.sampling.Draws.table`) back as draws ``start ..``."""
    return Draws(
        index=np.arange(start, start + params.shape[0], dtype=np.int64),
        gain=params[:, 0], damping=params[:, 1], stiffness=params[:, 2], actuator_gain=params[:, 3],
        actuator_tau=params[:, 4], delay=params[:, 5].astype(np.int64), step=params[:, 6],
    )  # fmt: skip


def robust_judge(design: Design, plan: Plan) -> RobustJudge | None:
    """The judge of ``design``'s robustness requirements on ``plan``'s scenarios; None if it has none or the path is nonlinear."""
    if plan.nonlinear is not None:
        return None
    req = design.requirements
    floors = tuple(n for n in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin") if getattr(req, n) > 0)
    noise = math.isfinite(req.command_noise) and design.mpc is None
    if not floors and not noise:
        return None
    noise = noise and design.robust is None  # as the MPC's: its unconstrained law is the MPC's (runtime.robust_ff)
    if design.mpc is not None or design.robust is not None:
        law = linear_law(design.mpc if design.mpc is not None else design.robust, plan.sample_time)  # type: ignore[arg-type]
    else:
        kr, ky, ki, kd, tf, u_max = (float(v) for v in design.gains)
        law = linear_law(ServoGains(kr, ky, ki, kd, tf, u_max), plan.sample_time)
    names = floors + (("command_noise",) if noise else ())
    row = design.gains[None, :] if noise else None
    angle = design.axis != "yaw"
    tables = None
    if design.mpc is None:
        nz = default_noise()
        var = ((nz.imu.accel / nz.gravity) ** 2, nz.imu.gyro**2)
        tables = loop_tables(law, None if row is None else row[0], plan.sample_time, var, nz.time_constant, angle, bool(floors))
    return RobustJudge(names, req, law, row, plan.sample_time, angle, tables)
