"""Spec compliance: every gain file that says it passes is re-checked, independently, on every scenario.

The re-check does not use quadtune's evaluator or metrics: each scenario's sampled loop is built
from transfer functions with python-control (ZOH plant and gyro-rate channel by ``control.c2d``,
the law's linear recursion as discrete transfer functions, the delay as ``z^-d``), simulated with
``control.forced_response``, and scored with ``control.step_info`` against the reference. A file
that claims to pass must not saturate, so the unsaturated linear loop is exact for it. Times are
compared with one sample of slack, the resolution of ``step_info``.

Gain files checked: those the default ``tune design`` writes (the session fixture), plus any in
the directory named by ``QUADTUNE_GAINS``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import control as ct
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from tuner.spec import Requirements, spec_from_text

pytestmark = pytest.mark.spec


def _closed_loop_step(sc: Scenario, gains: dict[str, float], ts: float, req: Requirements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, y, u) of the unsaturated sampled loop, built with python-control alone."""
    num, den = list(sc.plant.num), list(sc.plant.den)
    act = ([sc.actuator.gain], [sc.actuator.tau, 1.0])
    y_num = np.polymul(num, act[0])
    rate_num = np.polymul(y_num, [1.0, 0.0]) if sc.plant.order == 2 else [0.0]
    den_all = np.polymul(den, act[1])
    # gyro channel: ydot = s G(s) u, proper because the angle axes have relative degree >= 2
    g_y = ct.c2d(ct.ss(ct.tf(list(y_num), list(den_all))), ts, "zoh")
    g_rate = ct.c2d(ct.ss(ct.tf(list(rate_num), list(den_all))), ts, "zoh")
    sensors = [
        ct.ss(g_y.A, g_y.B, g_y.C, g_y.D, ts, inputs="ua", outputs="y"),
        ct.ss(g_rate.A, g_rate.B, g_rate.C, g_rate.D, ts, inputs="ua", outputs="yd"),
    ]
    delay = ct.ss(ct.tf([1.0], [1.0] + [0.0] * sc.delay, ts), inputs="u", outputs="ua")
    kr, ky, ki, kd, tf = gains["kr"], gains["ky"], gains["ki"], gains["kd"], gains["tf"]
    a = tf / (tf + ts)
    # I_k = I_{k-1} + ki Ts (r_k - y_k);  D_k = a D_{k-1} - (1 - a) kd ydot_k;  u = kr r - ky y + I + D
    integ_num, integ_den = [ki * ts, 0.0], [1.0, -1.0]
    parts = [
        ct.ss(ct.tf(np.polyadd(np.polymul([kr], integ_den), integ_num), integ_den, ts), inputs="r", outputs="ur"),
        ct.ss(ct.tf(np.polyadd(np.polymul([-ky], integ_den), [-ki * ts, 0.0]), integ_den, ts), inputs="y", outputs="uy"),
        ct.ss(ct.tf([-(1 - a) * kd, 0.0], [1.0, -a], ts), inputs="yd", outputs="ud"),
        ct.summing_junction(inputs=["ur", "uy", "ud"], output="u", dt=ts),
    ]
    loop = ct.interconnect([*sensors, delay, *parts], inplist="r", outlist=["y", "u"])
    n = int(round(req.horizon / ts)) + 1
    t = np.arange(n) * ts
    out = ct.forced_response(loop, t, np.full(n, req.step)).outputs
    return t, np.asarray(out[0]), np.asarray(out[1])


def _canonical(doc: dict) -> dict[str, float]:
    g = doc["gains"]
    if doc["controller"] in ("pid", "pi"):
        return {"kr": g["kp"], "ky": g["kp"], "ki": g["ki"], "kd": g.get("kd", 0.0), "tf": g.get("tf", 0.0)}
    k = g["K"]
    return {"kr": g.get("kff", 0.0), "ky": k[0], "ki": g["ki"], "kd": k[1] if len(k) > 1 else 0.0, "tf": 0.0}


def _gain_files(default_design: tuple[Path, object]) -> list[Path]:
    out, _ = default_design
    files = sorted(out.glob("*.json"))
    extra = os.environ.get("QUADTUNE_GAINS")
    if extra:
        files += sorted(Path(extra).glob("*.json"))
    return files


def _spec_of(doc: dict) -> tuple[Requirements, object]:
    """The requirements and robustness recorded in the gain file, rebuilt through the spec parser."""
    spec = doc["spec"]
    lines = []
    for axis, req in spec["axes"].items():
        lines.append(f"[{axis}]")
        lines += [f"{k} = {json.dumps(v) if v is not None and v != float('inf') else 'inf'}" for k, v in req.items()]
    lines.append("[robustness]")
    for k, v in spec["robustness"].items():
        lines.append(f"{k} = {json.dumps(v)}")
    parsed = spec_from_text("\n".join(lines), "gain file spec")
    return parsed.requirements(doc["axis"]), parsed.robustness


def test_every_passing_gain_file_meets_the_spec_on_every_scenario(default_design: tuple[Path, object]) -> None:
    files = _gain_files(default_design)
    assert files, "tune design wrote no gain files"
    claimed = 0
    for path in files:
        doc = json.loads(path.read_text())
        if doc.get("predicted", {}).get("pass") is not True:
            continue
        claimed += 1
        rig = load_rig(doc["rig"]["source"])
        assert rig.sha256 == doc["rig"]["sha256"], f"{path.name}: rig changed since the design"
        req, robustness = _spec_of(doc)
        cases = scenarios(rig, doc["axis"], robustness)
        assert len(cases) == doc["predicted"]["scenarios"]
        gains = _canonical(doc)
        ts = doc["sample_time"]
        for sc in cases:
            t, y, u = _closed_loop_step(sc, gains, ts, req)
            info = ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
            where = f"{path.name} on {sc.label}"
            assert info["RiseTime"] < req.rise_time + ts, where
            assert info["SettlingTime"] < req.settling_time + ts, where
            assert info["Overshoot"] <= req.overshoot + 1e-6, where
            assert abs(req.step - y[-1]) / abs(req.step) * 100 <= req.steady_state_error + 1e-6, where
            assert np.max(np.abs(u)) <= min(req.u_max, doc["u_max"]) + 1e-9, where
    assert claimed > 0, "no gain file claims to pass: nothing was re-checked"
