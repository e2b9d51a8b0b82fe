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
MAX_OVERRUN_SHARE = 0.01
"""Share of ticks that may overrun before a real-time run is taken to say nothing about the law: a run whose
100 Hz schedule the machine could not hold (a shared 2-core VM under load: hundreds of overruns, ticks of 60 ms)
measures the machine, not the controller."""


def real_time_priority() -> None:
    """``preexec_fn`` of the real-time processes (the HIL program, `tune deploy`): a raised scheduling priority where
    permitted (root, as in CI), as a rig's PC would run its loop, so that other work on a shared machine yields to them."""
    with contextlib.suppress(PermissionError):
        os.nice(-10)


def overloaded(summary: str) -> str | None:
    """Why a `tune deploy` run over the pty cannot be judged for agreement (its summary's overrun count), or None."""
    match = re.search(r"(\d+) ticks in .*?(\d+) overruns", summary, re.S)
    if match is None:
        return None
    ticks, overruns = int(match.group(1)), int(match.group(2))
    if overruns <= MAX_OVERRUN_SHARE * ticks:
        return None
    return f"the machine did not hold the 100 Hz schedule ({overruns} overruns in {ticks} ticks): agreement not measurable"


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
