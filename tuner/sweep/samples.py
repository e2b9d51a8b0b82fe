"""``samples.csv``: one row per scenario and gain file, written chunk by chunk as the sweep goes.

Columns: ``file, axis, scenario`` (the scenario number, the same plant for every file of an
axis), the drawn ``gain, damping, stiffness`` factors (``pole`` instead of the last two for
yaw), ``actuator_gain`` (factor), ``actuator_tau`` [s], ``delay`` [samples], ``step`` [rad or
rad/s], the five metrics (s, s, %, %, PWM; ``inf`` for never), ``pass_<metric>`` per step requirement,
``pass_robustness`` (1 = meets every stability-margin and command-noise requirement of
:mod:`tuner.sweep.robustness`; empty where they are not judged: the nonlinear path, or a spec without
them) and ``pass`` (1 = meets every requirement). Rows are ordered by scenario, then file, so the file
does not depend on how the work was split.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

from tuner.judge.metrics import METRICS
from tuner.sweep.csv_rows import EMPTY, FLOAT, INT, format_rows
from tuner.sweep.plan import Design

__all__ = ["HEADER", "NUMBER_BYTES", "SamplesWriter", "estimated_size"]

HEADER = (
    "file", "axis", "scenario", "gain", "damping", "stiffness", "pole", "actuator_gain", "actuator_tau", "delay", "step",
    *METRICS, *(f"pass_{m}" for m in METRICS), "pass_robustness", "pass",
)  # fmt: skip

NUMBER_BYTES = 13
"""Bytes a row spends on each of its twelve ``%.10g`` numbers, with its comma: an estimate from real sweeps
(a factor near 1 such as ``1.039154587`` is 11 characters, a small metric ``0.0001234567891`` 15, ``inf`` 3)."""


def estimated_size(designs: Sequence[Design], samples: int) -> int:
    """Bytes samples.csv will hold for ``samples`` scenarios of ``designs``, estimated before the sweep (within some 10 %)."""
    per_scenario = sum(
        len(_quoted(d.label)) + len(d.axis) + len(str(max(samples - 1, 0))) + 12 * NUMBER_BYTES + 2 * (len(METRICS) + 2) + 3
        for d in designs
    )
    return len(",".join(HEADER)) + 1 + samples * per_scenario


def _quoted(text: str) -> str:
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n') else text


class SamplesWriter:
    """Appends the rows of each chunk to ``path`` (opened on enter, closed on exit)."""

    def __init__(self, path: Path, designs: Sequence[Design]) -> None:
        self.path = path
        self._labels = [f"{_quoted(d.label)},{d.axis},".encode() for d in designs]
        self._orders = [2 if d.space.plant.order == 2 else 1 for d in designs]
        self._file: TextIO | None = None

    def __enter__(self) -> SamplesWriter:
        self._file = self.path.open("w", newline="")
        self._file.write(",".join(HEADER) + "\n")
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._file is not None:
            self._file.close()

    def write(
        self,
        start: int,
        params: Sequence[NDArray[np.float64]],
        metrics: Sequence[NDArray[np.float64]],
        flags: Sequence[NDArray[np.bool_]],
    ) -> None:
        """Rows of scenarios ``start ..`` for every design: params (n, 7), metrics (n, 5), flags (n, 5 + k) each
        (the step's five, then any robustness requirement's: they count in ``pass``)."""
        assert self._file is not None, "use SamplesWriter as a context manager"
        prefixes, tables, kinds = [], [], []
        for label, order, p, m, ok in zip(self._labels, self._orders, params, metrics, flags, strict=True):
            n = m.shape[0]
            index = np.arange(start, start + n, dtype=np.float64)[:, None]
            blank = np.zeros((n, 1))
            model = np.hstack([p[:, 0:3], blank]) if order == 2 else np.hstack([p[:, 0:1], blank, blank, p[:, 2:3]])
            judged = ok.shape[1] > len(METRICS)
            robust = ok[:, len(METRICS) :].all(axis=1, keepdims=True).astype(np.float64) if judged else blank
            tables.append(np.hstack(
                [index, model, p[:, 3:7], m, ok[:, : len(METRICS)].astype(np.float64), robust,
                 ok.all(axis=1, keepdims=True).astype(np.float64)]
            ))  # fmt: skip
            model_kinds = [FLOAT, FLOAT, FLOAT, EMPTY] if order == 2 else [FLOAT, EMPTY, EMPTY, FLOAT]
            kinds.append(np.array(
                [INT, *model_kinds, FLOAT, FLOAT, INT, FLOAT, *[FLOAT] * len(METRICS), *[INT] * len(METRICS),
                 INT if judged else EMPTY, INT]
            ))  # fmt: skip
            prefixes.append(label)
        self._file.write(format_rows(prefixes, tables, kinds).decode())
