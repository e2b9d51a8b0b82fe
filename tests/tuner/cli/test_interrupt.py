"""Ctrl-C (a real SIGINT to a `tune` subprocess) and SIGTERM: every command exits 130 (143) with one line saying what was kept.

The signal is sent once the command is where the test wants it: writing its outputs (the hidden
staging directory beside the target has appeared), in the middle of a rig run (the partial log
holds a ``run`` row), or blocked reading its rig file (a named pipe that the test opens and never
writes). What is on disk is then checked from outside.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from plant.rig import load_rig
from runtime.runlog import read_log
from tuner.gainfile import load_gain_file, write_gain_file
from tuner.judge.assess import assess
from tuner.judge.spec import load_spec

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "tuner" / "examples"
POLL = 0.005  # [s]: the signal follows the awaited state within a few ms; each write phase lasts far longer


def _start(*args: str | Path, cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    return subprocess.Popen(
        [sys.executable, "-m", "tuner", *map(str, args)],
        cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


_HOLD_BEFORE_SWAP = """
import os, pathlib, runpy, sys, time
import tuner.outputs as outputs
marker = pathlib.Path(os.environ["QUADTUNE_TEST_HELD"])
swap = outputs.DirectoryOutput._swap
def held(self, partial, real):
    marker.touch()  # the whole set is staged and not yet swapped in: the test signals now
    time.sleep(300)
    swap(self, partial, real)
outputs.DirectoryOutput._swap = held
sys.argv[0] = "tune"
runpy.run_module("tuner", run_name="__main__", alter_sys=True)
"""
"""The `tune` CLI, unchanged but for a pause between staging a directory and swapping it in.

A signal sent once the staging directory appears could land after a fast command (a --nominal
design writes its set in well under a second) had already swapped it in and exited: on a loaded
machine the test saw exit 1. Holding the command there makes the interrupt land while writing, every time.
"""


def _start_held(*args: str | Path, cwd: Path, marker: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "QUADTUNE_TEST_HELD": str(marker)}
    return subprocess.Popen(
        [sys.executable, "-c", _HOLD_BEFORE_SWAP, *map(str, args)],
        cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _await(proc: subprocess.Popen[str], ready: object, what: str, timeout: float = 300.0) -> None:
    """Poll ``ready()`` until it holds; fail (with the command's output) if the command ends first."""
    assert callable(ready)
    give_up = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended (exit {proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() > give_up:
            proc.kill()
            pytest.fail(f"no {what} within {timeout} s")
        time.sleep(POLL)


def _signal(proc: subprocess.Popen[str], signum: int = signal.SIGINT) -> tuple[int, str, str]:
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, out, err


def _staging(parent: Path, name: str) -> list[Path]:
    """The hidden staging (or set-aside) copies of ``name`` in ``parent``."""
    return sorted(parent.glob(f".{name}.*"))


def _contents(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def _one_line(err: str) -> str:
    """The one line `tune` printed on stderr (a progress bar's last frame may precede it off a terminal: section 5's)."""
    lines = [line for line in err.splitlines() if line.startswith("tune:") or "Error" in line or "Traceback" in line]
    assert len(lines) == 1 and lines[0] == err.rstrip("\n").splitlines()[-1], err
    return lines[0]


# ---------------------------------------------------------------------- directories of outputs


def _old_design_set(out: Path) -> dict[str, bytes]:
    """A previous `tune design` set, written by hand: the names tune design writes, with contents it never would."""
    out.mkdir()
    for name in ("yaw-pi.json", "pitch-pid.json", "yaw.png", "summary.md"):
        (out / name).write_text(f"old {name}\n")
    (out / "recommended.txt").write_text("yaw-pi.json\n")
    return _contents(out)


DESIGN = ("design", "--axis", "yaw", "--controller", "pi", "--nominal")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_design_interrupted_while_writing_keeps_the_previous_set(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory, signum: int
) -> None:
    out = tmp_path / "gains"
    before = _old_design_set(out)
    marker = tmp_path_factory.mktemp("held") / "staged"
    proc = _start_held(*DESIGN, "--out", "gains", "--force", cwd=tmp_path, marker=marker)
    _await(proc, marker.exists, "the staged set")
    assert _staging(tmp_path, "gains")
    code, _, err = _signal(proc, signum)
    assert code == 128 + signum
    assert _one_line(err) == "tune: interrupted: nothing written; gains/ still holds the previous set"
    assert _contents(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["gains"]


def test_design_replaces_the_whole_set_once_complete(tmp_path: Path) -> None:
    out = tmp_path / "gains"
    _old_design_set(out)
    done = subprocess.run(
        [sys.executable, "-m", "tuner", *DESIGN, "--out", "gains", "--force"],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode in (0, 1), done.stderr
    # the new set alone: the old pitch-pid.json, which this run does not write, went with the old set
    assert sorted(p.name for p in out.iterdir()) == [
        "recommended.txt", "summary.md", "yaw-disturbance.png", "yaw-loop.png", "yaw-pi.json", "yaw.png"
    ]  # fmt: skip
    assert json.loads((out / "yaw-pi.json").read_text())["axis"] == "yaw"
    assert (out / "yaw.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gains"]


def test_design_interrupted_into_a_new_directory_creates_nothing(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    marker = tmp_path_factory.mktemp("held") / "staged"
    proc = _start_held(*DESIGN, "--out", "new/gains", cwd=tmp_path, marker=marker)
    _await(proc, marker.exists, "the staged set")
    assert _staging(tmp_path / "new", "gains")
    code, _, err = _signal(proc)
    assert code == 130
    assert _one_line(err) == "tune: interrupted: nothing written; new/gains/ not created"
    assert list(tmp_path.iterdir()) == []  # not even the parent made for it


def test_sweep_interrupted_while_writing_samples_keeps_the_previous_set(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    out.mkdir()
    for name in ("samples.csv", "summary.json", "yield-vs-spread.png"):
        (out / name).write_text(f"old {name}\n")
    before = _contents(out)

    def writing() -> bool:
        return any(p.stat().st_size > 10_000 for s in _staging(tmp_path, "sweep") for p in s.glob("samples.csv"))

    proc = _start("sweep", EXAMPLES / "paper-pi-yaw.json", "--samples", "1000000", "--out", "sweep", "--force", cwd=tmp_path)
    _await(proc, writing, "rows in the staged samples.csv")
    code, _, err = _signal(proc)
    assert code == 130
    assert _one_line(err) == "tune: interrupted: nothing written; sweep/ still holds the previous set"
    assert _contents(out) == before
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == sorted(
        ["sweep", *(f"sweep/{n}" for n in before)]
    )  # no partial samples.csv anywhere, under any name


# ---------------------------------------------------------------------- a rig run


@pytest.fixture(scope="module")
def yaw_gains(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's yaw PI as the tuner writes a gain file for the paper rig (its prediction, the rig's hash)."""
    rig = load_rig("paper")
    gf = load_gain_file(EXAMPLES / "paper-pi-yaw.json")
    extra = {
        **gf.extra,
        "rig": {"name": rig.name, "sha256": rig.sha256},
        "predicted": assess(gf.servo(), rig, "yaw", load_spec(None)).predicted(),
    }
    path = tmp_path_factory.mktemp("gains") / "yaw-pi.json"
    return write_gain_file(path, dataclasses.replace(gf, extra=extra))


def _running(log: Path) -> bool:
    partial = log.with_name(log.name + ".partial")
    return partial.exists() and ",run," in partial.read_text()


def test_deploy_interrupted_stops_safely_keeps_the_log_and_exits_130(yaw_gains: Path, tmp_path: Path) -> None:
    proc = _start("deploy", yaw_gains, "--sim", "--duration", "3600", "--log", "run.csv", cwd=tmp_path)
    _await(proc, lambda: _running(tmp_path / "run.csv"), "a run row in run.csv.partial")
    code, out, err = _signal(proc)
    assert code == 130
    assert _one_line(err) == "tune: interrupted: wrote run.csv; run 1 was stopped safely (motors to idle, then off)"
    assert "FAULT interrupt" in out
    rows = read_log(tmp_path / "run.csv")
    phases = list(dict.fromkeys(rows["phase"]))
    assert phases[phases.index("run") :] == ["run", "stopping", "disarming", "disarmed"]  # the whole run, to the safe stop
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_a_killed_deploy_leaves_its_partial_log_which_no_later_run_replaces(yaw_gains: Path, tmp_path: Path) -> None:
    proc = _start("deploy", yaw_gains, "--sim", "--duration", "3600", "--log", "run.csv", cwd=tmp_path)
    _await(proc, lambda: _running(tmp_path / "run.csv"), "a run row in run.csv.partial")
    proc.kill()  # SIGKILL: no handler runs
    proc.communicate(timeout=60)
    partial = tmp_path / "run.csv.partial"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv.partial"]  # never a partial log under the log's name
    assert "run" in set(read_log(partial)["phase"])  # the rows up to the kill: data
    kept = partial.read_bytes()
    again = _start("deploy", yaw_gains, "--sim", "--duration", "1", "--log", "run.csv", "--overwrite", cwd=tmp_path)
    _, err = again.communicate(timeout=120)
    assert again.returncode == 2
    assert _one_line(err).startswith("tune: error: run.csv.partial: expected no partial log")
    assert partial.read_bytes() == kept and not (tmp_path / "run.csv").exists()


# ---------------------------------------------------------------------- before anything is written


@contextlib.contextmanager
def _held_open(fifo: Path, proc: subprocess.Popen[str]) -> Iterator[None]:
    """Wait until ``proc`` opens the named pipe ``fifo`` for reading; hold the writing end open, never writing."""
    fd = -1

    def opened() -> bool:
        nonlocal fd
        try:
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # succeeds once a reader has it open
        except OSError as exc:
            if exc.errno != errno.ENXIO:
                raise
            return False
        return True

    try:
        _await(proc, opened, f"the command reading {fifo.name}", timeout=120)
        time.sleep(0.05)  # from open() into read(), where it blocks
        yield
    finally:
        if fd >= 0:
            os.close(fd)


@pytest.mark.parametrize(
    "args",
    [
        ["design", "--out", "gains"],
        ["sweep", str(EXAMPLES / "paper-pi-yaw.json"), "--out", "sweep"],
        ["evaluate", str(EXAMPLES)],
        ["excite", "--axis", "pitch", "--out", "p.csv"],
        ["identify", "run.csv", "--axis", "pitch", "--write", "r.toml"],
        ["deploy", str(EXAMPLES / "paper-pi-yaw.json"), "--sim"],
        ["virtual-rig"],
    ],
    ids=lambda a: a[0],
)
def test_every_command_interrupted_before_it_writes_says_so_and_exits_130(tmp_path: Path, args: list[str]) -> None:
    fifo = tmp_path / "rig.toml"
    os.mkfifo(fifo)
    proc = _start(*args, "--rig", fifo, cwd=tmp_path)
    with _held_open(fifo, proc):
        code, _, err = _signal(proc)
    assert code == 130, err
    assert _one_line(err) == "tune: interrupted: nothing written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.toml"]


def test_the_virtual_rig_stopped_by_ctrl_c_says_so_and_exits_130(tmp_path: Path) -> None:
    proc = _start("virtual-rig", cwd=tmp_path)
    assert proc.stdout is not None
    port = proc.stdout.readline().strip()
    assert port.startswith("/dev/")
    code, _, err = _signal(proc)
    assert code == 130
    assert _one_line(err) == f"tune: interrupted: nothing written; the virtual rig on {port} stopped"
