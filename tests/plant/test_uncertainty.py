"""The uncertainty set: 66 pitch and 17 yaw scenarios by default, every vertex exactly at ±20 %."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from plant.models import discretise
from plant.rig import load_rig
from plant.uncertainty import Robustness, nominal_scenario, scenarios
from tuner.judge.spec import load_spec

SPREAD = 0.2  # the issue's ±20 % on gain, damping, stiffness (pitch) and gain, pole (yaw)


def _ratios(axis: str) -> list[tuple[str, tuple[float, ...], float, int]]:
    """(model, coefficient ratios to the unperturbed model, tau, delay) of every non-nominal scenario."""
    rig = load_rig()
    base = rig.axis_models(axis)
    out = []
    for sc in scenarios(rig, axis, load_spec().robustness):
        if "nominal" in sc.label:
            continue
        ref = base[sc.model]
        ratios = (sc.plant.num[0] / ref.num[0], *(p / q for p, q in zip(sc.plant.den[1:], ref.den[1:], strict=True)))
        out.append((sc.model, ratios, sc.actuator.tau, sc.delay))
    return out


def test_default_set_sizes() -> None:
    rig = load_rig()
    rob = load_spec().robustness
    # pitch: 2 models × (2^3 vertices × 2 taus × 2 delays) + 2 nominals; yaw: 1 × (2^2 × 2 × 2) + 1.
    assert len(scenarios(rig, "pitch", rob)) == 2 * 2**3 * 2 * 2 + 2 == 66
    assert len(scenarios(rig, "roll", rob)) == 66
    assert len(scenarios(rig, "yaw", rob)) == 2**2 * 2 * 2 + 1 == 17
    assert len(scenarios(rig, "pitch")) == 66  # Robustness() defaults are the spec's


def test_nominal_first() -> None:
    rig = load_rig()
    cases = scenarios(rig, "pitch")
    assert cases[0] == nominal_scenario(rig, "pitch")
    assert cases[0].model == "identified" and cases[0].plant == rig.models["pitch"]["identified"]
    assert cases[0].actuator == rig.thrust and cases[0].delay == rig.delay
    nominals = [c for c in cases if "nominal" in c.label]
    assert [c.model for c in nominals] == ["identified", "first-principles"]
    assert nominals[1].plant == rig.models["pitch"]["first-principles"]


@pytest.mark.parametrize(
    ("axis", "models", "n_coefficients"), [("pitch", ("identified", "first-principles"), 3), ("yaw", ("identified",), 2)]
)
def test_vertices_are_exactly_plus_minus_20_percent(axis: str, models: tuple[str, ...], n_coefficients: int) -> None:
    found = _ratios(axis)
    for _, ratios, tau, delay in found:
        assert len(ratios) == n_coefficients
        for r in ratios:
            assert min(abs(r - (1 - SPREAD)), abs(r - (1 + SPREAD))) < 1e-14
        assert tau in (0.05, 0.15) and delay in (0, 1)
    keys = Counter((m, tuple(round(r, 12) for r in ratios), tau, d) for m, ratios, tau, d in found)
    want = {
        (m, tuple(round(1 + s * SPREAD, 12) for s in signs), tau, d)
        for m in models
        for signs in itertools.product((-1, 1), repeat=n_coefficients)
        for tau in (0.05, 0.15)
        for d in (0, 1)
    }
    assert set(keys) == want and all(v == 1 for v in keys.values())


def test_actuator_gain_is_never_perturbed() -> None:
    rig = load_rig()
    assert {c.actuator.gain for c in scenarios(rig, "pitch")} == {0.03}
    assert {c.actuator.gain for c in scenarios(rig, "yaw")} == {0.0006}


def test_robustness_is_configurable() -> None:
    rig = load_rig()
    rob = Robustness(
        models=("first-principles",), gain=0.1, damping=0.0, stiffness=0.3, actuator_tau=(0.1,), delay=(2,), nominal=False
    )
    cases = scenarios(rig, "pitch", rob)
    # The nominal of the rig always comes first; then 2^2 vertices (damping spread 0 drops out) × 1 × 1.
    assert len(cases) == 1 + 4
    fp = rig.models["pitch"]["first-principles"]
    for c in cases[1:]:
        assert c.model == "first-principles" and c.delay == 2 and c.actuator.tau == 0.1
        assert c.plant.den[1] == fp.den[1]
        assert min(abs(c.plant.num[0] / fp.num[0] - f) for f in (0.9, 1.1)) < 1e-14
        assert min(abs(c.plant.den[2] / fp.den[2] - f) for f in (0.7, 1.3)) < 1e-14
    # A model the axis lacks is skipped: yaw has no first-principles model.
    assert len(scenarios(rig, "yaw", rob)) == 1


def test_scenario_discrete_is_its_zoh_model() -> None:
    rig = load_rig()
    for c in scenarios(rig, "yaw")[:5]:
        d = c.discrete(0.01)
        want = discretise(c.plant, c.actuator.gain, c.actuator.tau, 0.01, c.delay)
        np.testing.assert_array_equal(d.phi, want.phi)
        np.testing.assert_array_equal(d.gamma, want.gamma)
        assert d.delay == c.delay


def test_spreads_identified_in_the_rig_file_never_narrow_the_specs(tmp_path: Path) -> None:
    """The judged set is the union of the spec's ±20 % and the rig file's range: the data's ±5 % do not replace it."""
    paper = (Path(__file__).resolve().parents[2] / "plant" / "rigs" / "paper.toml").read_text()
    path = tmp_path / "identified.toml"
    path.write_text(paper + "\n[uncertainty.pitch]\ngain = 0.05\ndamping = 0.02\nstiffness = 0.01\n")
    rig = load_rig(path)
    ident = rig.models["pitch"]["identified"]
    cases = [c for c in scenarios(rig, "pitch", load_spec().robustness) if c.model == "identified"][1:]
    assert len(cases) == 32
    for i in (1, 2):
        assert {round(c.plant.den[i] / ident.den[i], 12) for c in cases} == {0.8, 1.2}
    assert {round(c.plant.num[0] / ident.num[0], 12) for c in cases} == {0.8, 1.2}
    asked = Robustness(gain=0.0, damping=0.0, stiffness=0.0)  # a spec that asks for the data's range alone
    narrow = [c for c in scenarios(rig, "pitch", asked) if c.model == "identified"][1:]
    assert {round(c.plant.num[0] / ident.num[0], 12) for c in narrow} == {0.95, 1.05}
    assert {round(c.plant.den[1] / ident.den[1], 12) for c in narrow} == {0.98, 1.02}
    assert {round(c.plant.den[2] / ident.den[2], 12) for c in narrow} == {0.99, 1.01}
    assert {c.actuator.tau for c in narrow} == {0.05, 0.15}  # lags and delays stay the spec's
    roll = [c for c in scenarios(rig, "roll", asked) if c.model == "identified"][1:]
    assert {round(c.plant.num[0] / ident.num[0], 12) for c in roll} == {0.95, 1.05}  # roll's model is pitch's
    yaw = scenarios(rig, "yaw")[1:]
    assert {round(c.plant.num[0] / rig.models["yaw"]["identified"].num[0], 12) for c in yaw} == {0.8, 1.2}


def test_a_kept_zoh_form_is_the_discretisation_and_each_caller_owns_its_arrays() -> None:
    rig = load_rig("paper")
    s = scenarios(rig, "pitch")[3]
    first = s.discrete(rig.sample_time)
    fresh = discretise(s.plant, s.actuator.gain, s.actuator.tau, rig.sample_time, s.delay)
    assert np.array_equal(first.phi, fresh.phi) and np.array_equal(first.gamma, fresh.gamma)
    first.phi[:] = 0.0  # a caller that writes into its copy leaves the kept form as it was
    assert np.array_equal(s.discrete(rig.sample_time).phi, fresh.phi)
