"""Helpers shared by the test modules (importable as ``support``: pytest's pythonpath holds tests/)."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from plant.rig import Rig, load_rig
from plant.uncertainty import Robustness, Scenario, scenarios
from runtime.laws import Law
from runtime.mpc import JUDGE_SETTINGS, MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.gainfile import load_gain_file
from tuner.judge.reference import step_response
from tuner.judge.spec import Requirements, spec_from_text

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_RIGS = REPO / "examples" / "rigs"


@contextlib.contextmanager
def exclusive(lock: Path) -> Iterator[None]:
    """Hold an exclusive lock on the file ``lock`` (created if absent): one pytest-xdist worker at a time."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with lock.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def run_tune(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run the `tune` CLI as a user would, in a subprocess."""
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


ROBUSTNESS_KEYS = (
    "gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin",
    "disturbance_torque", "disturbance_peak_deg", "disturbance_recovery", "disturbance_band_deg",
)  # fmt: skip
"""The spec's robustness requirements (issue 11)."""


def step_only_spec(directory: Path) -> Path:
    """The paper's spec without its robustness requirements (issue 11), written into ``directory``.

    For tests of a family's machinery (its search, its gain file, evaluate, deploy, sweep) that compare against
    figures found on the step's requirements alone. The searches see the margin floors (tuner.design.margin_goal)
    and every family's design meets them on the paper rig (tests/tuner/design/test_margin_goal.py and the default
    job's test); with them the fast families are slower (docs/decisions.md, issue 11: margin-aware search).
    """
    text = (REPO / "tuner" / "specs" / "paper.toml").read_text()
    # each set to its "no requirement" value (a floor of 0, a limit of inf), not left out: a spec file's missing
    # fields are the paper spec's (issue 23)
    off = {k: "inf" if k in ("disturbance_peak_deg", "disturbance_recovery") else "0.0" for k in ROBUSTNESS_KEYS}
    kept = [f"{key} = {off[key]}" if (key := ln.split("=")[0].strip()) in off else ln for ln in text.splitlines()]
    path = directory / "step-only.toml"
    path.write_text("\n".join(kept) + "\n")
    return path


def designed_step_only(directory: Path, axis: str, controller: str) -> Path:
    """`tune design --axis AXIS --controller C` on the step's spec (:func:`step_only_spec`) into ``directory``/gains.

    Returns the gains folder; the design must exit 0 (its output is the assertion's message otherwise).
    """
    out = directory / "gains"
    spec = step_only_spec(directory)
    proc = run_tune("design", "--axis", axis, "--controller", controller, "--out", str(out), "--spec", str(spec))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def assert_refused(doc: dict[str, Any], edit: Any, says: str, directory: Path) -> None:
    """A gain file ``doc`` whose ``gains`` block ``edit`` spoils: `tune evaluate` says so in one line naming the file
    and ``says``, exit 2."""
    edit(doc["gains"])
    bad = directory / "bad.json"
    bad.write_text(json.dumps(doc))
    proc = run_tune("evaluate", str(bad))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.json" in lines[0] and says in lines[0], proc.stderr


SMALL_SET = """
[robustness]
models = ["identified"]
gain = 0.2
damping = 0.2
stiffness = 0.2
pole = 0.2
actuator_tau = [0.1]
delay = [1]
nominal = true
"""
"""A spec's ``[robustness]`` table of a small set (the identified model's vertices, one tau, one delay): quick fronts."""


def assert_names_file_and_field(load: Any, path: Path, text: str, field: str) -> None:
    """``load(path)`` of a file holding ``text`` is an InputError naming ``path`` and ``field``, in one line."""
    from plant.errors import InputError

    path.write_text(text)
    try:
        load(path)
    except InputError as error:
        assert (error.source, error.field) == (str(path), field)
        message = str(error)
        assert str(path) in message and field in message and "expected" in message and "\n" not in message
    else:
        raise AssertionError(f"{path.name} loaded; expected an InputError naming {field}")


DIGEST_FIELDS = ("axis", "controller", "sample_time", "u_max", "gains", "spec")
"""The top-level fields a gain file's digest covers, besides ``rig.sha256`` (issue 9)."""


def expected_digest(doc: dict[str, Any]) -> str:
    """The sha256 a gain file's ``digest`` must hold, computed here from the issue's definition, not by quadtune.

    A sha256 over a canonical JSON (sorted keys, no spaces) of gains, axis, controller, sample
    time, u_max, spec and rig hash, every number as a float and inf as null, so that the
    spelling of a number (``5`` or ``5.0``) is not content. A PI file may omit kd and tf, which mean 0.
    """

    def canon(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: canon(x) for k, x in v.items()}
        if isinstance(v, list):
            return [canon(x) for x in v]
        if isinstance(v, int | float) and not isinstance(v, bool):
            return float(v) if math.isfinite(v) else None
        return v

    fields = {k: doc.get(k) for k in DIGEST_FIELDS}
    if doc["controller"] in ("pi", "pid"):
        fields["gains"] = {"kd": 0.0, "tf": 0.0, **fields["gains"]}
    fields["rig.sha256"] = doc["rig"]["sha256"]
    text = json.dumps(canon(fields), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _spec_of(doc: dict[str, Any]) -> tuple[Requirements, Robustness]:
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


PAPER_DESIGNS = {"pitch": "paper-lqr-ff-pitch", "roll": "paper-lqr-ff-roll", "yaw": "paper-pi-yaw"}
"""The paper's designs that pass the spec, one per axis (tuner/examples/)."""


def write_paper_designs(out: Path, rig: Rig) -> Path:
    """The paper's passing designs as the tuner writes gain files (predicted block, rig name and hash) into ``out``."""
    import dataclasses

    from tuner.gainfile import write_gain_file
    from tuner.judge.assess import assess
    from tuner.judge.spec import load_spec

    spec = load_spec(None)
    for name in PAPER_DESIGNS.values():
        gf = load_gain_file(Path(__file__).resolve().parents[1] / "tuner" / "examples" / f"{name}.json")
        predicted = assess(gf.servo(), rig, gf.axis, spec).predicted()
        extra = {**gf.extra, "rig": {"name": rig.name, "sha256": rig.sha256}, "predicted": predicted}
        write_gain_file(out / f"{name}.json", dataclasses.replace(gf, extra=extra))
    return out


def mpc_step_response(
    gains: MpcGains, scenario: Scenario, sample_time: float, reference: float, horizon: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, y, u)`` of an MPC law on OSQP (deterministic settings) driving the plant as python-control discretises it.

    The plant, its gyro-rate channel and the delay are built here from the scenario's transfer
    functions with ``control.c2d`` (ZOH) and stepped tick by tick; the law is the runtime's
    :class:`runtime.mpc.MpcLaw`, what runs on the rig, with the judge's settings (no wall-clock limit).
    """
    return law_step_response(gains.law(sample_time, settings=dict(JUDGE_SETTINGS)), scenario, sample_time, reference, horizon)


def law_step_response(
    law: Law, scenario: Scenario, sample_time: float, reference: float, horizon: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, y, u)`` of a runtime law (stepped as the rig steps it) on the plant as python-control discretises it."""
    ts = sample_time
    act, plant = scenario.actuator, scenario.plant
    axis = ct.tf([act.gain], [act.tau, 1.0]) * ct.tf(list(plant.num), list(plant.den))
    y_of_u = ct.ss(ct.c2d(axis, ts, "zoh"))
    rate_of_u = ct.ss(ct.c2d(ct.tf([1.0, 0.0], [1.0]) * axis, ts, "zoh")) if plant.order == 2 else None
    law.reset()
    n = round(horizon / ts) + 1
    xy, xr = np.zeros(y_of_u.nstates), np.zeros(rate_of_u.nstates if rate_of_u is not None else 0)
    ys, us = np.empty(n), np.empty(n)
    assert y_of_u.D.item() == 0.0 and (rate_of_u is None or rate_of_u.D.item() == 0.0)  # ZOH of a strictly proper plant
    for k in range(n):
        ys[k] = (y_of_u.C @ xy).item()
        ydot = 0.0 if rate_of_u is None else (rate_of_u.C @ xr).item()
        us[k] = law.step(float(ys[k]), float(ydot), reference).u
        ua = us[k - scenario.delay] if k >= scenario.delay else 0.0
        xy = y_of_u.A @ xy + y_of_u.B[:, 0] * ua
        if rate_of_u is not None:
            xr = rate_of_u.A @ xr + rate_of_u.B[:, 0] * ua
    return np.arange(n) * ts, ys, us


def recheck(path: Path) -> int:
    """Re-check a gain file that claims to pass on every scenario it names, with python-control alone; the count checked.

    Each scenario's sampled loop is built by :mod:`tuner.judge.reference` (``control.c2d``, the law as
    discrete transfer functions, ``control.interconnect``), simulated with ``control.forced_response``
    and scored with ``control.step_info`` against the reference; times with one sample of slack,
    the resolution of ``step_info``. A file that claims to pass must not saturate, so the
    unsaturated linear loop is exact for it.
    """
    doc = json.loads(path.read_text())
    assert doc["predicted"]["pass"] is True, f"{path.name} does not claim to pass"
    # the content is what was judged: its digest holds (issue 9)
    assert doc["digest"]["sha256"] == expected_digest(doc), f"{path.name}: content differs from its digest"
    rig = load_rig(doc["rig"]["source"])
    assert rig.sha256 == doc["rig"]["sha256"], f"{path.name}: rig changed since the design"
    req, robustness = _spec_of(doc)
    cases = scenarios(rig, doc["axis"], robustness)
    added = int(doc.get("design", {}).get("worst_case_search", {}).get("plants_added", 0))  # interior plants its search added
    assert len(cases) + added == doc["predicted"]["scenarios"]
    gains = load_gain_file(path).servo()
    ts = doc["sample_time"]
    for sc in cases:
        if isinstance(gains, MpcGains):  # a constrained law: the box binds, so no linear loop is exact for it
            t, y, u = mpc_step_response(gains, sc, ts, req.step, req.horizon)
        elif isinstance(gains, RobustFfGains):  # an observer and a feedforward table: the runtime's own law, ticked
            t, y, u = law_step_response(gains.law(ts), sc, ts, req.step, req.horizon)
        else:
            t, y, u = step_response(gains, sc, ts, req.step, req.horizon)
        info = ct.step_info(y, t, yfinal=req.step, SettlingTimeThreshold=req.settling_band, RiseTimeLimits=(0.1, 0.9))
        where = f"{path.name} on {sc.label}"
        assert info["RiseTime"] < req.rise_time + ts, where
        assert info["SettlingTime"] < req.settling_time + ts, where
        assert info["Overshoot"] <= req.overshoot + 1e-6, where
        final = t[-1] - t <= 0.5  # steady state: the mean over the last half second
        assert abs(req.step - y[final].mean()) / abs(req.step) * 100 <= req.steady_state_error + 1e-6, where
        assert np.max(np.abs(u)) <= min(req.u_max, doc["u_max"]) + 1e-9, where
    return len(cases)
