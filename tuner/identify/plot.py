"""Measured against predicted output of an identified model, as the paper's Figs. 6, 8 and 10 show."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from tuner.identify.identification import Comparison, Identification, model_text

__all__ = ["plot_identification", "written_for"]

_WRITER = "quadtune identify"
"""The PNG ``Software`` text of a fit plot; with its ``Source`` (axis and log) it marks a PNG tune may replace."""


def plot_identification(ident: Identification, path: Path) -> Path:
    """One PNG: a column per record (estimation, then validation), output above, actuator output below.

    The measured output is dashed and the model's prediction solid, as in Fig. 8; the title of each
    column gives the fit as MATLAB's ``compare`` defines it. Angles in deg, the yaw rate in deg/s.
    """
    records: list[tuple[str, Comparison]] = [("estimation", ident.estimation)]
    if ident.validation is not None:
        records.append(("cross-validation", ident.validation))
    unit = "deg/s" if ident.axis == "yaw" else "deg"
    drive = ("torque", "N m") if ident.axis == "yaw" else ("thrust F", "N")
    fig, axes = plt.subplots(2, len(records), figsize=(6.4 * len(records), 5.6), squeeze=False,
                             gridspec_kw={"height_ratios": (3, 1)})  # fmt: skip
    for col, (kind, c) in enumerate(records):
        t = c.record.t - c.record.t[0]
        top, bottom = axes[0, col], axes[1, col]
        top.plot(t, np.degrees(c.predicted), color="tab:blue", lw=1.8, alpha=0.7, label="identified model")
        top.plot(t, np.degrees(c.record.output), color="k", ls="--", lw=0.8, label=f"measured ({c.record.output_column})")
        top.set_title(f"{ident.axis} {kind}: {Path(c.record.source).name}, fit {c.fit:.1f} %", fontsize=10)
        top.set_ylabel(f"{ident.axis} [{unit}]")
        top.legend(loc="upper right", fontsize=8)
        top.grid(alpha=0.3)
        bottom.step(t, c.actuator, where="post", color="tab:green", lw=0.9)
        bottom.set_ylabel(f"{drive[0]} [{drive[1]}]")
        bottom.set_xlabel("time [s]")
        bottom.grid(alpha=0.3)
        bottom.sharex(top)
    fig.suptitle(f"identified {model_text(ident.axis, ident.model)}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": _WRITER, "Source": _source(ident.axis, ident.estimation.record.source)})
    plt.close(fig)
    return path


def written_for(path: Path, log: str | Path, axis: str) -> bool:
    """True if ``path`` is the fit plot `tune identify` wrote for ``axis`` of the log ``log`` (the same file, resolved).

    Such a PNG is the command's own output for this log, not something a user wrote, so a second
    run on the same log (say, with ``--write``) replaces it without ``--force``; any other file at
    that path, a PNG of another log included, still needs ``--force``.
    """
    text = _png_text(path)
    return text.get("Software") == _WRITER and text.get("Source") == _source(axis, log)


def _source(axis: str, log: str | Path) -> str:
    # JSON escapes keep the text Latin-1, so it is a plain tEXt chunk whatever the path holds
    return json.dumps({"axis": axis, "log": str(Path(log).resolve())})


def _png_text(path: Path) -> dict[str, str]:
    """The tEXt chunks before the image data of a PNG; ``{}`` for anything that is not one (or cannot be read)."""
    try:
        with path.open("rb") as f:
            if f.read(8) != b"\x89PNG\r\n\x1a\n":
                return {}
            out: dict[str, str] = {}
            while True:
                head = f.read(8)
                if len(head) < 8:
                    return out
                size, kind = struct.unpack(">I4s", head)
                if kind == b"IDAT" or size > 1 << 20:  # matplotlib writes its text before the image
                    return out
                data = f.read(size + 4)[:size]  # the chunk and its CRC
                if kind == b"tEXt" and b"\0" in data:
                    key, value = data.split(b"\0", 1)
                    out[key.decode("latin-1")] = value.decode("latin-1")
    except OSError:
        return {}
