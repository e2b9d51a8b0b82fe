"""The wheel: `python -m build` gives one whose `pip install` in a clean venv runs `tune design` on the embedded rig.

Everything a user of the wheel needs must be inside it (the embedded rig and spec, the paper's examples,
the service's page): the design runs in a fresh virtual environment, from a directory outside the source
tree, on the package as installed. The dependencies come from the package registry through pip, with the
lock (constraints.txt) and pip's own cache. The yaw PI is the quickest family to design; the run compiles
the judge's kernels from cold (a new install path), so this takes minutes on a busy machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant.rig import load_rig
from support import REPO

pytestmark = pytest.mark.slow

TIMEOUT = 1800  # s, for each step on a loaded two-core machine


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, f"{' '.join(args)}: exit {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return done


def test_the_wheel_installs_in_a_clean_venv_and_runs_tune_design(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "NUMBA_CACHE_DIR")}
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(REPO)], tmp_path, env)
    (wheel,) = dist.glob("quadtune-*.whl")

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path, env)
    python = venv / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "--quiet", "-c", str(REPO / "constraints.txt"), str(wheel)], tmp_path, env)

    work = tmp_path / "work"  # outside the source tree: only the installed package can be imported
    work.mkdir()
    where = _run([str(python), "-c", "import tuner, plant; print(tuner.__file__); print(plant.__file__)"], work, env)
    assert all(str(venv) in line for line in where.stdout.split()), where.stdout

    design = _run([str(venv / "bin" / "tune"), "design", "--axis", "yaw", "--controller", "pi", "--out", "gains", "--jobs", "1"],
                  work, env)  # fmt: skip
    assert "yaw: recommended yaw-pi.json passes" in design.stdout
    gain_file = json.loads((work / "gains" / "yaw-pi.json").read_text())
    assert gain_file["predicted"]["pass"] is True
    paper = load_rig("paper")  # the source tree's embedded rig: the wheel carries the same file
    assert gain_file["rig"] == {"name": "paper", "sha256": paper.sha256, "source": "paper"}
    assert (work / "gains" / "recommended.txt").read_text() == "yaw-pi.json\n"
