"""`tune autotune` (issue 24): from the rig file's model to verified gains in closed loop, and what it refuses.

The plants are known because the simulator is built from them (:func:`plant.simulator.sim_params` makes the
nonlinear rig's small-angle pitch axis equal the rig file's model): the virtual rig plays a rig whose pitch
has +30 % gain and stiffness against the paper's Eq. 15 that autotune is given; the simulator plays the
inverted rig (Eq. 13 with the CG above the pivot, a pole at +2.8 1/s). Every step the final design flies is
judged here by ``control.step_info`` on the logged angle, not by the command's own metrics.

The real-time runs (a real pyserial link over a real pty to the virtual rig, in this process's thread)
relax the PC's silence limit and the rig's watchdog to 1 s and judge only what the machine scheduled: a run
in which the rig's thread or the loop was held up for that long is skipped, never failed. The design
searches run at a twentieth of tune design's budget (--effort 0.05): seconds of CPU, not a minute.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest

from plant.rig import load_rig
from plant.simulator import MPU6050_NOISE
from runtime.protocol import RigState
from runtime.realtime import PRIORITY, raised_priority
from runtime.runlog import read_log
from runtime.virtual_rig import VirtualRig, parse_injection
from tuner.judge.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]
ENV = {"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
PAPER_PITCH = "num = [60.0], den = [1.0, 3.3, 13.6]"
OFF = "num = [78.0], den = [1.0, 3.3, 17.68]"  # Eq. 15 with gain and stiffness +30 %
SLACK = 1.0  # s: the PC's sensor-silence limit and the rig's watchdog on the real-time runs
INVERTED = ROOT / "examples" / "rigs" / "inverted.toml"
INVERTED_SPEC = ROOT / "examples" / "specs" / "inverted.toml"


def autotune(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "tuner", "autotune", "--effort", "0.05", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=cwd, timeout=1800, check=False)


def started_rig(rig_file: Path | str, *injections: str) -> VirtualRig:
    """The virtual rig in a thread of this process, at the priority `tune virtual-rig` takes (one below the loop's).

    Only the rig's thread keeps it: the test's own thread is back to normal before autotune (and its design
    searches) is started, so nothing but the rig and the loop runs real-time.
    """
    rig, faults = load_rig(rig_file), tuple(parse_injection(i) for i in injections)
    with raised_priority(PRIORITY - 1):  # a thread inherits its creator's policy
        return VirtualRig(rig, noise=MPU6050_NOISE, watchdog=SLACK, injections=faults).start()


def held_up(stdout: str) -> float:
    """The longest loop period [s] the flights printed (0 when none was flown in real time)."""
    periods = [float(m) for m in re.findall(r"period p50 [\d.]+ ms, p99 [\d.]+ ms, max ([\d.]+) ms", stdout)]
    return max(periods, default=0.0) * 1e-3


def judge_only_what_was_scheduled(vr: VirtualRig, stdout: str) -> None:
    held = max(vr.longest_gap, held_up(stdout))
    if held >= SLACK:
        pytest.skip(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms: the run measured the machine")


def coefficient_errors(rig_file: Path, true: tuple[float, ...]) -> list[float]:
    model = tomllib.loads(rig_file.read_text())["models"]["pitch"]["identified"]
    return [abs(a / b - 1.0) for a, b in zip((*model["num"], *model["den"][1:]), true, strict=True)]


def steps_pass(log_path: Path) -> list[bool]:
    """Each reference step of the verification flight against the paper's pitch requirements, by python-control."""
    req = load_spec(None).requirements("pitch")
    log = read_log(log_path)
    run = log["phase"] == "run"
    t, ref, y = log["t"][run] - log["t"][run][0], log["ref_pitch"][run], log["pitch"][run]
    starts = np.flatnonzero(np.diff(ref) != 0.0) + 1
    verdicts = []
    for i in starts:
        window = slice(i, min(i + round(req.horizon / 0.01), t.size))
        before, after = ref[i - 1], ref[i]
        info = control.step_info((y[window] - before) / (after - before), T=t[window] - t[i], yfinal=1.0,
                                 SettlingTimeThreshold=req.settling_band)  # fmt: skip
        verdicts.append(info["RiseTime"] < req.rise_time and info["SettlingTime"] < req.settling_time
                        and info["Overshoot"] <= req.overshoot)  # fmt: skip
    return verdicts


@pytest.mark.slow
def test_on_the_virtual_rig_autotune_recovers_a_plant_30_percent_off_within_5_percent_and_passes_every_step(
    tmp_path: Path,
) -> None:
    true = tmp_path / "true.toml"
    true.write_text((ROOT / "plant" / "rigs" / "paper.toml").read_text().replace(PAPER_PITCH, OFF))
    vr = started_rig(true)
    try:  # autotune is given the paper's rig file: Eq. 15, 30 % off the plant the virtual rig plays
        run = autotune("--axis", "pitch", "--port", vr.path, "--i-am-at-the-rig", "--silence", str(SLACK), "--out", "out",
                       cwd=tmp_path)  # fmt: skip
    finally:
        vr.stop()
    judge_only_what_was_scheduled(vr, run.stdout)
    assert run.returncode == 0, run.stdout + run.stderr
    for stage in ("hold", "excite", "identify", "design", "verify"):
        assert f"\n{stage}: " in "\n" + run.stdout  # progress per stage
    assert max(coefficient_errors(tmp_path / "out" / "rig.toml", (78.0, 3.3, 17.68))) < 0.05
    verdicts = steps_pass(tmp_path / "out" / "verify.csv")
    assert len(verdicts) == 4 and all(verdicts), verdicts


@pytest.mark.slow
def test_on_the_simulated_inverted_rig_autotune_identifies_the_unstable_plant_and_its_design_passes(tmp_path: Path) -> None:
    rig = load_rig(INVERTED)
    _, plant = rig.nominal_model("pitch")
    assert max(np.roots(plant.den).real) > 2.0  # open-loop unstable
    run = autotune("--axis", "pitch", "--sim", "--rig", str(INVERTED), "--spec", str(INVERTED_SPEC), "--out", "out",
                   cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert max(coefficient_errors(tmp_path / "out" / "rig.toml", (*plant.num, *plant.den[1:]))) < 0.05
    verdicts = steps_pass(tmp_path / "out" / "verify.csv")
    assert len(verdicts) == 4 and all(verdicts), verdicts


def test_an_open_loop_excitation_of_the_inverted_rig_is_refused_with_its_reason(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "tuner", "excite", "--axis", "pitch", "--rig", str(INVERTED), "--out", "p.csv"]
    run = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=tmp_path, check=False)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert "models.pitch" in run.stderr and "pole at +2.8" in run.stderr and "closed loop" in run.stderr
    assert not (tmp_path / "p.csv").exists()


@pytest.fixture(scope="module")
def holding(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A holding design of the paper rig's pitch as autotune's hold stage makes it (the design job, --effort 0.05)."""
    from tuner.design.job import run_design_job

    out = tmp_path_factory.mktemp("hold") / "hold"
    job = run_design_job(load_rig("paper"), load_spec(None), [("pitch", "lqr-ff")], out, effort=0.05, jobs=1)
    assert job.all_pass
    return job.gain_files[0]


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "fault"), [("nan", "bad_sample"), ("stall", "sensor_silence")])
def test_a_fault_during_identification_stops_the_rig_safely_and_leaves_nothing_written(
    tmp_path: Path, holding: Path, kind: str, fault: str
) -> None:
    vr = started_rig("paper", f"{kind}@8")  # 8 s after ARM: past the ramp and the spin check, into the excitation
    try:  # the holding design given (--hold): designed once for both faults
        run = autotune("--axis", "pitch", "--port", vr.path, "--i-am-at-the-rig", "--silence", str(SLACK), "--hold",
                       str(holding), "--out", "out", cwd=tmp_path)  # fmt: skip
    finally:
        vr.stop()
    judge_only_what_was_scheduled(vr, run.stdout)
    assert run.returncode == 1, run.stdout + run.stderr
    assert f"FAILED at stage excite: fault {fault}" in run.stdout and "stopped safely" in run.stdout
    assert "identify: " not in run.stdout  # nothing was identified from a faulted run
    # no output set, no staging directory, no partial log: only the faulted flight's log, kept beside "out" (issue 20)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.excite-failed.csv"]
    if kind == "nan":  # the rig itself confirmed the disarm: motors off
        assert vr.rig_state == RigState.DISARMED and vr.outputs == (0.0, 0.0, 0.0, 0.0)


def test_a_holding_design_for_another_axis_is_refused_before_anything_flies(tmp_path: Path, holding: Path) -> None:
    run = autotune("--axis", "roll", "--sim", "--hold", str(holding), "--out", "out", cwd=tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--hold" in run.stderr and "roll" in run.stderr
    assert not (tmp_path / "out").exists() and "excite:" not in run.stdout


def test_over_a_port_autotune_refuses_without_i_am_at_the_rig(tmp_path: Path) -> None:
    run = autotune("--axis", "pitch", "--port", "/dev/quadtune-no-such-port", "--out", "out", cwd=tmp_path)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--i-am-at-the-rig" in run.stderr
    assert not (tmp_path / "out").exists()


def test_a_serve_job_of_autotune_runs_on_the_simulator_and_takes_no_port(tmp_path: Path) -> None:
    from plant.errors import InputError
    from tuner.serve.commands import prepare

    job = prepare("autotune", {"axis": "pitch", "seed": 1}, [], tmp_path, "0")
    assert job.argv[:1] == ["autotune"] and "--sim" in job.argv and "--port" not in job.argv
    with pytest.raises(InputError, match="--port"):
        prepare("autotune", {"axis": "pitch", "port": "/dev/ttyACM0"}, [], tmp_path, "0")
    with pytest.raises(InputError, match="--effort"):
        prepare("autotune", {"axis": "pitch", "effort": 2.0}, [], tmp_path, "0")
    assert math.isfinite(job.options["seed"])


@pytest.mark.slow
def test_an_autotune_job_of_tune_serve_runs_on_the_simulator_and_serves_the_set(tmp_path: Path) -> None:
    """The real app on a real dask LocalCluster (one worker) and the real `tune autotune` in its task."""
    import json
    import time

    from fastapi.testclient import TestClient

    from tuner.serve.app import Settings, create_app

    app = create_app(Settings(data=tmp_path / "serve", workers=1))
    with TestClient(app, base_url="http://127.0.0.1:8765") as client:
        options = {"axis": "pitch", "effort": 0.05}
        reply = client.post("/api/jobs/autotune", files=[("options", (None, json.dumps(options)))])
        assert reply.status_code == 201, reply.text
        job_id = reply.json()["job"]["id"]
        deadline = time.monotonic() + 1800.0
        while (job := client.get(f"/api/jobs/{job_id}").json())["state"] not in ("done", "failed", "cancelled"):
            assert time.monotonic() < deadline, job
            time.sleep(1.0)
        assert job["state"] == "done" and job["exit_code"] == 0, client.get(f"/api/jobs/{job_id}/log/stdout").text
        served = {a["path"]: a["url"] for a in client.get(f"/api/jobs/{job_id}/artifacts").json()}
        assert {"rig.toml", "report.md", "gains/pitch-lqr-ff.json", "hold/pitch-lqr-ff.json", "verify.csv"} <= set(served)
        (tmp_path / "rig.toml").write_text(client.get(served["rig.toml"]).text)
        assert max(coefficient_errors(tmp_path / "rig.toml", (60.0, 3.3, 13.6))) < 0.05  # the paper rig's Eq. 15
        stdout = client.get(f"/api/jobs/{job_id}/log/stdout").text
        assert "verify: 4 of 4 steps pass the spec" in stdout and "--sim" in job["argv"] and "--port" not in job["argv"]
