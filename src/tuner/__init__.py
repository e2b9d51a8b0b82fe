"""How gains are found and judged: specs, step metrics, the batched evaluator, the tuner, sweeps, gain files and the `tune` CLI.

The names below are imported lazily, so that ``tune --help`` does not pay for numba.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from importlib import import_module
from pathlib import Path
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


def _key_numba_cache_by_source() -> None:
    """Point numba's on-disk cache at a directory named by a hash of quadtune's sources.

    numba invalidates a cached kernel only when the file that defines it changes, not when a
    function it compiles in changes (the evaluator inlines :func:`runtime.laws.servo_step` and
    :func:`tuner.metrics.metrics_into`), so an edited law or metric could run stale machine code.
    A user's own ``NUMBA_CACHE_DIR`` wins.
    """
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    digest = hashlib.sha256()
    for package in (Path(__file__).parent, Path(__file__).parent.parent / "runtime"):
        for source in sorted(package.rglob("*.py")):
            digest.update(source.read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadtune"
    cache = root / f"numba-{digest.hexdigest()[:16]}"
    if root.is_dir():
        for old in root.glob("numba-*"):
            if old != cache:
                shutil.rmtree(old, ignore_errors=True)
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = str(cache)


_key_numba_cache_by_source()


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")
