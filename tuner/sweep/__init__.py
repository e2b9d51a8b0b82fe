"""Robustness sweeps (`tune sweep`): Monte Carlo over plant, actuator, delay, step and IMU noise, with yield and margins.

The pieces, in the order a sweep uses them: :mod:`~tuner.sweep.sampling` draws scenarios
reproducibly, :mod:`~tuner.sweep.zoh` discretises them in bulk, :mod:`~tuner.sweep.simulate` scores
a chunk (linear through :func:`tuner.judge.evaluator.evaluate`, :mod:`~tuner.sweep.noise` with IMU noise,
:mod:`~tuner.sweep.nonlinear` on the 3-DoF simulator), :mod:`~tuner.sweep.engine` runs chunks in
this process, in local processes or on dask, :mod:`~tuner.sweep.report` tallies yield, quantiles and
worst cases in constant memory, :mod:`~tuner.sweep.margin` bisects the robustness margin,
:mod:`~tuner.sweep.samples` and :mod:`~tuner.sweep.plots` write the CSV and the PNGs, and
:func:`~tuner.sweep.run.run_sweep` is the one call the CLI makes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from tuner.sweep.run import SweepOptions, SweepResult, run_sweep

__all__ = ["SweepOptions", "SweepResult", "run_sweep"]


def __getattr__(name: str) -> Any:
    """``tuner.sweep.run_sweep`` etc. on first use: `tune design` imports :mod:`tuner.sweep.noise` and
    :mod:`tuner.sweep.zoh` only, and should not pay for the sweep's engine, report and plots (0.1-0.3 s)."""
    if name in __all__:
        from tuner.sweep import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
