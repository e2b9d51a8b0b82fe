"""Helpers shared by the test modules (importable as ``support``: pytest's pythonpath holds tests/)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_RIGS = REPO / "examples" / "rigs"


def run_tune(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run the `tune` CLI as a user would, in a subprocess."""
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, timeout=600)
