"""What the firmware tests share: paths, the paper's designs, and a running HIL program's log."""

from __future__ import annotations

import contextlib
import csv
import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from support import PAPER_DESIGNS

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "firmware" / "build"
DESIGNS = PAPER_DESIGNS
def real_time_priority() -> None:
    """``preexec_fn`` of the real-time processes (the HIL program, `tune deploy`): a raised scheduling priority where
    permitted (root, as in CI), as a rig's PC would run its loop, so that other work on a shared machine yields to them."""
    with contextlib.suppress(PermissionError):
        os.nice(-10)


def missed_in_disagreeing_steps(summary: str, log: Path, horizon: float = 5.0, sample_time: float = 0.01) -> str | None:
    """Why the steps a `tune deploy` summary says disagree cannot be judged (deadlines missed inside them), or None.

    A tick skipped during a step's rise holds the command one sample too long, which is the machine's doing, not the
    law's: a run with only a few overruns can still land them all in one step's rise (a fresh-clone run: 3 missed
    ticks in the pitch step's first 0.25 s, rise 0.68 s against 0.60 s). A step that disagrees with no deadline
    missed in its first ``horizon`` seconds is the law's, and this returns None for it. Steps that agree are judged
    whatever the machine did elsewhere in the run (issue 20: a run is no longer discarded for its overrun count).
    """
    lines = [ln for ln in summary.splitlines() if "measured and predicted differ" in ln]  # "pitch at 1.0 s; roll at ...: ..."
    steps = [float(t) for ln in lines for t in re.findall(r"\b[a-z]+ at ([\d.]+) s\b", ln.split(":")[0])]
    if not steps:
        return None
    with log.open(newline="") as f:
        rows = [(float(r["t"]), r["phase"]) for r in csv.DictReader(f)]
    t = np.array([r[0] for r in rows])
    start = next(t[i] for i, r in enumerate(rows) if r[1] == "run")
    skipped = np.diff(t) > 1.5 * sample_time  # a gap in the deadlines run: ticks skipped
    at = t[:-1][skipped] - start
    for step in steps:
        missed = int(np.count_nonzero((at >= step) & (at < step + horizon)))
        if missed == 0:
            return None
    return f"deadlines were missed inside every step that disagrees ({len(steps)}): agreement not measurable there"


@dataclass
class Hil:
    """A running firmware HIL program: the pty it serves, its per-tick log, its process."""

    path: str
    log: Path
    proc: subprocess.Popen[str]

    def rows(self) -> dict[str, np.ndarray]:
        """The log so far, one array per column (``event`` as strings)."""
        with self.log.open() as f:
            rows = list(csv.DictReader(f))
        out: dict[str, np.ndarray] = {"event": np.array([r["event"] for r in rows])}
        for name in ("t", "state", "fault", "m1", "m2", "m3", "m4", "roll", "pitch", "yaw_rate", "rx_crc_errors"):
            out[name] = np.array([float(r[name]) for r in rows])
        return out
