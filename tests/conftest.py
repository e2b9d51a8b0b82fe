"""Shared fixtures (one run of the default `tune design` job, for the design and spec tests) and the hypothesis profiles.

Hypothesis profiles: with the ``CI`` environment variable set (``.ci/run`` sets it), the ``ci``
profile: derandomised (the same examples on every run, so a CI run never fails on a draw no
earlier run saw), a fixed example budget and no per-example deadline (a busy runner is slow, not
wrong). Without it, the ``dev`` profile: random examples, so local runs keep exploring; a failure
found there is replayed from the local example database.
"""

from __future__ import annotations

import json
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the `tune` CLI does: small matrices, no BLAS threads

import signal
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from support import exclusive, run_tune

# A script that starts the suite in the background (`.ci/run &`, a runner's shell) hands it SIGINT
# ignored, and an ignored signal stays ignored across exec: every `tune` the Ctrl-C tests start would
# then ignore their SIGINT, and a test waiting for it to stop would wait for ever. A Python handler is
# reset to the default on exec, so installing Python's own here gives each child the Ctrl-C a user's
# terminal gives it.
signal.signal(signal.SIGINT, signal.default_int_handler)

settings.register_profile(
    "ci", derandomize=True, max_examples=100, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def default_design(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """`tune design` with no options but --out, on the embedded paper rig: (output dir, completed process).

    Run once per test run: under pytest-xdist (``make test``), the first worker that asks runs it into the
    run's shared temporary directory while the others wait on a lock, then all read it (tests copy what they edit).
    """
    if worker_id == "master":  # no xdist: this process is the whole run
        out = tmp_path_factory.mktemp("design") / "gains"
        return out, run_tune("design", "--out", str(out))
    shared = tmp_path_factory.getbasetemp().parent / "default-design"  # the run's directory, above each worker's
    out, done = shared / "gains", shared / "process.json"
    with exclusive(shared.parent / "default-design.lock"):
        if not done.exists():
            proc = run_tune("design", "--out", str(out))
            done.write_text(json.dumps({"args": proc.args, "returncode": proc.returncode, "stdout": proc.stdout,
                                        "stderr": proc.stderr}))  # fmt: skip
    record = json.loads(done.read_text())
    return out, subprocess.CompletedProcess(record["args"], record["returncode"], record["stdout"], record["stderr"])


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Name every real-time test that needed more than one attempt, and why (tests/realtime_runs.py, issue 20)."""
    from realtime_runs import summary_lines

    lines = summary_lines()
    if lines:
        terminalreporter.section("real-time runs retried (the machine held an attempt up)")
        for line in lines:
            terminalreporter.write_line(line)
