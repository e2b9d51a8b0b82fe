"""Shared fixtures: one run of the default `tune design` job, reused by the design and spec-compliance tests."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the `tune` CLI does: small matrices, no BLAS threads

import subprocess
from pathlib import Path

import pytest

from support import run_tune


@pytest.fixture(scope="session")
def default_design(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """`tune design` with no options but --out, on the embedded paper rig: (output dir, completed process)."""
    out = tmp_path_factory.mktemp("design") / "gains"
    proc = run_tune("design", "--out", str(out))
    return out, proc
