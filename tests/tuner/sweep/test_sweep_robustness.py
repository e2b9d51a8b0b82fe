"""`tune sweep` judges every scenario on the spec's robustness requirements too, and says which one binds.

A searched LQR (the gains `tune design --axis pitch --controller lqr` finds on the paper rig) meets every
step requirement on the sweep's scenarios at ±20 % but fails the paper spec's 6 dB gain-margin floor on some
of them. The sweep used to judge the step alone and gave it 100 %. The gain margin of the worst scenario is
checked against ``control.stability_margins`` on a loop the test builds from python-control alone.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import control as ct
import numpy as np
import pytest

from plant.rig import load_rig
from reference_loop import attitude_loop
from support import step_only_spec
from tuner.judge.spec import load_spec
from tuner.sweep.engine import open_engine
from tuner.sweep.report import summary_table
from tuner.sweep.run import SweepOptions, plan_sweep, sweep
from tuner.sweep.sampling import draw_at

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
K, KI = (61.23244689464366, 13.863123292410139), 132.94900559747362  # the searched LQR (pitch, paper rig, seed 0)
SAMPLES = 1024


def _searched_lqr(directory: Path) -> Path:
    data = json.loads((EXAMPLES / "paper-lqr-pitch.json").read_text())
    data["gains"] = {"K": list(K), "ki": KI}
    path = directory / "searched-lqr.json"
    path.write_text(json.dumps(data))
    return path


def _tally(path: Path, spec: Path | None):
    rig = load_rig("paper")
    plan = plan_sweep([path], rig, load_spec(spec), SweepOptions(samples=SAMPLES, progress=False))
    with open_engine() as engine:
        (tally,) = sweep(plan, engine)
    return plan, tally


def _reference_gain_margin_db(plan, scenario: int) -> float:
    """The scenario's loop broken at the actuator input, from python-control only; its gain margin [dB]."""
    d = plan.designs[0]
    draws = draw_at(d.space, plan.seed, np.array([scenario]))
    rig = load_rig("paper")
    _, tf = rig.nominal_model("pitch")
    den = np.asarray(tf.den, dtype=float).copy()  # monic s^2 + a1 s + a0
    den[1] *= draws.damping[0]
    den[2] *= draws.stiffness[0]
    act = rig.actuator("pitch")
    loop = attitude_loop(
        np.asarray(tf.num, dtype=float) * draws.gain[0], den, act.gain * draws.actuator_gain[0], draws.actuator_tau[0],
        int(draws.delay[0]), K[0], KI, K[1], plan.sample_time,
    )  # fmt: skip
    gm, _pm, _sm, _w180, _wc, _ws = ct.stability_margins(loop, returnall=True)
    return float(20 * np.log10(min(g for g in gm if g > 1)))


@pytest.mark.filterwarnings("ignore:stability_margins", "ignore:Badly conditioned")
def test_a_file_that_fails_its_margin_floors_does_not_sweep_at_full_yield(tmp_path: Path) -> None:
    path = _searched_lqr(tmp_path)
    _, step_only = _tally(path, step_only_spec(tmp_path))
    assert step_only.yield_ == 1.0  # the step's requirements alone: every scenario passes (what the sweep used to say)
    plan, tally = _tally(path, None)
    summary = tally.summary()
    assert tally.yield_ < 0.99
    by = summary["failures_by_binding"]
    assert sum(by.values()) == summary["failures"] == SAMPLES - tally.passed
    assert max(by, key=by.__getitem__) == "gain_margin_db"
    assert summary["yield_per_requirement"]["gain_margin_db"] < 1.0
    assert summary["requirements"]["gain_margin_db"] == 6.0
    assert summary["yield_robustness"] == pytest.approx(tally.yield_, abs=1e-12)  # the step passes everywhere
    worst = summary["worst"]
    assert worst["binding"] in by and worst["margin"] < 0
    gm = _reference_gain_margin_db(plan, worst["scenario"])
    assert worst["robustness"]["gain_margin_db"] == pytest.approx(gm, rel=1e-6)
    # the printed report names the requirement that binds in the failures, with its bound
    from rich.console import Console

    console = Console(width=80, record=True)  # a plain terminal: the table's numbers are not cut
    console.print(summary_table({
        "spread": 0.2, "mode": "linear", "samples": SAMPLES, "distribution": "uniform", "seed": 0, "noise": None,
        "rig": {"name": "paper"}, "threshold": 0.99, "designs": [{**summary, "worst": {**worst, "label": "x"}}],
    }))  # fmt: skip
    text = " ".join(console.export_text().split())  # the notes wrap at 80 columns
    assert f"searched-lqr.json pitch 0.2 {tally.yield_ * 100:.2f} 100 100 100 100 100 {tally.yield_ * 100:.2f}" in text
    said = f"{summary['failures']:,} of {SAMPLES:,} scenarios fail; binding there: gain margin {by['gain_margin_db']:,}"
    assert f"{said} (at least 6 dB)" in text


def test_the_margins_and_noise_judged_agree_with_the_gain_file_judge() -> None:
    """On the paper's LQR the per-scenario values are those of the judge's own functions on the same loops."""
    from tuner.judge.linear_law import linear_law
    from tuner.judge.margins import loop_margins
    from tuner.sweep.robustness import robust_judge
    from tuner.sweep.zoh import scenario_batch

    rig = load_rig("paper")
    plan = plan_sweep([EXAMPLES / "paper-lqr-pitch.json"], rig, load_spec(), SweepOptions(samples=64, progress=False))
    d = plan.designs[0]
    judge = robust_judge(d, plan)
    assert judge is not None
    assert judge.names == ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin", "command_noise")
    draws = draw_at(d.space, 0, np.arange(64))
    values, rel, _ = judge.judge(draws, d.space)
    from runtime.laws import LQRGains

    m = loop_margins(linear_law(LQRGains((33.1, 7.9), 50.0).servo(50.0), 0.01), scenario_batch(draws, d.space, 0.01))
    assert np.allclose(values[:, 3], m.disk_margin, rtol=1e-12)
    assert np.allclose(rel[:, 0], (m.value("gain_margin_db") - 6.0) / 6.0, rtol=1e-12)
    from tuner.judge.command_noise import command_noise

    plants = [draws.scenario(j, d.space).discrete(0.01) for j in range(8)]  # the one-loop implementation, per plant
    rms = command_noise(LQRGains((33.1, 7.9), 50.0).servo(50.0), plants, True)
    assert np.allclose(values[:8, 4], rms, rtol=1e-9)
