"""Robustness requirements (issue 11): the torque-step test on a hand-derived loop, the verdict, and bad spec input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import load_rig
from plant.uncertainty import nominal_scenario, scenarios
from runtime.laws import LQRGains, PIDGains, ServoGains
from support import run_tune
from tuner.judge.assess import assess, assess_on
from tuner.judge.disturbance import disturbance_gamma, equivalent_pwm, input_per_torque, reject, reject_batch
from tuner.judge.evaluator import ScenarioBatch, gains_array
from tuner.judge.report import binding_note
from tuner.judge.spec import load_spec, spec_from_text

TS = 0.01
PAPER_TEXT = (Path(__file__).resolve().parents[3] / "tuner" / "specs" / "paper.toml").read_text()


def test_recovery_of_a_first_order_loop_is_the_closed_form() -> None:
    """x+ = phi x + gamma (u + d), PI with kp = phi / gamma: the closed loop has poles 0 and rho = 1 - gamma ki Ts.

    Hand derivation (law integrate-first, u_k = -(kp + ki Ts) y_k + I_{k-1}, r = 0, from rest): y_0 = 0 and
    y_k = gamma d rho^(k-1) for k >= 1, a first-order decay after one sample. The peak is gamma d at k = 1; the last
    sample outside the band b is k* = 1 + ceil(ln(b / (gamma d)) / ln rho) - 1, and the recovery time is
    Ts (k* + (y_k* - b) / (y_k* - y_k*+1)), the crossing interpolated as the step's settling time is.
    """
    phi, gamma, rho, d, band = 0.9, 0.1, 0.8, 1.0, 0.01
    kp, ki = phi / gamma, (1.0 - rho) / (gamma * TS)
    g, cy = np.array([[gamma, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    batch = ScenarioBatch(np.diag([phi, 0.0, 0.0])[None], g, cy, np.zeros((1, 3)), np.zeros(1, dtype=np.int64), TS)
    out = reject_batch(gains_array([ServoGains(kp, kp, ki, 0.0, 0.0, 1e9)]), batch, g.copy(), np.array([d]), 1.0, band)
    peak, recovery, peak_u = out[0, 0]
    k_last = math.ceil(math.log(band / (gamma * d)) / math.log(rho))  # last k with gamma d rho^(k-1) > band
    y = [gamma * d * rho ** (k - 1) for k in (k_last, k_last + 1)]
    assert y[0] > band >= y[1]
    assert peak == pytest.approx(gamma * d, rel=1e-12)
    assert recovery == pytest.approx(TS * (k_last + (y[0] - band) / (y[0] - y[1])), rel=1e-12)
    # the command that holds the push: -d in steady state, its peak |u| is d (approached from below) or the first kick
    assert peak_u == pytest.approx(max(d, (kp + ki * TS) * gamma * d), rel=1e-9)


def test_the_torque_step_on_the_paper_rig_is_python_controls_forced_response() -> None:
    """The LQR on the nominal pitch plant, no delay, a 0.05 N m push: the kernel against control.forced_response."""
    rig = load_rig("paper")
    sc = nominal_scenario(rig, "pitch")
    sc = dataclasses.replace(sc, delay=0)
    f_d = 0.05 * input_per_torque(rig, "pitch")
    assert f_d == pytest.approx(0.05 / (4 * 0.225 * math.cos(0.785)))
    assert equivalent_pwm(rig, "pitch", 0.05) == pytest.approx(f_d / 0.03)
    gains = LQRGains((33.1, 7.9), 50.0).servo(50.0)
    got = reject(gains, [sc], TS, 0.05, input_per_torque(rig, "pitch"), math.radians(0.5), 5.0)
    # reference: theta = P(s) (F + F_d), F = 0.03/(0.1 s + 1) u; ZOH of both inputs;
    # u = -(K0 + kI Ts z/(z-1)) theta - K1 theta_dot
    s = ct.tf("s")
    body = ct.ss(60.0 / (s**2 + 3.3 * s + 13.6))
    act = ct.ss(0.03 / (0.1 * s + 1.0))
    a = np.block([[body.A, body.B @ act.C], [np.zeros((1, 2)), act.A]])
    b = np.block([[np.zeros((2, 1)), body.B], [act.B, np.zeros((1, 1))]])  # inputs u, F_d
    c = np.block([[body.C, np.zeros((1, 1))], [body.C @ body.A, np.zeros((1, 1))]])  # theta, theta_dot (C B = 0)
    p = ct.c2d(ct.ss(a, b, c, np.zeros((2, 2))), TS, "zoh")
    loop = _close(p, 33.1, 7.9, 50.0)
    n = 501
    resp = ct.forced_response(loop, T=np.arange(n) * TS, U=np.full(n, f_d))
    y = np.asarray(resp.outputs)
    assert got.peak[0] == pytest.approx(np.abs(y).max(), rel=1e-9)
    outside = np.nonzero(np.abs(y) > math.radians(0.5))[0]
    assert outside.size and TS * outside[-1] < got.recovery[0] <= TS * (outside[-1] + 1)


def _close(p: ct.StateSpace, k0: float, k1: float, ki: float) -> ct.StateSpace:
    """Close u = -(k0 theta + k1 theta_dot) + I, I_k = I_{k-1} - ki Ts theta_k around p (inputs u, F_d).

    The closed loop's input is F_d, its output theta."""
    a, b, c = p.A, p.B, p.C
    n = a.shape[0]
    # state [x, I_{k-1}]; u_k = -(k0 + ki Ts) theta_k - k1 theta_dot_k + I_{k-1}
    row = np.concatenate((-(k0 + ki * TS) * c[0] - k1 * c[1], [1.0]))
    big_a = np.zeros((n + 1, n + 1))
    big_a[:n] = np.hstack((a, np.zeros((n, 1)))) + np.outer(b[:, 0], row)
    big_a[n] = np.concatenate((-ki * TS * c[0], [1.0]))
    big_b = np.concatenate((b[:, 1], [0.0]))[:, None]
    return ct.ss(big_a, big_b, np.concatenate((c[0], [0.0]))[None], np.zeros((1, 1)), TS)


def _spec(**changes: float):
    spec = load_spec()
    return dataclasses.replace(spec, axes={a: dataclasses.replace(r, **changes) for a, r in spec.axes.items()})


def test_a_design_failing_its_disk_margin_is_reported_failing_on_it_and_where() -> None:
    rig = load_rig("paper")
    gains = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)  # the paper's LQR-FF: worst disk margin 0.21
    spec = _spec(disk_margin=0.3)
    a = assess(gains, rig, "pitch", spec)
    assert not a.passed and a.binding == "disk_margin"
    worst = a.margins_block()["worst"]["disk_margin"]
    assert worst["value"] < 0.3 and a.binding_scenario == worst["scenario"]
    assert a.margin == pytest.approx((worst["value"] - 0.3) / 0.3)
    assert binding_note(a).startswith("disk margin fails") and worst["scenario"] in binding_note(a)
    assert a.predicted()["pass"] is False and a.predicted()["binding"]["requirement"] == "disk_margin"
    # the same design with the default floor of 0.2 passes, and the margins block is in its prediction
    ok = assess(gains, rig, "pitch", load_spec())
    assert ok.passed and ok.predicted()["margins"]["worst"]["disk_margin"]["value"] > 0.2
    assert ok.predicted()["disturbance"]["torque_nm"] == 0.05


def test_an_unstable_loop_fails_its_margins_and_never_recovers_from_a_push() -> None:
    rig = load_rig("paper")
    cases = scenarios(rig, "pitch")[:3]
    hot = PIDGains(400.0, 30.0, 8.0).servo(50.0)
    a = assess_on(hot, cases, load_spec().requirements("pitch"), TS, rig=rig)
    assert not a.passed and not a.stability.stable.any()
    assert np.isinf(a.disturbance.recovery).all()
    # without the rig, the scenarios' own torque input is used: the same push
    again = assess_on(hot, cases, load_spec().requirements("pitch"), TS)
    assert again.disturbance_block() == a.disturbance_block()


def test_the_default_spec_states_the_robustness_requirements() -> None:
    pitch, yaw = load_spec().requirements("pitch"), load_spec().requirements("yaw")
    assert (pitch.gain_margin_db, pitch.phase_margin_deg, pitch.delay_margin_ms, pitch.disk_margin) == (6.0, 10.0, 10.0, 0.2)
    assert (pitch.disturbance_torque, pitch.disturbance_peak_deg, pitch.disturbance_recovery) == (0.05, 10.0, 4.0)
    assert yaw.disturbance_torque == 0.003 and yaw.disturbance_recovery == 8.0
    # a spec without them (an older file) takes the paper spec's (issue 23: what a file leaves out is inherited) ...
    old = "\n".join(
        line
        for line in PAPER_TEXT.splitlines()
        if not line.split("=")[0].strip().startswith(("gain_m", "phase_m", "delay_m", "disk", "disturbance"))
    )
    inherited = spec_from_text(old, "old.toml")
    req = inherited.requirements("pitch")
    assert (req.gain_margin_db, req.disk_margin, req.disturbance_torque, req.disturbance_recovery) == (6.0, 0.2, 0.05, 4.0)
    assert "pitch.gain_margin_db" in inherited.inherited
    # ... and asks for none with a floor of 0 and a limit of inf
    off = PAPER_TEXT
    for line in PAPER_TEXT.splitlines():
        key = line.split("=")[0].strip()
        if key.startswith(("gain_m", "phase_m", "delay_m", "disk", "disturbance")):
            off = off.replace(line, f"{key} = {'inf' if key in ('disturbance_peak_deg', 'disturbance_recovery') else 0}", 1)
    req = spec_from_text(off, "off.toml").requirements("pitch")
    assert (req.gain_margin_db, req.disk_margin, req.disturbance_torque, req.disturbance_recovery) == (0.0, 0.0, 0.0, math.inf)


@pytest.mark.parametrize(
    ("field", "value"),
    [("gain_margin_db", "-6.0"), ("phase_margin_deg", "-30.0"), ("disk_margin", "-0.3"), ("delay_margin_ms", "-1.0"),
     ("disk_margin", "2.5"), ("phase_margin_deg", "180.0"), ("disturbance_torque", "-0.05"), ("disturbance_torque", "50.0"),
     ("disturbance_recovery", "0.0"), ("disturbance_recovery", "-9.0"), ("disturbance_peak_deg", "-1.0"),
     ("gain_margin_db", "nan")],
)  # fmt: skip
def test_a_bad_robustness_requirement_is_one_line_naming_it(field: str, value: str) -> None:
    lines = [ln for ln in PAPER_TEXT.splitlines() if not ln.startswith(f"{field} =")]
    text = "\n".join(lines).replace("[pitch]", f"[pitch]\n{field} = {value}", 1)
    with pytest.raises(InputError) as err:
        spec_from_text(text, "bad.toml")
    assert err.value.field == f"pitch.{field}" and "bad.toml" in str(err.value)


def test_a_margin_of_the_wrong_sign_exits_2_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER_TEXT.replace("disk_margin = 0.2           #", "disk_margin = -0.2          #", 1))
    example = Path(__file__).resolve().parents[3] / "tuner" / "examples" / "paper-pi-yaw.json"
    proc = run_tune("evaluate", str(example), "--spec", str(bad))
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "pitch.disk_margin" in proc.stderr and "-0.2" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_linear_law_push_is_the_kernels_while_nothing_clamps() -> None:
    """The MPC's push runs its linear law on the closed-loop matrices; on a servo law that path is the compiled kernel's."""
    from tuner.judge.disturbance import _linear
    from tuner.judge.evaluator import scenario_batch

    rig = load_rig("paper")
    cases = scenarios(rig, "pitch")[:8]
    gains = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
    kernel = reject(gains, cases, TS, 0.05, input_per_torque(rig, "pitch"), math.radians(0.5), 5.0)
    batch = scenario_batch(cases, TS)
    gd = np.array([disturbance_gamma(c, TS) for c in cases])  # by the matrix exponential here
    dist = np.full(len(cases), 0.05 * input_per_torque(rig, "pitch"))
    peak, recovery, peak_u = _linear(gains, batch, gd, dist, np.arange(501) * TS, math.radians(0.5))  # type: ignore[arg-type]
    assert kernel.peak_u.max() < 50.0
    np.testing.assert_allclose(peak, kernel.peak, rtol=1e-9)
    np.testing.assert_allclose(recovery, kernel.recovery, rtol=1e-9)
    np.testing.assert_allclose(peak_u, kernel.peak_u, rtol=1e-9)


def test_deploy_refuses_a_file_failing_its_disk_margin_in_one_line(tmp_path: Path) -> None:
    import json

    example = Path(__file__).resolve().parents[3] / "tuner" / "examples" / "paper-lqr-ff-pitch.json"
    doc = json.loads(example.read_text())
    spec = load_spec().as_dict()
    spec["axes"]["pitch"]["disk_margin"] = 0.3  # the paper's LQR-FF has 0.213 at its worst vertex
    doc["spec"] = json.loads(json.dumps(spec).replace("Infinity", "null"))
    doc.pop("digest", None)
    path = tmp_path / "strict.json"
    path.write_text(json.dumps(doc))
    proc = run_tune("deploy", str(path), "--sim", "--log", str(tmp_path / "run.csv"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    [line] = proc.stderr.strip().splitlines()
    assert "disk_margin on first-principles" in line and "at least 0.3" in line and "0.2129" in line, line
    assert not (tmp_path / "run.csv").exists()


def test_a_gain_file_written_before_the_robustness_requirements_still_loads_and_judges() -> None:
    """An older gain file records a spec without the new fields: it reads back with none, and evaluate judges it."""
    from tuner.gainfile import load_gain_file
    from tuner.judge.spec import spec_from_record

    example = Path(__file__).resolve().parents[3] / "tuner" / "examples" / "paper-lqr-ff-pitch.json"
    gf = load_gain_file(example)
    import json

    old = json.loads(json.dumps(load_spec().as_dict()))  # as a gain file holds it (lists, not tuples)
    for table in old["axes"].values():
        for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin", "disturbance_torque",
                    "disturbance_peak_deg", "disturbance_recovery", "disturbance_band_deg"):  # fmt: skip
            table.pop(key)
    spec = spec_from_record(old, "old.json")
    req = spec.requirements("pitch")
    assert (req.disk_margin, req.disturbance_torque, req.disturbance_peak_deg) == (0.0, 0.0, math.inf)
    a = assess(gf.servo(), load_rig("paper"), "pitch", spec)
    assert a.passed and a.disturbance is None and "disturbance" not in a.predicted() and "margins" in a.predicted()


def test_a_nominal_margin_floor_is_judged_on_the_nominal_scenario_alone() -> None:
    # Issue 19: MIL-F-9490D states its 6 dB / 45 deg on the nominal model. The paper's LQR-FF has 30.6 deg there and
    # 12.5 deg on its worst vertex: a 20 deg floor on every scenario fails it, the same floor on the nominal passes it,
    # and a nominal floor above 30.6 deg fails it there, on the nominal scenario.
    rig = load_rig("paper")
    gains = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
    nominal = scenarios(rig, "pitch")[0]
    every = assess(gains, rig, "pitch", _spec(phase_margin_deg=20.0))
    assert not every.passed and every.binding == "phase_margin_deg" and every.binding_scenario != nominal.label
    on_nominal = assess(gains, rig, "pitch", _spec(nominal_phase_margin_deg=20.0, nominal_gain_margin_db=6.0))
    assert on_nominal.passed
    pm = on_nominal.margins_block()["nominal"]["phase_margin_deg"]
    assert 20.0 < pm < 40.0
    above = assess(gains, rig, "pitch", _spec(nominal_phase_margin_deg=40.0))
    assert not above.passed and above.binding == "nominal_phase_margin_deg" and above.binding_scenario == nominal.label
    assert above.margin == pytest.approx((pm - 40.0) / 40.0)
    assert binding_note(above).startswith("nominal phase margin fails")
    # bad input names the field, as every robustness requirement does
    with pytest.raises(InputError) as err:
        spec_from_text(PAPER_TEXT.replace("[pitch]", "[pitch]\nnominal_phase_margin_deg = 180.0", 1), "bad.toml")
    assert err.value.field == "pitch.nominal_phase_margin_deg"


def test_the_rules_caps_are_set_per_axis_in_the_spec_and_never_required() -> None:
    yaw = load_spec().requirements("yaw")
    assert math.isinf(yaw.overshoot) and yaw.overshoot_cap == 20.0 and yaw.peak_u_cap == 50.0
    assert yaw.capped().overshoot == 20.0 and yaw.capped().u_max == yaw.u_max  # a limit the spec states stays
    text = PAPER_TEXT.replace("overshoot_cap = 20.0", "overshoot_cap = 12.0", 1)
    assert spec_from_text(text, "caps.toml").requirements("yaw").capped().overshoot == 12.0
    with pytest.raises(InputError) as err:
        spec_from_text(PAPER_TEXT.replace("overshoot_cap = 20.0", "overshoot_cap = -1.0", 1), "bad.toml")
    assert err.value.field == "yaw.overshoot_cap"


def test_the_push_kernel_gives_the_same_responses_on_one_thread_and_on_many() -> None:
    """A batch large enough for the threaded kernel (64 candidates × 66 scenarios) equals the candidates pushed one by
    one, which run on one thread (below SERIAL_STEPS): every pair computed once, in its place."""
    from tuner.judge.evaluator import SERIAL_STEPS, scenario_batch

    rig = load_rig("paper")
    cases = scenarios(rig, "pitch")
    batch = scenario_batch(cases, TS)
    gd = np.array([disturbance_gamma(c, TS, batch.phi[i]) for i, c in enumerate(cases)])
    dist = np.full(len(cases), 0.05 * input_per_torque(rig, "pitch"))
    kp = np.geomspace(5.0, 60.0, 64)
    rows = gains_array([PIDGains(k, 2.0 * k, 0.3 * k, 0.02).servo(50.0) for k in kp])
    assert rows.shape[0] * len(cases) * 501 >= SERIAL_STEPS > len(cases) * 501
    together = reject_batch(rows, batch, gd, dist, 5.0, math.radians(0.5))
    alone = np.concatenate([reject_batch(rows[i : i + 1], batch, gd, dist, 5.0, math.radians(0.5)) for i in range(64)])
    assert np.array_equal(together, alone)
    assert np.all(np.isfinite(together[..., 0])) and len(np.unique(together[:, 0, 0])) == 64
