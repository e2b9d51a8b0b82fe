"""Issue 23's acceptance: a notebook that uses only the documented API (docs/api.md) designs, evaluates and exports a
design to python-control, and python-control's own step_info and stability_margins of the exported loop equal the
gain file's claims.

Tolerances, and why:

- rise and settling time: one sample (Ts). quadtune interpolates each crossing linearly between samples
  (docs/reference.md, "Metrics"); ``control.step_info`` takes the first sample at or past it. Each of the
  rise time's two crossings, and the settling instant, moves by less than a sample.
- overshoot and peak |u|: 1e-6 (of a percent, of a PWM): both are maxima over the same samples, the
  closed loop's step response by python-control (its own simulation of the exported matrices) against the
  judge's compiled kernel.
- margins: the judge's definitions applied to python-control's crossings (``returnall=True``): upper gain
  margin the smallest ``20 log10 GM > 0``, lower the smallest ``-20 log10 GM > 0``, phase margin the smallest,
  delay margin ``min PM_i / w_i`` with PM_i in [0, 360); python-control's own ``gm`` (the GM nearest 1) is the
  judge's ``min(upper, lower)``. Both locate the crossings to far better than 1e-6 (the judge by regula falsi
  to 1e-12 in log frequency; python-control by its frequency-response fallback's optimiser), so 1e-6 dB,
  1e-6 deg, 1e-6 ms relative. The disk margin: ``control.disk_margins`` is a minimum over the grid it is given,
  so at least the judge's refined one; on a dense grid (20,001 points to Nyquist) and then a second one of 2,001
  points between the neighbours of its smallest point (a smooth minimum, so the grid's error is second order in a
  spacing of 6e-7 in relative frequency), within 1e-6 of it.
"""

from __future__ import annotations

import math
import runpy
import warnings

import control
import numpy as np
import pytest

import tuner.api as qt

pytestmark = pytest.mark.slow


def test_a_notebook_designs_evaluates_and_exports_to_python_control(tmp_path):
    # --- the notebook: design, save, load, evaluate afresh, export (nothing but tuner.api)
    design = qt.design("pitch", "pid", seed=0)
    path = qt.save_gain_file(design, tmp_path / "pitch-pid.json")
    gain_file = qt.load_gain_file(path)
    assessment = qt.evaluate(gain_file)
    exported = qt.export(gain_file, tmp_path / "pitch-pid-control.py", "control")
    systems = runpy.run_path(str(exported))
    closed_loop, loop = systems["closed_loop"], systems["loop"]

    claim = gain_file.extra["predicted"]
    assert claim["pass"] is True and assessment.passed is True  # judged afresh, it stands
    req = qt.load_spec().requirements("pitch")
    ts = gain_file.sample_time
    nominal = claim["nominal"]
    assert nominal["peak_u"] < gain_file.u_max  # the nominal step never clamps: the linear loop is the one that ran

    # --- the step: python-control simulates the exported closed loop
    t = np.arange(round(req.horizon / ts) + 1) * ts  # H / Ts + 1 samples from the step
    y_info = control.step_info(closed_loop[0, 0], T=t, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
    u_info = control.step_info(closed_loop[1, 0], T=t)
    assert abs(y_info["RiseTime"] - nominal["rise_time"]) < ts
    assert abs(y_info["SettlingTime"] - nominal["settling_time"]) < ts
    assert y_info["Overshoot"] == pytest.approx(nominal["overshoot"], abs=1e-6)
    assert req.step * u_info["Peak"] == pytest.approx(nominal["peak_u"], abs=1e-6)

    # --- the margins: python-control's crossings of the exported loop at the actuator input
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its note that it falls back to the frequency-response method
        gm_all, pm_all, _, _, wc_all, _ = control.stability_margins(loop, returnall=True)
        gm, pm, *_ = control.stability_margins(loop)
    db = 20 * np.log10(np.asarray(gm_all, dtype=float))
    upper = min((v for v in db if v > 0), default=math.inf)
    lower = min((-v for v in db if v < 0), default=math.inf)
    pm_all = np.asarray(pm_all, dtype=float)
    delay = min(np.radians(np.remainder(pm_all, 360.0)) / np.asarray(wc_all, dtype=float)) * 1e3
    claimed = claim["margins"]["nominal"]
    _equal(upper, claimed["gain_margin_upper_db"], 1e-6)
    _equal(lower, claimed["gain_margin_lower_db"], 1e-6)
    either = min(_inf(claimed["gain_margin_upper_db"]), _inf(claimed["gain_margin_lower_db"]))
    assert abs(20 * np.log10(gm)) == pytest.approx(either, abs=1e-6)  # python-control's gm: the GM nearest 1
    assert min(pm_all) == pytest.approx(claimed["phase_margin_deg"], abs=1e-6)
    assert pm == pytest.approx(claimed["phase_margin_deg"], abs=1e-6)
    assert delay == pytest.approx(claimed["delay_margin_ms"], rel=1e-6)
    grid = np.geomspace(1e-3, math.pi / ts, 20_001)
    coarse, _, _ = control.disk_margins(loop, grid, skew=0.0, returnall=True)
    k = int(np.argmin(coarse))
    fine = np.geomspace(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)], 2_001)
    disk, _, _ = control.disk_margins(loop, fine, skew=0.0)
    assert claimed["disk_margin"] <= min(disk, float(np.min(coarse))) + 1e-9
    assert min(disk, float(np.min(coarse))) == pytest.approx(claimed["disk_margin"], abs=1e-6)


def _inf(v: float | None) -> float:
    """A gain file's null: no crossing of that kind (docs/reference.md, "Infinity")."""
    return math.inf if v is None else float(v)


def _equal(found: float, claimed: float | None, tol: float) -> None:
    if claimed is None or math.isinf(found):
        assert claimed is None and math.isinf(found)
    else:
        assert found == pytest.approx(claimed, abs=tol)
