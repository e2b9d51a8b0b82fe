"""The report of `tune autotune` (``report.md``): the identified model, its fits, the designs, measured against predicted."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from plant.rig import Rig
from tuner.deploy.session import StepResult
from tuner.gainfile import load_gain_file
from tuner.identify.identification import Comparison, Identification, model_text
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Spec

__all__ = ["report_markdown"]

_HEAD = {
    "rise_time": "rise s",
    "settling_time": "settle s",
    "overshoot": "OS %",
    "steady_state_error": "sse %",
    "peak_u": "|Δu| PWM",
}


def report_markdown(
    ident: Identification,
    rig: Rig,
    hold: Path,
    design: Path,
    steps: Sequence[StepResult],
    passed: Sequence[bool],
    validation: Comparison,
    spec: Spec,
) -> str:
    """Markdown: the base and identified models with each coefficient's spread, the fits, both designs, every step."""
    axis, m = ident.axis, ident.model
    base_name, base = rig.nominal_model(axis)
    names = ("b0", *(f"a{i}" for i in range(m.order - 1, -1, -1)))
    values = (*m.num, *m.den[1:])
    before = (*base.num, *base.den[1:])
    lines = [
        f"# tune autotune: {axis} on rig {rig.name!r}",
        "",
        "## Identified model",
        "",
        f"- rig file's {base_name} model: `{_tf(base.num, base.den)}`",
        f"- identified (closed loop, instrumental variables, under `hold/{hold.name}`): `{model_text(axis, m)}`",
        f"- poles: {', '.join(_pole(p) for p in m.poles)} 1/s",
        "",
        "| coefficient | rig file | identified | change | std | written range |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    spreads = list(ident.spreads.values())
    order = [0, *range(1, m.order + 1)]  # b0, then a_(n-1) .. a_0: the spreads are gain, damping, stiffness
    spread_of = {0: spreads[0]} | ({1: spreads[1], 2: spreads[2]} if m.order == 2 else {1: spreads[1]})
    for i in order:
        lines.append(f"| {names[i]} | {before[i]:.5g} | {values[i]:.5g} | {100 * (values[i] / before[i] - 1):+.1f} % | "
                     f"{m.std[i]:.3g} | ±{100 * spread_of[i]:.1f} % |")  # fmt: skip
    lines += [
        "",
        "The written range is ±"
        f"{ident.k_sigma:g} std of each coefficient, at least ±{100 * ident.min_spread:g} %; "
        "`tune design` judges each coefficient on the wider of it and the spec's.",
        "",
        "## Fit and cross-validation",
        "",
        f"- estimation (`excite.csv`, the holding design's excitation flight): the noise-free closed loop of the "
        f"identified model fits the measured {axis} by {ident.estimation.fit:.1f} %",
        f"- cross-validation (`verify.csv`, the new design's step flight, a law and profile the model was not fitted on): "
        f"{validation.fit:.1f} %",
        "",
        "## Designs",
        "",
        f"- holding: `hold/{hold.name}` ({_gains(hold)}), designed and judged on the rig file's model",
        f"- chosen: `gains/{design.name}` ({_gains(design)}), designed and judged on the identified model and its range",
        "",
        "## Verification: measured against predicted",
        "",
        f"Each step of the spec's profile as flown; the prediction below it is the fresh judgement's nominal response "
        f"on the identified model (deploy's agreement: within 10 %, or a floor). The spec: {_requirements(spec, axis)}.",
        "",
        "| step | | " + " | ".join(_HEAD[k] for k in METRICS) + " | spec | agrees |",
        "| --- | --- | " + " | ".join("---:" for _ in METRICS) + " | --- | --- |",
    ]
    unit = "deg/s" if axis == "yaw" else "deg"
    for st, ok in zip(steps, passed, strict=True):
        step = f"{math.degrees(st.before):g} → {math.degrees(st.after):g} {unit} at {st.start:.1f} s"
        off = [k for k, v in (st.agree or {}).items() if not v]
        agree = "-" if st.agree is None else ("no: " + ", ".join(off) if off else "yes")
        lines.append(f"| {step} | measured | " + " | ".join(_num(st.measured[k]) for k in METRICS) +
                     f" | {'pass' if ok else 'FAIL'} | {agree} |")  # fmt: skip
        if st.predicted is not None:
            lines.append("| | predicted | " + " | ".join(_num(st.predicted[k]) for k in METRICS) + " | | |")
    return "\n".join(lines) + "\n"


def _tf(num: Sequence[float], den: Sequence[float]) -> str:
    n = len(den) - 1
    terms = [f"{c:.4g} s^{n - i}" if i < n else f"{c:.4g}" for i, c in enumerate(den)]
    return f"{num[0]:.4g} / ({' + '.join(terms)})"


def _pole(p: complex) -> str:
    return f"{p.real:.4g}{p.imag:+.4g}i" if p.imag else f"{p.real:.4g}"


def _num(v: float) -> str:
    return "never" if math.isinf(v) else f"{v:.2f}"


def _gains(path: Path) -> str:
    gf = load_gain_file(path)
    shown = {k: v for k, v in gf.gains.items() if not isinstance(v, dict)}
    return ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items())


def _requirements(spec: Spec, axis: str) -> str:
    req = spec.requirements(axis)
    return (f"rise < {req.rise_time:g} s, settling < {req.settling_time:g} s, overshoot ≤ {req.overshoot:g} %, "
            f"steady-state error ≤ {req.steady_state_error:g} %, |u| ≤ {req.u_max:g} PWM")  # fmt: skip
