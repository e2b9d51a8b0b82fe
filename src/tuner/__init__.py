"""How gains are found and judged: specs, step metrics, the batched evaluator, the tuner, sweeps, gain files and the `tune` CLI.

The names below are imported lazily, so that ``tune --help`` does not pay for numba.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__all__ = ["StepMetrics", "evaluate", "load_gain_file", "load_spec", "step_metrics", "step_metrics_batch"]

_WHERE = {
    "StepMetrics": "tuner.metrics",
    "step_metrics": "tuner.metrics",
    "step_metrics_batch": "tuner.metrics",
    "evaluate": "tuner.evaluator",
    "load_spec": "tuner.spec",
    "load_gain_file": "tuner.gainfile",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")
