"""How gains are found and judged: specs, step metrics, the batched evaluator, the tuner, sweeps, gain files and the `tune` CLI.

The public Python API is :mod:`tuner.api` (``import tuner.api as qt``; docs/api.md). The names below are imported
lazily, so that ``tune --help`` does not pay for numba.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import sys
import time
from importlib import import_module
from pathlib import Path
from typing import Any

__all__ = ["StepMetrics", "evaluate", "load_gain_file", "load_spec", "step_metrics", "step_metrics_batch"]

_WHERE = {
    "StepMetrics": "tuner.judge.metrics",
    "step_metrics": "tuner.judge.metrics",
    "step_metrics_batch": "tuner.judge.metrics",
    "evaluate": "tuner.judge.evaluator",
    "load_spec": "tuner.judge.spec",
    "load_gain_file": "tuner.gainfile",
}

_UNUSED_CACHE_S = 7 * 24 * 3600.0
_COLD = False  # set when this process found quadtune's numba cache empty (its kernels compile on first use)


def cold_cache() -> bool:
    """Whether this process's kernels compile on first use (quadtune's numba cache was empty when it started)."""
    return _COLD


def _key_numba_cache_by_source() -> None:
    """Point numba's on-disk cache at a directory named by a hash of quadtune's sources.

    numba invalidates a cached kernel only when the file that defines it changes, not when a
    function it compiles in changes (the evaluator inlines :func:`runtime.laws.servo_step` and
    :func:`tuner.judge.metrics.metrics_into`), so an edited law or metric could run stale machine code.
    A user's own ``NUMBA_CACHE_DIR`` wins. Caches of other sources are removed once unused for a
    week, not at once: two checkouts side by side (a work tree and its CI clone) keep their own.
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
            with contextlib.suppress(OSError):
                if old != cache and time.time() - old.stat().st_mtime > _UNUSED_CACHE_S:
                    shutil.rmtree(old, ignore_errors=True)
    global _COLD
    with contextlib.suppress(OSError):  # numba itself reports a cache it cannot write
        _COLD = not cache.is_dir() or not any(cache.iterdir())
        cache.mkdir(parents=True, exist_ok=True)
        os.utime(cache)  # marks it used
    os.environ["NUMBA_CACHE_DIR"] = str(cache)
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = str(cache)


_key_numba_cache_by_source()


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'tuner' has no attribute {name!r}")
