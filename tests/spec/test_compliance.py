"""Spec compliance: every gain file that says it passes is re-checked, independently, on every scenario.

The re-check does not use quadtune's evaluator or metrics: each scenario's sampled loop is built
with python-control alone (:mod:`tuner.reference`: ``control.c2d``, the law's linear recursion as
discrete transfer functions, ``control.interconnect``), simulated with ``control.forced_response``,
and scored with ``control.step_info`` against the reference. A file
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
from plant.uncertainty import scenarios
from tuner.gainfile import load_gain_file
from tuner.reference import step_response
from tuner.spec import Requirements, spec_from_text

pytestmark = pytest.mark.spec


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
        gains = load_gain_file(path).servo()
        ts = doc["sample_time"]
        for sc in cases:
            t, y, u = step_response(gains, sc, ts, req.step, req.horizon)
            info = ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
            where = f"{path.name} on {sc.label}"
            assert info["RiseTime"] < req.rise_time + ts, where
            assert info["SettlingTime"] < req.settling_time + ts, where
            assert info["Overshoot"] <= req.overshoot + 1e-6, where
            final = t[-1] - t <= 0.5  # steady state: the mean over the last half second
            assert abs(req.step - y[final].mean()) / abs(req.step) * 100 <= req.steady_state_error + 1e-6, where
            assert np.max(np.abs(u)) <= min(req.u_max, doc["u_max"]) + 1e-9, where
    assert claimed > 0, "no gain file claims to pass: nothing was re-checked"
