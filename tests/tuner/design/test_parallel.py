"""A design job on two worker processes writes the same gain files as on one (tuner.design.parallel)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import PIDGains
from tuner.design.parallel import cpus, inline, serial_reason, workers
from tuner.judge.evaluator import evaluate, scenario_batch

ROOT = Path(__file__).resolve().parents[3]

JOB = """
import sys
from pathlib import Path
from plant.rig import load_rig
from tuner.design.job import run_design_job
from tuner.design.parallel import serial_reason
from tuner.judge.spec import load_spec
out, front = Path(sys.argv[1]), int(sys.argv[2]) or None
plan = [("pitch", "lqr"), ("roll", "lqr"), ("yaw", "pi")]
assert serial_reason() is None, serial_reason()  # a fresh process: the first job may fork
# two workers first: a fork is safe only before this process has run numba's threads (the serial job does)
for jobs in (2, 1):
    run_design_job(load_rig("paper"), load_spec(None), plan, out / str(jobs), nominal_only=True, front=front,
                   effort=0.05, jobs=jobs)
"""


def _content(path: Path) -> Any:
    """A gain file without what differs from run to run: timings, the creation time and the digest over them."""

    def strip(o: Any) -> Any:
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if k not in ("wall_time", "seconds", "created", "digest")}
        return [strip(v) for v in o] if isinstance(o, list) else o

    return strip(json.loads(path.read_text()))


@pytest.mark.skipif(cpus() < 2, reason="one CPU: the job runs on one process")
@pytest.mark.parametrize("front", [0, 3])
def test_two_workers_write_what_one_writes(tmp_path: Path, front: int) -> None:
    subprocess.run([sys.executable, "-c", JOB, str(tmp_path), str(front)], cwd=ROOT, check=True, capture_output=True)
    one, two = tmp_path / "1", tmp_path / "2"
    names = sorted(p.relative_to(one) for p in one.rglob("*.json"))
    assert names == sorted(p.relative_to(two) for p in two.rglob("*.json"))
    assert len(names) == (3 if not front else 3 + sum(1 for _ in (one / "front").rglob("*.json")))
    for name in names:
        assert _content(one / name) == _content(two / name), name
    assert (one / "recommended.txt").read_text() == (two / "recommended.txt").read_text()
    for png in ("pitch.png", "roll.png", "yaw.png"):
        assert (two / png).stat().st_size > 10_000  # drawn on a worker, written by the job


def test_one_worker_where_a_fork_is_unsafe() -> None:
    # once this process has run numba's threads (GNU OpenMP does not survive a fork), never more than one worker
    rig = load_rig("paper")
    batch = scenario_batch(scenarios(rig, "yaw"), rig.sample_time)
    evaluate([PIDGains(10.0, 50.0, 0.0).servo(50.0)] * 4096, batch, 0.5, 5.0, 0.05)  # large enough for the threads
    assert serial_reason() is not None
    assert workers(2, 4) == 1
    assert workers(None, 1) == 1


def test_inline_submit_hands_back_the_exception() -> None:
    def fails() -> None:
        raise ValueError("no")

    with pytest.raises(ValueError, match="no"):
        inline(fails).result()
    assert inline(pow, 2, 10).result() == 1024
