"""Benchmark: the runtime's compute per tick with MPC on pitch and roll and PI on yaw, lock-step and in real time.

Work (issue 10's real-time check), through the commands a user runs:

- **lock-step**: ``tune deploy pitch-mpc.json roll-mpc.json yaw-pi.json --sim`` (the default multistep
  on all three axes, the nonlinear simulator, the clock advancing one sample per tick), ``--runs``
  times; compute per tick (wake to command sent) p50, p99, max from each run's log, over the run
  phase.
- **real time**: ``tune virtual-rig`` (a separate process behind a pseudo-terminal, as a rig would
  be) and ``tune deploy ... --port PTY --duration SECONDS`` against it, at 100 Hz with normal
  scheduling; compute per tick from its log, deadline misses (overruns: deadlines missed and
  skipped) and jitter from the deploy summary, and the MPC fallback counts it prints. Both sides'
  50 ms timeouts (sensor silence, the rig's watchdog) are relaxed to 0.5 s, as in
  ``benchmarks/runtime.py``: on a shared 2-core machine a stall of the whole virtual machine would
  otherwise end the run instead of showing in the figures. ``--seconds 600`` is the issue's
  10-minute run.

The gain files (``--gains DIR``: ``pitch-mpc.json``, ``roll-mpc.json``, ``yaw-pi.json``) are run with
``--force``, so that a file failing its spec (as the MPC did before the margin-aware search of issue 11) is
still timed: a verdict says nothing about compute time. Without ``--gains`` the default ``tune design`` runs first.

- **the box** (``--box``): on the default multistep the MPC never leaves its interior solution, so
  OSQP is never called. ``--box`` adds lock-step runs of a profile of large steps that drive the
  ±50 PWM box: pitch, then roll, -30° → +30° → -30° → 0 (each 5 s; 60° steps ask some 100 PWM of
  a law that asks 16.5 for 10°), and reports OSQP's own solve time p50/p99/max over the ticks that
  called it, from deploy's summary.

Run: ``python benchmarks/runtime_mpc.py --gains out/paper/gains [--seconds 600] [--box]``. The last line is
``runtime mpc: <p99> us compute p99 lock-step, <p99> us real time, <n> deadline misses in <s> s of <asked> s``.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path, and the file is named like the package
# it measures: take the folder out so that `runtime` is the package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from runtime.runlog import read_log  # noqa: E402

SRC = Path(__file__).resolve().parents[1]
FILES = ("pitch-mpc.json", "roll-mpc.json", "yaw-pi.json")
RELAXED = 0.5  # s: the sensor-silence timeout and the rig's watchdog (module docstring)


def tune(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    """The CLI as a user runs it."""
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, **kw)  # type: ignore[call-overload, no-any-return]


def compute_us(log: Path) -> np.ndarray:
    """Compute per tick [us] over the run phase of a log."""
    columns = read_log(log)
    return np.asarray(columns["compute_us"][columns["phase"] == "run"], dtype=float)


def figures(us: np.ndarray) -> tuple[float, float, float]:
    """p50, p99, max [us]."""
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def mpc_lines(stdout: str) -> list[str]:
    """The deploy summary's MPC lines (fallback counts, time limits), joined back where the console wrapped them."""
    words = " ".join(stdout.split())
    return re.findall(r"mpc (?:pitch|roll):.*?(?=mpc (?:pitch|roll):|completed the profile|FAULT|log:|$)", words)


def deploy_sim(files: list[str], log: Path) -> subprocess.CompletedProcess[str]:
    return tune("deploy", *files, "--sim", "--force", "--log", str(log), "--overwrite")


BOX_DEG = 30.0  # the box profile's levels (module docstring), inside the ±35° envelope


def box_profile(path: Path) -> None:
    """Write the box-driving profile (module docstring)."""
    from runtime.profile import Profile, write_profile

    a = np.radians(BOX_DEG)
    times = (0.0, 1.0, 6.0, 11.0, 16.0, 21.0, 26.0, 31.0)
    pitch = (0.0, -a, a, -a, 0.0, 0.0, 0.0, 0.0)
    roll = (0.0, 0.0, 0.0, 0.0, -a, a, -a, 0.0)
    write_profile(path, Profile(times, 36.0, references={"pitch": pitch, "roll": roll, "yaw": (0.0,) * 8}))


def deploy_port(files: list[str], seconds: float, log: Path) -> subprocess.CompletedProcess[str]:
    rig = [sys.executable, "-m", "tuner", "virtual-rig", "--watchdog", str(RELAXED)]
    with subprocess.Popen(rig, stdout=subprocess.PIPE, text=True) as rig_process:
        try:
            assert rig_process.stdout is not None
            port = rig_process.stdout.readline().strip()
            return tune(
                "deploy", *files, "--port", port, "--duration", str(seconds), "--silence", str(RELAXED), "--force",
                "--log", str(log), "--overwrite",
            )  # fmt: skip
        finally:
            rig_process.terminate()  # SIGTERM: stops it as Ctrl-C does, even where SIGINT is ignored (a background job)
            rig_process.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", type=Path, help="a `tune design` output directory (default: run the default design now)")
    parser.add_argument("--runs", type=int, default=3, help="lock-step runs of the default multistep")
    parser.add_argument("--box", action="store_true", help="also time OSQP on a profile that drives the box (lock-step)")
    parser.add_argument("--seconds", type=float, default=30.0, help="length of the real-time run [s] (600: the 10-minute run)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        gains = args.gains
        if gains is None:
            gains = Path(tmp) / "gains"
            done = tune("design", "--out", str(gains))
            assert done.returncode in (0, 1), done.stderr
        files = [str(gains / f) for f in FILES]
        p99s = []
        for i in range(args.runs):
            log = Path(tmp) / f"sim-{i}.csv"
            proc = deploy_sim(files, log)
            assert "completed the profile" in proc.stdout, proc.stdout + proc.stderr
            p50, p99, top = figures(compute_us(log))
            p99s.append(p99)
            n = len(compute_us(log))
            print(f"lock-step run {i + 1}: {n} run ticks; compute p50 {p50:.0f} us, p99 {p99:.0f} us, max {top:.0f} us")
            for line in mpc_lines(proc.stdout):
                print(f"  {line}")
        if args.box:
            box_profile(Path(tmp) / "box.csv")
            for i in range(args.runs):
                log = Path(tmp) / f"box-{i}.csv"
                proc = tune("deploy", *files, "--sim", "--force", "--profile", str(Path(tmp) / "box.csv"), "--log", str(log),
                            "--overwrite")  # fmt: skip
                assert "completed the profile" in proc.stdout, proc.stdout + proc.stderr
                p50, p99, top = figures(compute_us(log))
                print(f"box run {i + 1}: compute p50 {p50:.0f} us, p99 {p99:.0f} us, max {top:.0f} us")
                for line in mpc_lines(proc.stdout):
                    print(f"  {line}")
        if args.seconds <= 0:
            return
        log = Path(tmp) / "port.csv"
        proc = deploy_port(files, args.seconds, log)
        out = " ".join(proc.stdout.split())
        timing = re.search(r"\d+ ticks in [\d.]+ s; period .*? overruns", out)
        misses = re.search(r"(\d+) overruns", out)
        ran = re.search(r"\d+ ticks in ([\d.]+) s", out)
        fault = re.search(r"FAULT (.*?)(?= log:| mpc |$)", out)
        assert timing is not None and misses is not None, proc.stdout + proc.stderr
        us = compute_us(log)
        p50, p99, top = figures(us)
        completed = "completed the profile" in out
        print(f"real time ({args.seconds:g} s): {timing.group(0)}")
        stop = "completed the profile" if completed else f"did NOT complete: {fault.group(1) if fault else out[-300:]}"
        print(f"  compute over {len(us)} run ticks: p50 {p50:.0f} us, p99 {p99:.0f} us, max {top:.0f} us; {stop}")
        for line in mpc_lines(proc.stdout):
            print(f"  {line}")
    print(
        f"runtime mpc: {statistics.median(p99s) if p99s else float('nan'):.0f} us compute p99 lock-step, {p99:.0f} us real time, "
        f"{misses.group(1)} deadline misses in {ran.group(1) if ran else '?'} s of {args.seconds:g} s"
        f"{'' if completed else ' (stopped early)'}"
    )


if __name__ == "__main__":
    main()
