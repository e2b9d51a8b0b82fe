"""Sweep engines: in-process, local processes and a dask LocalCluster give the same samples and results; memory stays flat."""

from __future__ import annotations

import re
import tracemalloc
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from distributed import LocalCluster

from plant.errors import InputError
from plant.rig import load_rig
from tuner.judge.spec import load_spec
from tuner.sweep.engine import DaskCluster, InProcess, LocalProcesses, open_engine
from tuner.sweep.plan import CHUNK, Plan
from tuner.sweep.run import SweepOptions, plan_sweep, run_sweep, sweep
from tuner.sweep.samples import SamplesWriter
from tuner.sweep.simulate import simulate_chunk

RIG = load_rig("paper")
SPEC = load_spec()
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
FILES = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pi-yaw.json"]
SAMPLES = CHUNK + 700  # two chunks, the second partial


def plan() -> Plan:
    return plan_sweep(FILES, RIG, SPEC, SweepOptions(samples=SAMPLES, spread=0.3, seed=3))


def results(engine: InProcess | LocalProcesses | DaskCluster) -> list[np.ndarray]:
    p = plan()
    chunks = list(engine.map(p, p.chunks()))
    assert [(c.start, c.stop) for c in chunks] == p.chunks()
    return [np.concatenate([np.hstack([c.params[i], c.metrics[i]]) for c in chunks]) for i in range(len(FILES))]


@pytest.fixture(scope="module")
def reference() -> list[np.ndarray]:
    return results(InProcess())


def test_dask_local_cluster_gives_the_same_results_sample_for_sample(reference: list[np.ndarray], tmp_path: Path) -> None:
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with DaskCluster(cluster.scheduler_address) as engine:
            got = results(engine)
        options = SweepOptions(samples=1000, spread=0.3, seed=3, progress=False, scheduler=cluster.scheduler_address)
        on_dask = run_sweep(FILES, tmp_path / "dask", options=options)
    for a, b in zip(reference, got, strict=True):
        np.testing.assert_array_equal(a, b)
    here = run_sweep(FILES, tmp_path / "here", options=SweepOptions(samples=1000, spread=0.3, seed=3, progress=False))
    assert (tmp_path / "dask" / "samples.csv").read_bytes() == (tmp_path / "here" / "samples.csv").read_bytes()
    assert on_dask.summary["designs"] == here.summary["designs"]
    assert on_dask.engine.startswith("dask scheduler tcp://")


def test_local_processes_give_the_same_results_sample_for_sample(reference: list[np.ndarray]) -> None:
    with LocalProcesses(2) as engine:
        got = results(engine)
    for a, b in zip(reference, got, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_scenario_scores_the_same_whatever_chunk_it_falls_in() -> None:
    p = plan()
    whole = simulate_chunk(p, 0, 3000)
    parts = [simulate_chunk(p, a, b) for a, b in ((0, 1), (1, 1100), (1100, 3000))]
    for i in range(len(FILES)):
        np.testing.assert_array_equal(whole.metrics[i], np.concatenate([c.metrics[i] for c in parts]))
        np.testing.assert_array_equal(whole.params[i], np.concatenate([c.params[i] for c in parts]))


def _peak_bytes(samples: int, out: Path) -> int:
    p = plan_sweep(FILES[:1], RIG, SPEC, SweepOptions(samples=samples, spread=0.3))
    tracemalloc.start()
    with SamplesWriter(out, p.designs) as writer:
        sweep(p, InProcess(), writer)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_memory_stays_flat_as_the_number_of_scenarios_grows(tmp_path: Path) -> None:
    """Twice the scenarios, the same peak: chunks are scored, tallied, written and dropped (one kept would double it)."""
    _peak_bytes(100, tmp_path / "warm.csv")  # compile and cache before measuring
    small = _peak_bytes(CHUNK, tmp_path / "small.csv")
    large = _peak_bytes(2 * CHUNK, tmp_path / "large.csv")
    assert large < 1.1 * small


def test_engine_options_are_checked() -> None:
    with pytest.raises(InputError, match="workers = 0"):
        open_engine(0)
    with pytest.raises(InputError, match="not both"):
        open_engine(2, "tcp://127.0.0.1:8786")
    with pytest.raises(InputError, match=re.escape("scheduler = 'tcp://127.0.0.1:9'")):
        DaskCluster("tcp://127.0.0.1:9", timeout=0.5)
