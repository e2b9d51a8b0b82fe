"""Issue 23: a robust-ff gain file's closed loop from r is exported (the law is linear in r without its clamp), and
python-control's step response of it, on the nominal scenario, equals the file's claims.

Outside the code: `tune export` run as a user runs it, the written Python file run with runpy, and
``control.step_info`` / ``control.forced_response`` on what it builds, against ``predicted.nominal``.
"""

from __future__ import annotations

import json
import runpy
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
GAIN_FILE = ROOT / "tests" / "data" / "pitch-robust-ff.json"


def test_the_exported_robust_ff_closed_loop_has_the_files_step_response(tmp_path: Path) -> None:
    run = subprocess.run([sys.executable, "-m", "tuner", "export", str(GAIN_FILE), "--format", "control"], cwd=tmp_path,
                         capture_output=True, text=True, env={"PYTHONPATH": str(ROOT)}, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    systems = runpy.run_path(str(tmp_path / "pitch-robust-ff-control.py"))
    loop = systems["closed_loop"]
    assert loop is not None and (loop.ninputs, loop.noutputs) == (1, 2)
    doc = json.loads(GAIN_FILE.read_text())
    claim, spec = doc["predicted"]["nominal"], doc["spec"]["axes"]["pitch"]
    ts = doc["sample_time"]
    t = np.arange(round(spec["horizon"] / ts) + 1) * ts
    info = control.step_info(loop[0, 0], T=t, SettlingTimeThreshold=spec["settling_band"])
    assert abs(info["RiseTime"] - claim["rise_time"]) < ts  # a sample either way (docs/api.md)
    assert abs(info["SettlingTime"] - claim["settling_time"]) < ts
    assert info["Overshoot"] == pytest.approx(claim["overshoot"], abs=1e-6)
    u = control.forced_response(loop, T=t, U=np.full(t.shape, spec["step"])).outputs[1]
    assert float(np.max(np.abs(u))) == pytest.approx(claim["peak_u"], abs=1e-6)
    assert float(np.max(np.abs(u))) <= doc["u_max"]  # the clamp never acts on this step: the linear loop is the law
    # linear in the step size: twice the step, twice the command
    u2 = control.forced_response(loop, T=t, U=np.full(t.shape, 2 * spec["step"])).outputs[1]
    assert np.allclose(u2, 2 * u, atol=1e-9)


def test_python_controls_margin_crossing_that_matches_is_the_real_negative_one(tmp_path: Path) -> None:
    """docs/api.md's caveat: stability_margins' default gm is a crossing where L is not real; returnall's real,
    negative crossing is the file's nominal upper gain margin."""
    import warnings

    run = subprocess.run([sys.executable, "-m", "tuner", "export", str(GAIN_FILE), "--format", "control"], cwd=tmp_path,
                         capture_output=True, text=True, env={"PYTHONPATH": str(ROOT)}, timeout=600, check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    loop = runpy.run_path(str(tmp_path / "pitch-robust-ff-control.py"))["loop"]
    claim = json.loads(GAIN_FILE.read_text())["predicted"]["margins"]["nominal"]["gain_margin_upper_db"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        default = control.stability_margins(loop)[0]
        gm, _, _, wpc, _, _ = control.stability_margins(loop, returnall=True)
    assert abs(20 * np.log10(default) - claim) > 1.0  # the default answer is not the file's
    crossings = []
    for g, w in zip(np.atleast_1d(gm), np.atleast_1d(wpc), strict=True):
        value = complex(loop(np.exp(1j * w * loop.dt)))
        if abs(value.imag) < 1e-3 * abs(value) and value.real < 0:
            crossings.append(20 * np.log10(g))
    assert len(crossings) == 1 and crossings[0] == pytest.approx(claim, abs=1e-2)  # unrefined: docs/api.md refines it
