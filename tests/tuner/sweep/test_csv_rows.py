"""samples.csv's compiled row formatter writes exactly what Python's ``%.10g`` and ``%d`` write."""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path

import numpy as np

from plant.rig import load_rig
from tuner.judge.metrics import METRICS
from tuner.judge.spec import load_spec
from tuner.sweep.csv_rows import EMPTY, FLOAT, INT, format_rows, hard_cells
from tuner.sweep.report import Tally
from tuner.sweep.robustness import robust_judge
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.samples import HEADER, SamplesWriter
from tuner.sweep.simulate import simulate_chunk

EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def _values() -> np.ndarray:
    rng = np.random.default_rng(20261224)
    powers = 10.0 ** np.arange(-20, 21)
    specials = [0.0, -0.0, np.inf, -np.inf, np.nan, 0.5, 1e-4, 1e-5, 9.9999999995, 9.99999999949, 1e10, 1e-13, 0.1, 0.3]
    ties = [1.0009765625, 2.0009765625, 1.0000152587890625 * 1e3, 0.0001220703125]  # exact binary values at a tie
    return np.concatenate([
        rng.uniform(0.5, 1.5, 20_000), 10.0 ** rng.uniform(-20, 15, 20_000), -(10.0 ** rng.uniform(-15, 12, 5_000)),
        np.array(specials + ties), powers, np.nextafter(powers, 0.0), np.nextafter(powers, np.inf),
    ])  # fmt: skip


def test_every_float_is_formatted_as_python_formats_it() -> None:
    values = _values()
    text = format_rows([b"f,"], [values[:, None]], [np.array([FLOAT])]).decode()
    assert text.splitlines() == ["f," + format(v, ".10g") for v in values]


def test_the_fast_path_takes_the_ordinary_values_and_leaves_ties_to_python() -> None:
    ordinary = np.random.default_rng(1).uniform(1e-3, 1e3, 1000)[:, None]
    assert not hard_cells(ordinary, np.array([FLOAT])).any()
    assert hard_cells(np.array([[1.0009765625], [1e12], [1e-15]]), np.array([FLOAT])).all()


def test_ints_empties_and_several_designs_per_scenario_in_order() -> None:
    a = np.array([[0.0, 1.5, -3.0], [12345678.0, 0.25, 7.0]])
    b = np.array([[1.0, np.inf, 0.0], [2.0, 1e-7, 1.0]])
    text = format_rows([b"a,x,", b'"b,c",y,'], [a, b], [np.array([INT, FLOAT, INT]), np.array([INT, FLOAT, EMPTY])])
    assert text.decode() == 'a,x,0,1.5,-3\n"b,c",y,1,inf,\na,x,12345678,0.25,7\n"b,c",y,2,1e-07,\n'


def _reference_row(label: str, axis: str, order: int, index: int, p: np.ndarray, m: np.ndarray, ok: np.ndarray) -> str:
    """A row as the module docstring of tuner.sweep.samples describes it, with Python's own formatting."""

    def g(v: float) -> str:
        return format(float(v), ".10g")  # Python's "%.10g"

    model = [g(p[0]), g(p[1]), g(p[2]), ""] if order == 2 else [g(p[0]), "", "", g(p[2])]
    judged = ok.size > len(METRICS)
    cells = [
        str(index), *model, g(p[3]), g(p[4]), str(int(p[5])), g(p[6]), *(g(v) for v in m),
        *(str(int(v)) for v in ok[: len(METRICS)]), str(int(ok[len(METRICS) :].all())) if judged else "", str(int(ok.all())),
    ]  # fmt: skip
    return ",".join([label, axis, *cells])


def test_samples_csv_of_a_chunk_is_the_rows_python_formatting_writes(tmp_path: Path) -> None:
    files = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pi-yaw.json"]
    plan = plan_sweep(files, load_rig("paper"), load_spec(), SweepOptions(samples=3000, spread=0.45, seed=5))
    chunk = simulate_chunk(plan, 0, 3000)
    robust = chunk.robust or (None,) * len(plan.designs)
    tallies = [Tally(d, robust_judge(d, plan)) for d in plan.designs]
    flags = [t.update(0, chunk.params[i], chunk.metrics[i], robust[i]) for i, t in enumerate(tallies)]
    with SamplesWriter(tmp_path / "samples.csv", plan.designs) as writer:
        writer.write(0, chunk.params, chunk.metrics, flags)
    lines = (tmp_path / "samples.csv").read_text().splitlines()
    assert lines[0] == ",".join(HEADER)
    expected = [
        _reference_row(d.label, d.axis, d.space.plant.order, j, chunk.params[i][j], chunk.metrics[i][j], flags[i][j])
        for j in range(3000) for i, d in enumerate(plan.designs)
    ]  # fmt: skip
    assert lines[1:] == expected
    assert {r["pass"] for r in csv.DictReader(lines)} == {"0", "1"}  # the spread makes some fail: both flags written
