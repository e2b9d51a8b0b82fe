"""A process that starts with an empty kernel cache knows it (and `tune` says so on stderr while the kernels compile)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def _cold(home: Path) -> bool:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(home)
    out = subprocess.run([sys.executable, "-c", "import tuner; print(tuner.cold_cache())"], env=env, capture_output=True,
                         text=True, check=True)  # fmt: skip
    return out.stdout.strip() == "True"


def test_an_empty_cache_is_cold_and_a_filled_one_is_not(tmp_path: Path) -> None:
    assert _cold(tmp_path)
    (cache,) = (tmp_path / "quadtune").glob("numba-*")  # the directory named by the sources' hash, made by the first
    (cache / "kernel.nbi").write_bytes(b"")
    assert not _cold(tmp_path)
