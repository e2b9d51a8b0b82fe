"""Real-time runs that hold on a loaded machine (issue 20): the virtual rig in a process of its own, and bounded retries.

Two things stood between a real-time test and its verdict on two cores busy with six other processes:

- an in-process virtual rig is a thread of the test's own process, so the loop and the rig took turns at one GIL
  and the deploy's own work (judging gain files, ``gc.collect``) starved the rig for seconds. :func:`virtual_rig`
  runs ``tune virtual-rig`` as its own process, at the ordinary priority (``--no-realtime``), over a real pty, as a
  user runs it; only the OS scheduler stands between the rig and the loop, as between a rig's board and its PC.
  What the rig did (its longest hold-up, peak yaw rate, tilt while armed, final state) comes back from its
  ``--report``: the rig's own state, not the PC's log.
- a run the machine held up beyond the limits the test relaxed measured the machine, not the code under test.
  :func:`until_scheduled` runs it again, at most :data:`ATTEMPTS` times in all, until one attempt was scheduled;
  the verdict is then that attempt's. Every attempt, kept or not, is counted and named in the session's summary
  (:func:`summary_lines`); if none of them was scheduled the test fails, saying so: a skip would show nothing.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pytest

ROOT = Path(__file__).resolve().parents[1]
ATTEMPTS = 3
"""At most this many runs of a real-time test, until one was scheduled."""

T = TypeVar("T")


class HeldUp(Exception):
    """The machine held the rig or the loop up beyond what the test's limits allow: this attempt says nothing."""


@dataclass
class RigProcess:
    """A running ``tune virtual-rig``: the pty to open, and after it stopped, its ``--report``."""

    path: str
    proc: subprocess.Popen[str]
    report_path: Path
    report: dict[str, Any] = field(default_factory=dict)

    def stop(self) -> dict[str, Any]:
        """Ctrl-C (the rig closes its pty and exits 130, or 0 if it ended by itself), then read its report."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        code = self.proc.wait(timeout=60)
        stderr = self.proc.stderr.read() if self.proc.stderr else ""
        assert code in (0, 130), stderr
        self.report = json.loads(self.report_path.read_text())
        return self.report

    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` [s] for the rig to end by itself (after an injected disconnect)."""
        with suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=timeout)


@contextmanager
def virtual_rig(tmp_path: Path, *options: str, rig: str | Path = "paper") -> Iterator[RigProcess]:
    """``tune virtual-rig --rig RIG OPTIONS --no-realtime --report ...`` for the block; stopped (and reported) after it."""
    report = tmp_path / f"virtual-rig-{len(list(tmp_path.glob('virtual-rig-*.json')))}.json"
    report.touch()
    cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--rig", str(rig), "--no-realtime", "--report", str(report), *options]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={"PYTHONPATH": str(ROOT)})
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    if not path.startswith("/dev/"):
        proc.kill()
        raise AssertionError(proc.stderr.read() if proc.stderr else "tune virtual-rig printed no port")
    handle = RigProcess(path, proc, report)
    try:
        yield handle
    finally:
        handle.stop()


ATTEMPTED: list[tuple[str, int, list[str]]] = []
"""Per test that needed more than one attempt: its id and why each discarded attempt was discarded."""


def until_scheduled(request: pytest.FixtureRequest, attempt: Callable[[int], T]) -> T:
    """``attempt(n)`` for n = 1, 2, ... until it does not raise :class:`HeldUp`, at most :data:`ATTEMPTS` times.

    Returns the first scheduled attempt's result, whose verdict the test then asserts; fails the test if the
    machine held every attempt up.
    """
    reasons: list[str] = []
    for n in range(1, ATTEMPTS + 1):
        try:
            result = attempt(n)
        except HeldUp as why:
            reasons.append(str(why))
            continue
        if reasons:
            ATTEMPTED.append((request.node.nodeid, n, reasons))
        return result
    ATTEMPTED.append((request.node.nodeid, ATTEMPTS, reasons))
    pytest.fail(f"the machine held every one of {ATTEMPTS} attempts up, so nothing was judged: {'; '.join(reasons)}")


def summary_lines() -> list[str]:
    """The session's real-time retries, one line per test that needed more than one attempt."""
    return [f"{nodeid}: {n} attempts; discarded: {'; '.join(reasons)}" for nodeid, n, reasons in ATTEMPTED]
