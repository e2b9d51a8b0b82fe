"""The firmware's host build: compiled once per run with the system cc (`make`), started behind a pty per test."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from hil_support import BUILD, ROOT, Hil, real_time_priority

from plant.rig import Rig, load_rig
from support import exclusive, write_paper_designs


@pytest.fixture(scope="session")
def firmware_build() -> Path:
    """firmware/build, with the C unit tests and the HIL program built from the current sources."""
    targets = ["firmware/build/test_core", "firmware/build/hil"]
    with exclusive(BUILD.parent / ".build.lock"):  # pytest-xdist workers: one make at a time, the next finds it built
        proc = subprocess.run(["make", "-s", *targets], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return BUILD


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


@pytest.fixture(scope="module")
def gains(rig: Rig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's passing designs as the tuner writes gain files (predicted block, rig name and hash, spec)."""
    return write_paper_designs(tmp_path_factory.mktemp("gains"), rig)


def plant_args(rig: Rig) -> list[str]:
    """The HIL's plant options from the rig file: the same models the predictions were made on."""
    p = rig.params
    pitch = rig.nominal_model("pitch")[1]
    roll = rig.nominal_model("roll")[1]
    yaw = rig.nominal_model("yaw")[1]

    def csv_of(*values: float) -> str:
        return ",".join(repr(float(v)) for v in values)

    return [
        "--pitch", csv_of(pitch.gain, pitch.den[1], pitch.den[2]),
        "--roll", csv_of(roll.gain, roll.den[1], roll.den[2]),
        "--yaw", csv_of(yaw.gain, yaw.den[1]),
        "--arm", repr(p.arm), "--arm-angle", repr(p.arm_angle),
        "--thrust", csv_of(rig.thrust.gain, rig.thrust.tau), "--torque", csv_of(rig.torque.gain, rig.torque.tau),
    ]  # fmt: skip


@pytest.fixture
def start_hil(firmware_build: Path, rig: Rig, tmp_path: Path) -> Iterator[object]:
    """``start_hil(*options)`` starts the HIL program on the paper rig (seeded noise); each is stopped after the test."""
    started: list[Hil] = []

    def start(*options: str) -> Hil:
        log = tmp_path / f"hil-{len(started)}.csv"
        cmd = [str(firmware_build / "hil"), "--seed", "1", "--log", str(log), *plant_args(rig), *options]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=real_time_priority)
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), proc.stderr.read() if proc.stderr else ""
        hil = Hil(path, log, proc)
        started.append(hil)
        return hil

    yield start
    for hil in started:
        hil.proc.terminate()
        hil.proc.wait(timeout=10)
