"""`tune sweep` as one library call: plan, search the margin if asked, sweep chunk by chunk, and write the results.

Outputs in ``out``: ``samples.csv`` (:mod:`tuner.sweep.samples`; unless ``samples_csv`` is False),
``summary.json``, and the PNGs ``histograms-<file>.png``, ``worst-<file>.png`` per gain file and
``yield-vs-spread.png``. They are written as one set into a directory beside ``out`` that replaces it
whole once complete (:class:`tuner.outputs.DirectoryOutput`): an interrupted sweep leaves ``out`` as
it was, and a partial ``samples.csv`` never appears under that name. A previous set is replaced
only with ``force``; a directory holding anything else is refused.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from plant.errors import InputError
from plant.rig import AXES, Rig, load_rig
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.gainfile import load_gain_file
from tuner.judge.evaluator import gains_array
from tuner.judge.feedforward import law_profiles
from tuner.judge.metrics import METRICS, final_window_start
from tuner.judge.spec import Spec, load_spec
from tuner.outputs import DirectoryOutput
from tuner.sweep.engine import Engine, open_engine
from tuner.sweep.margin import MAX_SPREAD, Margin, bisection_steps, curve, find_margin
from tuner.sweep.plan import Design, Plan
from tuner.sweep.report import Tally
from tuner.sweep.robustness import robust_judge
from tuner.sweep.samples import SamplesWriter, estimated_size
from tuner.sweep.sampling import DISTRIBUTIONS, PARAMETERS, Distribution, Space
from tuner.sweep.sensor_floor import window_mean_spread
from tuner.sweep.simulate import ChunkResult, responses

__all__ = [
    "CURVE_SAMPLES",
    "DEFAULT_SPREAD",
    "DEFAULT_THRESHOLD",
    "MAX_SAMPLES",
    "SAMPLES_CSV_LIMIT",
    "SCHEMA",
    "SweepOptions",
    "SweepResult",
    "is_sweep_output",
    "parse_spread",
    "plan_sweep",
    "run_sweep",
    "sweep",
]

SCHEMA = "quadtune.sweep/1"
CURVE_SAMPLES = 2048
"""Scenarios per point of the yield-against-spread curve (the first ones of the sweep)."""
CURVE_SAMPLES_NONLINEAR = 256
"""The same on the nonlinear path, where each scenario costs some fifty times more."""
_CURVE_POINTS = 9
DEFAULT_SPREAD = 0.2
"""The default spread: the ±20 % of the paper's default uncertainty set (spec ``[robustness]``)."""
MAX_SAMPLES = 100_000_000
"""Most scenarios one sweep draws: 10⁸ rows of samples.csv are some 20 GB per gain file (about 25 min per file here)."""
DEFAULT_THRESHOLD = 0.99
"""The yield a file must keep unless told otherwise: below it the file fails the sweep (exit 1); a robustness
margin (``spread=None``) is the largest spread that keeps it. Not 100 %: a design that passes every vertex
of the uncertainty set can still miss on a few interior draws (the default pitch PID: 1 of 10,000 at ±20 %,
settling by a hair), and `make run` must not fail on that; one scenario in a hundred failing is a fact about
the design worth a non-zero exit."""
SAMPLES_CSV_LIMIT = 1_000_000_000
"""Largest samples.csv [bytes, estimated up front] a sweep writes without being told to (``samples_csv=True``)."""


@dataclass(frozen=True)
class SweepOptions:
    """How to sweep: see ``tune sweep --help``. ``spread=None`` searches each file's robustness margin.

    coupled: with ``nonlinear``, fly every file with the first file of each other axis closed-loop
    and stepped at the same time (:mod:`tuner.sweep.nonlinear`).
    """

    samples: int = 10_000
    spread: float | None = DEFAULT_SPREAD
    distribution: str = "uniform"
    seed: int = 0
    nonlinear: bool = False
    noise: bool = False
    threshold: float = DEFAULT_THRESHOLD  #: the yield each file must keep (and, with spread None, the margin's)
    workers: int = 1
    scheduler: str | None = None
    force: bool = False
    progress: bool = True
    coupled: bool = False
    samples_csv: bool | None = None
    """Write samples.csv: True always, False never, None when its estimated size is at most
    :data:`SAMPLES_CSV_LIMIT` (a larger one is refused up front, asking for True or False)."""


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did: the summary (as written to summary.json) and the files written."""

    summary: dict[str, Any]
    written: tuple[Path, ...]
    engine: str

    @property
    def failing(self) -> list[str]:
        """The files whose yield is below the threshold (``summary["threshold"]``): what makes `tune sweep` exit 1."""
        return [d["file"] for d in self.summary["designs"] if not d["pass"]]


def parse_spread(text: str) -> float | None:
    """``--spread``: a relative spread, or ``auto`` (None: search the margin)."""
    if text.strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        raise InputError("option", "--spread", text, "a relative spread such as 0.2, or auto") from None


def _check_options(o: SweepOptions) -> None:
    if not 1 <= o.samples <= MAX_SAMPLES:
        raise InputError(
            "option", "--samples", o.samples,
            f"a number of scenarios in [1, {MAX_SAMPLES:.0e}] (samples.csv holds about 200 bytes per scenario and file; "
            "split a larger sweep by --seed)",
        )  # fmt: skip
    if o.spread is not None and not 0.0 <= o.spread <= MAX_SPREAD:
        raise InputError("option", "--spread", o.spread, f"a relative spread in [0, {MAX_SPREAD}] or auto")
    if o.distribution not in DISTRIBUTIONS:
        raise InputError("option", "--distribution", o.distribution, " or ".join(DISTRIBUTIONS))
    if not 0.0 < o.threshold <= 1.0:
        raise InputError("option", "--threshold", o.threshold, "a yield in (0, 1], e.g. 0.99")
    if o.seed < 0:
        raise InputError("option", "--seed", o.seed, "an integer >= 0")
    if o.coupled and not o.nonlinear:
        raise InputError("option", "--coupled", True, "--nonlinear as well (coupled axes are flown on the 3-DoF rig simulator)")


def _writes_samples_csv(plan: Plan, o: SweepOptions) -> bool:
    """Whether samples.csv is written; refuses (before any work) one whose size was not asked for beyond the limit."""
    if o.samples_csv is not None:
        return o.samples_csv
    size = estimated_size(plan.designs, plan.samples)
    if size > SAMPLES_CSV_LIMIT:
        raise InputError(
            "option", "--samples", plan.samples,
            f"a sweep whose samples.csv stays under {SAMPLES_CSV_LIMIT / 1e9:g} GB (this one: about {size / 1e9:.3g} GB for "
            f"{plan.samples:,} scenarios x {len(plan.designs)} file(s)); pass --samples-csv to write it all the same, "
            "or --no-samples-csv for summary.json and the plots alone",
        )  # fmt: skip
    return True


def plan_sweep(gain_files: Sequence[Path], rig: Rig, spec: Spec, options: SweepOptions) -> Plan:
    """Load the gain files and build the plan; every problem is an :class:`InputError`."""
    _check_options(options)
    if not gain_files:
        raise InputError("option", "GAIN_FILE", [], "at least one gain file")
    names = [p.name for p in gain_files]
    designs = []
    for path in gain_files:
        gf = load_gain_file(path)
        if abs(gf.sample_time - rig.sample_time) > 1e-12:
            raise InputError(str(path), "sample_time", gf.sample_time, f"the rig's sample time {rig.sample_time} s")
        req = spec.requirements(gf.axis)
        model, tf = rig.nominal_model(gf.axis)
        space = Space(
            gf.axis, model, tf, rig.actuator(gf.axis), spec.robustness.delay, req.step,
            DEFAULT_SPREAD if options.spread is None else options.spread, _distribution(options.distribution),
        )  # fmt: skip
        label = path.name if names.count(path.name) == 1 else str(path)
        law = gf.servo()
        if isinstance(law, RobustFfGains):
            if options.noise or options.nonlinear:
                expected = "a law the linear noise-free sweep covers (robust-ff: without --noise and --nonlinear)"
                raise InputError(str(path), "controller", gf.controller, expected)
            designs.append(Design(label, str(path), gf.axis, gf.controller, np.full(6, np.nan), req, space, robust=law))
            continue
        if isinstance(law, MpcGains):
            designs.append(Design(label, str(path), gf.axis, gf.controller, np.full(6, np.nan), req, space, mpc=law))
            continue
        n = round(req.horizon / rig.sample_time) + 1
        profile = law_profiles([law], n)[0] if isinstance(law, ModelFollowingGains) else None
        designs.append(Design(label, str(path), gf.axis, gf.controller, gains_array([law])[0], req, space, profile=profile))
    if options.coupled:
        designs = _with_partners(designs)
    noise = None
    if options.noise:
        from tuner.sweep.imu_noise import noise_of

        noise = noise_of(rig)
    nonlinear = None
    if options.nonlinear:
        from plant.simulator import sim_params

        nonlinear = sim_params(rig)
    return Plan(tuple(designs), options.samples, options.seed, rig.sample_time, noise, nonlinear, options.coupled)


def _with_partners(designs: list[Design]) -> list[Design]:
    """Each design with, as partners, the first design given for each other axis (in AXES order)."""
    first: dict[str, Design] = {}
    for d in designs:
        first.setdefault(d.axis, d)
    return [dataclasses.replace(d, partners=tuple(first[a] for a in AXES if a != d.axis and a in first)) for d in designs]


def _distribution(name: str) -> Distribution:
    return "normal" if name == "normal" else "uniform"


def _stems(plan: Plan) -> list[str]:
    stems = [Path(d.label).stem for d in plan.designs]
    return [s if stems.count(s) == 1 else f"{s}-{i}" for i, s in enumerate(stems)]


def is_sweep_output(name: str) -> bool:
    """Whether ``name`` is a file `tune sweep` writes in its ``--out`` directory (which it replaces whole)."""
    return name in ("samples.csv", "summary.json", "yield-vs-spread.png") or (
        name.endswith(".png") and name.startswith(("histograms-", "worst-"))
    )


def sweep(
    plan: Plan, engine: Engine, writer: SamplesWriter | None = None, on_chunk: Callable[[int], None] | None = None
) -> list[Tally]:
    """Run every chunk of ``plan`` on ``engine`` in order, tallying each design and writing rows to ``writer``."""
    tallies = [Tally(d, robust_judge(d, plan)) for d in plan.designs]  # the step's requirements and the robustness ones
    for chunk in engine.map(plan, plan.chunks()):
        flags = [t.update(chunk.start, chunk.params[i], chunk.metrics[i], _robust(chunk, i)) for i, t in enumerate(tallies)]
        if writer is not None:
            writer.write(chunk.start, chunk.params, chunk.metrics, flags)
        if on_chunk is not None:
            on_chunk((chunk.stop - chunk.start) * len(plan.designs))
    return tallies


def _robust(chunk: ChunkResult, i: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Design ``i``'s robustness values and relative margins if the chunk judged them."""
    return None if chunk.robust is None else chunk.robust[i]


class _Rate(ProgressColumn):
    """Scenarios per second."""

    def render(self, task: Task) -> Text:
        return Text(f"{task.speed:,.0f} scenarios/s" if task.speed else "", style="progress.data.speed")


@contextlib.contextmanager
def _progress(enabled: bool) -> Iterator[Progress]:
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _Rate(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    console = Console(stderr=True)  # on stderr, and only on a terminal: a log of a piped run holds no bar frames
    with Progress(*columns, console=console, disable=not (enabled and console.is_terminal)) as bar:
        yield bar


def _curve_spreads(plan: Plan, margins: Sequence[Margin | None]) -> np.ndarray:
    found = [m.spread for m in margins if m is not None]
    reach = 1.5 * max(found) if found else 2.0 * max(d.space.spread for d in plan.designs)
    return _decimal(np.linspace(0.0, min(MAX_SPREAD, max(0.1, reach)), _CURVE_POINTS))


def _decimal(spreads: np.ndarray) -> np.ndarray:
    """The curve's spreads rounded to :data:`_SPREAD_DECIMALS` decimals before they are simulated, so that the spread
    judged is the one summary.json writes: 0.15, not linspace's 0.15000000000000002 (issue 23)."""
    return np.round(spreads, _SPREAD_DECIMALS)


_SPREAD_DECIMALS = 10
"""Decimals of a yield curve's spreads (fractions): far finer than any spread a rig's data can tell apart."""


def _extended_curve(
    plan: Plan, spreads: np.ndarray, samples: int, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """The yield curve on ``spreads``, extended (doubling its reach, up to :data:`MAX_SPREAD`) while every design still
    meets ``threshold`` at its largest spread: a curve at 100 % everywhere says nothing of where the yield falls."""
    yields = curve(plan, spreads, samples)
    while yields[-1].min() >= threshold and spreads[-1] < MAX_SPREAD:
        step = spreads[1] - spreads[0]
        more = _decimal(np.arange(spreads[-1] + step, min(MAX_SPREAD, 2.0 * spreads[-1]) + 1e-12, step))
        if more.size == 0 or more[-1] < min(MAX_SPREAD, 2.0 * spreads[-1]) - 1e-12:
            more = np.append(more, min(MAX_SPREAD, 2.0 * spreads[-1]))
        spreads, yields = np.concatenate((spreads, more)), np.concatenate((yields, curve(plan, more, samples)))
    return spreads, yields


def _worst_cases(tally: Tally) -> tuple[list[int], list[str]]:
    """Scenario numbers worth re-simulating for the picture: the worst overall, then the worst of each metric."""
    picks = [(tally.worst.scenario, f"worst: {tally.worst.binding} (#{tally.worst.scenario})")]
    for name, w in zip(METRICS, tally.worst_each, strict=True):
        if w.scenario >= 0 and all(w.scenario != s for s, _ in picks):
            picks.append((w.scenario, f"largest {name} (#{w.scenario})"))
    picks = [p for p in picks if p[0] >= 0]
    return [s for s, _ in picks], [label for _, label in picks]


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    return value


def run_sweep(
    gain_files: Sequence[Path],
    out: Path = Path("sweep"),
    rig: str | Path = "paper",
    spec: Path | None = None,
    options: SweepOptions | None = None,
) -> SweepResult:
    """Sweep ``gain_files`` over scenarios drawn around ``rig``'s nominal models, judged by ``spec``; write to ``out``."""
    o = options or SweepOptions()
    the_rig, the_spec = load_rig(rig), load_spec(spec)
    plan = plan_sweep(gain_files, the_rig, the_spec, o)
    target = DirectoryOutput(out, force=o.force, ours=is_sweep_output, command="tune sweep")
    write_csv = _writes_samples_csv(plan, o)
    margins: list[Margin | None] = [None] * len(plan.designs)
    with open_engine(o.workers, o.scheduler) as engine, _progress(o.progress) as bar:
        if o.spread is None:
            for i, d in enumerate(plan.designs):
                task = bar.add_task(f"margin {d.label}", total=bisection_steps() * plan.samples)
                margins[i] = m = find_margin(plan, i, o.threshold, engine, functools.partial(bar.advance, task))
                bar.update(task, completed=bisection_steps() * plan.samples)
                plan = _with_spread(plan, i, m.spread)
        with target.staged() as stage:
            task = bar.add_task("sweep", total=plan.samples * len(plan.designs))
            with SamplesWriter(stage / "samples.csv", plan.designs) if write_csv else contextlib.nullcontext() as writer:
                tallies = sweep(plan, engine, writer, functools.partial(bar.advance, task))
            spreads = _curve_spreads(plan, margins)
            engine_name = engine.name
            n_curve = min(plan.samples, CURVE_SAMPLES if plan.nonlinear is None else CURVE_SAMPLES_NONLINEAR)
            task = bar.add_task("yield vs spread", total=None)
            spreads, yields = _extended_curve(plan, spreads, n_curve, o.threshold)
            bar.update(task, total=1, completed=1)
            summary = _summary(the_rig, the_spec, plan, o, tallies, margins, spreads, yields, n_curve, write_csv)
            names = [p.name for p in _plots(plan, tallies, margins, spreads, yields, o.threshold, stage)]
            (stage / "summary.json").write_text(json.dumps(_json_ready(summary), indent=2, allow_nan=False) + "\n")
    written = [out / n for n in (["samples.csv"] if write_csv else []) + names + ["summary.json"]]
    return SweepResult(summary, tuple(written), engine_name)


def _with_spread(plan: Plan, index: int, spread: float) -> Plan:
    designs = list(plan.designs)
    designs[index] = plan.only(index, spread=spread).designs[0]
    return dataclasses.replace(plan, designs=tuple(designs))


def _plots(
    plan: Plan,
    tallies: list[Tally],
    margins: Sequence[Margin | None],
    spreads: np.ndarray,
    yields: np.ndarray,
    threshold: float,
    out: Path,
) -> list[Path]:
    from tuner.sweep.plots import plot_histograms, plot_worst, plot_yield_curve

    written = []
    for i, (tally, stem) in enumerate(zip(tallies, _stems(plan), strict=True)):
        written.append(plot_histograms(tally, out / f"histograms-{stem}.png"))
        indices, labels = _worst_cases(tally)
        t, y, u, draws = responses(plan, i, indices)
        written.append(plot_worst(tally, t, y, u, draws.step, labels, out / f"worst-{stem}.png"))
    labels = [d.label for d in plan.designs]
    written.append(
        plot_yield_curve(
            spreads, yields, labels, threshold, [m.spread if m else None for m in margins], out / "yield-vs-spread.png"
        )
    )
    return written


def _summary(
    rig: Rig, spec: Spec, plan: Plan, o: SweepOptions, tallies: list[Tally], margins: Sequence[Margin | None],
    spreads: np.ndarray, yields: np.ndarray, n_curve: int, samples_csv: bool,
) -> dict[str, Any]:  # fmt: skip
    designs = []
    for i, tally in enumerate(tallies):
        s = tally.summary()
        s["worst"]["label"] = _label(plan, i, tally.worst.scenario)
        m = margins[i]
        if m is not None:
            s["margin"] = {
                "spread": m.spread,
                "threshold": m.threshold,
                "yield": m.yield_at,
                "bounded": m.bounded,
                "trace": [list(p) for p in m.trace],
            }
        s["yield_curve"] = [float(v) for v in yields[:, i]]
        s["pass"] = bool(tally.yield_ >= o.threshold)  # a file fails the sweep when its yield is below the threshold
        if plan.noise is not None:
            s["sensor_floor"] = _sensor_floor(plan, plan.designs[i])
        if plan.coupled:
            s["partners"] = {p.axis: {"file": p.label, "path": p.path} for p in plan.designs[i].partners}
        designs.append(s)
    return {
        "schema": SCHEMA,
        "rig": {"name": rig.name, "source": rig.source, "sha256": rig.sha256},
        "spec": spec.source,
        "mode": _mode(plan),
        "noise": None if plan.noise is None else dataclasses.asdict(plan.noise),
        "samples": plan.samples,
        "seed": plan.seed,
        "distribution": o.distribution,
        "spread": "auto" if o.spread is None else o.spread,
        "threshold": o.threshold,
        "parameters": list(PARAMETERS),
        "curve": {"spreads": [float(s) for s in spreads], "samples": n_curve},
        "designs": designs,
        "samples_csv": "samples.csv" if samples_csv else None,
        "null_means": "a metric that never happened: the response never rose or never settled (inf)",
    }


def _sensor_floor(plan: Plan, design: Design) -> dict[str, float]:
    """The steady-state error [%] one standard deviation of the IMU noise gives by itself on the design's nominal step
    (:mod:`tuner.sweep.sensor_floor`), and the requirement's limit [%] it is to be read against."""
    assert plan.noise is not None
    n = round(design.requirements.horizon / plan.sample_time) + 1
    window = n - final_window_start(np.arange(n, dtype=np.float64) * plan.sample_time)
    spread = window_mean_spread(plan.noise, design.axis, plan.sample_time, window)
    return {
        "steady_state_error": 100.0 * spread / abs(design.space.step),
        "limit": float(design.requirements.steady_state_error),
    }


def _mode(plan: Plan) -> str:
    """``linear``, ``nonlinear``, or ``coupled nonlinear`` (which the printed table's title repeats)."""
    if plan.nonlinear is None:
        return "linear"
    return "coupled nonlinear" if plan.coupled else "nonlinear"


def _label(plan: Plan, design: int, scenario: int) -> str:
    if scenario < 0:
        return ""
    from tuner.sweep.sampling import draw

    d = plan.designs[design]
    return f"scenario {scenario}: " + draw(d.space, plan.seed, scenario, scenario + 1).describe(0, d.space)
