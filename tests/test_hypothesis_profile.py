"""The hypothesis profile: derandomised with a fixed budget under CI, exploring locally (tests/conftest.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
_SHOW = "import conftest; from hypothesis import settings; s = settings.default; print(s.derandomize, s.max_examples, s.deadline)"


def _profile(ci: str | None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(TESTS)  # as pytest's pythonpath; run from the repository, where tuner/ is the package
    if ci is not None:
        env["CI"] = ci
    done = subprocess.run([sys.executable, "-c", _SHOW], cwd=TESTS.parent, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_ci_draws_the_same_examples_every_run_with_no_deadline() -> None:
    assert _profile("1") == ["True", "100", "None"]


def test_local_runs_keep_exploring() -> None:
    derandomize, _, deadline = _profile(None)
    assert derandomize == "False" and deadline == "None"


def test_ci_script_selects_the_ci_profile() -> None:
    script = (TESTS.parent / ".ci" / "run").read_text()
    assert script.index("export CI=1") < script.index("make test")
