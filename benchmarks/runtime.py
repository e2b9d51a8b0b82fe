"""Benchmark: the 100 Hz runtime's compute time per tick (lock-step) and its period jitter in real time.

Work, side by side in one run:

- **compute**: the loop on the in-process simulator in lock-step (no sleeps), three laws (the
  paper's LQR-FF on pitch and roll, PI on yaw) on the default multistep profile, every tick logged.
  Compute time per tick is wake-up to motor command sent: read the sample, check it, filter
  (Eq. 1-2), three law steps, mix, clamp, send. The simulator runs while the loop "sleeps" and the
  log row is written after the send, so neither is counted. Median over ``--runs`` runs of each
  run's p50 and p99.
- **jitter**: one ``--seconds`` real-time run at 100 Hz over a pseudo-terminal to ``tune virtual-rig``
  (a separate process, as a rig would be), pyserial on the PC side, normal scheduling. Jitter is
  wake-up minus the absolute deadline; overruns are deadlines missed and skipped. Both sides' 50 ms
  timeouts (sensor silence, the rig's watchdog) are relaxed to 0.5 s: on a shared 2-core machine a
  stall of the whole virtual machine now and then would otherwise end the run instead of showing
  in the figures.

Run: ``python benchmarks/runtime.py``. The last line is
``runtime: <p99> us compute p99, <j> us jitter p99, <n> overruns``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path, and the file is named like the package
# it measures: take the folder out so that `runtime` is the package.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from plant.rig import load_rig  # noqa: E402
from runtime.backends.serial_rig import SerialRig  # noqa: E402
from runtime.backends.sim_rig import SimRig  # noqa: E402
from runtime.clock import LockstepClock, RealtimeClock  # noqa: E402
from runtime.laws import LQRGains, PIDGains  # noqa: E402
from runtime.loop import Loop, Summary  # noqa: E402
from runtime.profile import multistep  # noqa: E402
from runtime.runlog import RunLog  # noqa: E402
from runtime.safety import SafetyLimits  # noqa: E402

LAWS = {
    "pitch": LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0),
    "roll": LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0),
    "yaw": PIDGains(10.0, 50.0, 0.0).servo(50.0),
}
SRC = Path(__file__).resolve().parents[1]
RELAXED = SafetyLimits(silence=0.5)  # a hiccup of this shared machine is measured, not a stop (see the docstring)


def lockstep_run(log: Path) -> Summary:
    """The default multistep on all three axes, in lock-step on the simulator."""
    rig = load_rig()
    profile = multistep(
        {"pitch": (math.radians(10.0), 5.0), "roll": (math.radians(10.0), 5.0), "yaw": (math.radians(30.0), 15.0)}
    )
    clock = LockstepClock()
    return Loop(SimRig(rig, clock), clock, LAWS, profile, log=RunLog(log, overwrite=True)).run()


def realtime_run(seconds: float, log: Path) -> Summary:
    """``seconds`` of pitch steps at 100 Hz against `tune virtual-rig` over a pseudo-terminal."""
    cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--watchdog", str(RELAXED.silence)]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env={"PYTHONPATH": str(SRC)}) as rig_process:
        try:
            assert rig_process.stdout is not None
            port = rig_process.stdout.readline().strip()
            hold = (seconds - 1.0) / 4
            profile = multistep({"pitch": (math.radians(10.0), hold)}, quiet=1.0)
            loop = Loop(
                SerialRig(port),
                RealtimeClock(),
                {"pitch": LAWS["pitch"]},
                profile,
                log=RunLog(log, overwrite=True),
                limits=RELAXED,
            )
            return loop.run()
        finally:
            rig_process.send_signal(2)
            rig_process.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="lock-step runs (each 10,254 ticks)")
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the profile of the real-time run [s]")
    args = parser.parse_args()
    us = 1e6
    with tempfile.TemporaryDirectory() as tmp:
        runs = [lockstep_run(Path(tmp) / "lockstep.csv") for _ in range(args.runs)]
        p50 = statistics.median(r.compute.p50 for r in runs) * us
        p99 = statistics.median(r.compute.p99 for r in runs) * us
        print(f"lock-step: {runs[0].ticks} ticks per run, {args.runs} runs; compute per tick p50 {p50:.1f} us, p99 {p99:.1f} us")
        for r in runs:
            print(f"  run: p50 {r.compute.p50 * us:.1f} us, p99 {r.compute.p99 * us:.1f} us, max {r.compute.max * us:.0f} us")
        rt = realtime_run(args.seconds, Path(tmp) / "realtime.csv")
    stopped = f"; stopped by {rt.faults[0].kind}: {rt.faults[0].detail}" if rt.faults else ""
    print(
        f"real time: {rt.ticks} ticks in {rt.duration:.2f} s; "
        f"period p50 {rt.period.p50 * 1e3:.3f} ms, p99 {rt.period.p99 * 1e3:.3f} ms, max {rt.period.max * 1e3:.3f} ms; "
        f"jitter p50 {rt.jitter.p50 * us:.0f} us, p99 {rt.jitter.p99 * us:.0f} us, max {rt.jitter.max * us:.0f} us; "
        f"compute p50 {rt.compute.p50 * us:.0f} us, p99 {rt.compute.p99 * us:.0f} us; {rt.overruns} overruns{stopped}"
    )
    print(f"runtime: {p99:.0f} us compute p99, {rt.jitter.p99 * us:.0f} us jitter p99, {rt.overruns} overruns")


if __name__ == "__main__":
    main()
