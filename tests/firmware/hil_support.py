"""What the firmware tests share: paths, the paper's designs, and a running HIL program's log."""

from __future__ import annotations

import csv
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from support import PAPER_DESIGNS

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "firmware" / "build"
DESIGNS = PAPER_DESIGNS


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
