"""`tune export` and tuner.api's loop objects: every format holds the same systems, and those systems are the law that runs.

The controller's StateSpace is checked against the runtime's own law (runtime.laws.ServoLaw) stepped on a
random measurement sequence, python-control simulating the exported matrices; the C header is compiled by
the system's cc with the firmware's flags and its values printed; the MAT file is read back by scipy.
"""

from __future__ import annotations

import json
import runpy
import shutil
import subprocess

import control
import numpy as np
import pytest
import scipy.io
import scipy.optimize

import tuner.api as qt
from runtime.laws import ServoLaw
from support import REPO, run_tune

EXAMPLES = REPO / "tuner" / "examples"
LQR_FF = EXAMPLES / "paper-lqr-ff-pitch.json"


@pytest.mark.parametrize("name", ["paper-lqr-ff-pitch.json", "paper-pid-roll.json", "paper-pi-yaw.json"])
def test_the_exported_controller_is_the_law_the_runtime_runs(name):
    gf = qt.load_gain_file(EXAMPLES / name)
    k = qt.controller(gf)
    rng = np.random.default_rng(23)
    n = 200
    r = np.full(n, 0.05)
    y = 0.05 * np.cumsum(rng.normal(0.0, 0.02, n))  # small: the law never clamps
    ydot = rng.normal(0.0, 0.05, n)
    law = ServoLaw(gf.servo(), gf.sample_time)
    runtime_u = np.array([law.step(y[i], ydot[i], r[i]).demand for i in range(n)])
    assert np.abs(runtime_u).max() < gf.u_max
    exported = control.forced_response(k, T=np.arange(n) * gf.sample_time, U=np.vstack((r, y, ydot))).outputs[0]
    np.testing.assert_allclose(exported, runtime_u, rtol=0, atol=1e-9)


def test_every_format_holds_the_same_systems(tmp_path):
    paths = {fmt: qt.export(LQR_FF, tmp_path / f"out.{fmt}", fmt) for fmt in ("control", "mat", "json")}
    built = runpy.run_path(str(paths["control"]))
    mat = scipy.io.loadmat(paths["mat"], squeeze_me=False)
    data = json.loads(paths["json"].read_text())
    assert data["schema"] == "quadtune.export/1"
    for name in ("controller", "closed_loop", "loop"):
        sys = built[name]
        assert sys.dt == pytest.approx(0.01)
        for m in "ABCD":
            np.testing.assert_array_equal(np.asarray(getattr(sys, m)), np.asarray(data[name][m]))
            np.testing.assert_array_equal(np.asarray(getattr(sys, m)), mat[name][m][0, 0])
    # the closed loop's poles are the loop at the input's closed under unit negative feedback
    np.testing.assert_allclose(
        np.sort_complex(control.poles(built["closed_loop"])), np.sort_complex(control.poles(control.feedback(built["loop"], 1))),
        atol=1e-9,
    )


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_c_header_compiles_with_the_firmwares_flags_and_holds_the_gains(tmp_path):
    header = qt.export(LQR_FF, tmp_path / "gains.h", "c")
    program = tmp_path / "probe.c"
    program.write_text(
        '#include <stdio.h>\n#include "gains.h"\n'
        "static const float a[QT_GAINS_PITCH_NC][QT_GAINS_PITCH_NC] = QT_GAINS_PITCH_A;\n"
        "static const float d[QT_GAINS_PITCH_NM] = QT_GAINS_PITCH_D;\n"
        'int main(void) { printf("%s %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g\\n", QT_GAINS_PITCH_CONTROLLER,\n'
        "  (double)QT_GAINS_PITCH_KR, (double)QT_GAINS_PITCH_KY, (double)QT_GAINS_PITCH_KI, (double)QT_GAINS_PITCH_KD,\n"
        "  (double)QT_GAINS_PITCH_SAMPLE_TIME, (double)QT_GAINS_PITCH_U_MAX, (double)a[0][0], (double)d[1]); return 0; }\n"
    )
    exe = tmp_path / "probe"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]  # the Makefile's FW_CFLAGS
    subprocess.run(["cc", *flags, "-I", str(header.parent), "-o", str(exe), str(program)], check=True)
    words = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    gf = qt.load_gain_file(LQR_FF)
    f32 = np.float32
    kff, (k0, k1), ki = gf.gains["kff"], gf.gains["K"], gf.gains["ki"]
    expected = [kff, k0, ki, k1, 0.01, 50.0, 1.0, -(k0 + ki * 0.01)]  # d[1] = -(ky + ki Ts)
    assert words[0] == "lqr-ff"
    assert [f32(w) for w in words[1:]] == [f32(v) for v in expected]  # %.9g round-trips a float exactly


def test_export_refuses_bad_input_and_a_file_in_the_way(tmp_path):
    bad = run_tune("export", str(LQR_FF), "--format", "xml", cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    assert "--format" in bad.stderr and "control, mat, json, c" in bad.stderr
    first = run_tune("export", str(LQR_FF), "--format", "c", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    mine = tmp_path / "paper-lqr-ff-pitch.h"
    mine.write_text("/* mine */\n")
    again = run_tune("export", str(LQR_FF), "--format", "c", cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr and again.stderr.count("\n") == 1
    assert mine.read_text() == "/* mine */\n"
    forced = run_tune("export", str(LQR_FF), "--format", "c", "--force", cwd=tmp_path)
    assert forced.returncode == 0 and "QT_GAINS_PITCH_KR" in mine.read_text()
    scenario = run_tune("export", str(LQR_FF), "--format", "json", "--scenario", "999", cwd=tmp_path)
    assert scenario.returncode == 2 and "--scenario" in scenario.stderr and scenario.stderr.count("\n") == 1



@pytest.mark.parametrize("name", ["pitch-2dof.json", "pitch-mpc.json"])
def test_the_loop_at_the_input_of_every_family_has_the_claimed_margins(name):
    """python-control's crossings of the exported loop, with the judge's definitions (tests/tuner/test_api_notebook.py),
    equal the claimed nominal margins of a 2-DOF and an MPC gain file of tune design (tests/data/).

    python-control 0.10.2 also reports, for the MPC's loop (a pole at z = 1, the disturbance estimate's integrator),
    phase crossovers where L is not on the real axis at all (w = 0, where |L| is infinite, and 6.1 and 9.4 rad/s, where
    L = -2.9 - 4.5j and -1.5 - 2.0j), and a gain crossover at 0.54 rad/s where |L| = 29: only those where L is real
    and negative, or |L| is 1, are crossings. And its frequency-response
    method places the MPC's gain crossover where |L| = 1.000008 (phase 3e-5 deg off): each crossing it reports is
    refined here on python-control's own L(z) by a root finder (brentq) to 1e-12 before the judge's definitions apply.
    """
    import math
    import warnings

    gf = qt.load_gain_file(REPO / "tests" / "data" / name)
    claimed = gf.extra["predicted"]["margins"]["nominal"]
    loop = qt.loop(gf)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control's note that it falls back to its frequency-response method
        _, pm, _, w180, wc, _ = control.stability_margins(loop, returnall=True)
    ts = gf.sample_time

    def at(w: float) -> complex:
        return complex(loop(np.exp(1j * w * ts)))

    def refined(f, w: float) -> float:
        return w if f(w) == 0 else scipy.optimize.brentq(f, w * (1 - 1e-3), min(w * (1 + 1e-3), math.pi / ts), xtol=1e-12)

    w180 = [refined(lambda w: at(w).imag, w) for w in w180 if w > 0 and abs(at(w).imag) <= 1e-3 * abs(at(w))]
    crossings = [at(w) for w in w180 if at(w).real < 0]
    wc = [refined(lambda w: abs(at(w)) - 1.0, w) for w in wc if abs(abs(at(w)) - 1.0) <= 1e-3]  # (0.54 rad/s: |L| = 29)
    pm = [np.remainder(np.degrees(np.angle(at(w))), 360.0) - 180.0 for w in wc]
    db = -20 * np.log10(np.abs(crossings))  # 20 log10 GM, GM = 1 / |L|
    upper = min((v for v in db if v > 0), default=math.inf)
    lower = min((-v for v in db if v < 0), default=math.inf)
    assert upper == pytest.approx(claimed["gain_margin_upper_db"], abs=1e-6)
    claimed_lower = claimed["gain_margin_lower_db"]
    assert lower == (math.inf if claimed_lower is None else pytest.approx(claimed_lower, abs=1e-6))
    assert min(pm) == pytest.approx(claimed["phase_margin_deg"], abs=1e-6)
    delay = min(np.radians(np.remainder(np.asarray(pm, dtype=float), 360.0)) / np.asarray(wc, dtype=float)) * 1e3
    assert delay == pytest.approx(claimed["delay_margin_ms"], rel=1e-6)
    with pytest.raises(qt.InputError if hasattr(qt, "InputError") else Exception, match="closed loop from r"):
        qt.closed_loop(gf)
