"""Measured against predicted output of an identified model, as the paper's Figs. 6, 8 and 10 show."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from tuner.identify.identification import Comparison, Identification, model_text

__all__ = ["plot_identification"]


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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
