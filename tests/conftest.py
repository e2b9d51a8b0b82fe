"""Shared fixtures: one run of the default `tune design` job, reused by the design and spec-compliance tests."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the `tune` CLI does: small matrices, no BLAS threads

import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_RIGS = REPO / "examples" / "rigs"


def run_tune(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run the `tune` CLI as a user would, in a subprocess."""
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="session")
def default_design(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """`tune design` with no options but --out, on the embedded paper rig: (output dir, completed process)."""
    out = tmp_path_factory.mktemp("design") / "gains"
    proc = run_tune("design", "--out", str(out))
    return out, proc
