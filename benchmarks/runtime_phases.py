"""Benchmark: where a real-time tick's time goes, phase by phase, with MPC on pitch and roll and PI on yaw (issue 10).

Work: the 100 Hz loop (:class:`runtime.loop.Loop`, real-time clock) over pyserial on a pseudo-terminal
to a virtual rig in a second process (``python -m tuner virtual-rig``, as a user runs it), on the
default multistep profile cut to ``--seconds``. The loop is the runtime's own; the benchmark only
wraps its backend and its laws in timers, so each tick's compute (wake to command sent, the loop's
own figure) splits into:

- ``late``: wake-up minus deadline (jitter; not part of compute),
- ``read``: :meth:`SerialRig.read` (pyserial's ``in_waiting`` and ``read``, the decoder),
- ``laws``: the three law steps (the MPC's observer, QP or interior solution; the PI),
- ``send``: the MOTORS frame's encode and ``write`` (with the backlog check),
- ``rest``: compute minus those (sample checks, complementary filter, mixer, bookkeeping);

and counts the garbage collector's runs per generation with their durations (``gc.callbacks``),
marking the ticks during which one ran. Options select the mitigations measured in
docs/benchmarks.md ("Real-time run: where the time went"): ``--gc`` (``default``, or ``freeze``:
the runtime's :func:`runtime.realtime.quiet_gc`), ``--spin`` (the clock's spin before a deadline [s]),
``--affinity`` (the loop and the rig on separate cores), ``--rig-python`` (the rig process's own
mitigations: ``--rig-gc freeze``).

Run: ``python benchmarks/runtime_phases.py --gains out/paper/gains --seconds 60 [--gc freeze] [--spin 0.0005]``.
The last line is ``phases: compute p50 <us> p99 <us>; <n> overruns in <ticks> ticks``.
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from plant.rig import load_rig  # noqa: E402
from runtime.backends import Command, Reading  # noqa: E402
from runtime.backends.serial_rig import SerialRig  # noqa: E402
from runtime.clock import RealtimeClock  # noqa: E402
from runtime.laws import Law, LawOutput  # noqa: E402
from runtime.loop import Loop, LoopConfig, _runnable  # noqa: E402
from runtime.profile import multistep  # noqa: E402
from runtime.safety import SafetyLimits  # noqa: E402
from tuner.deploy.validate import law_for  # noqa: E402
from tuner.gainfile import load_gain_file  # noqa: E402

FILES = ("pitch-mpc.json", "roll-mpc.json", "yaw-pi.json")
RELAXED = 0.5  # s: sensor silence and the rig's watchdog, as benchmarks/runtime_mpc.py


class WarmClock(RealtimeClock):
    """Experiment: sleep to ``warm`` s before each deadline, rehearse the tick on shadow objects, spin to the deadline."""

    def __init__(self, warm: float, rehearse: object) -> None:
        super().__init__()
        self._warm, self._rehearse = warm, rehearse

    def sleep_until(self, deadline: float) -> None:
        super().sleep_until(deadline - self._warm)
        self._rehearse()  # type: ignore[operator]
        while self.now() < deadline:
            pass


class Timed:
    """Per-tick sums of the time spent in each wrapped call [s], keyed by phase; :meth:`close` ends a tick."""

    def __init__(self) -> None:
        self.now: dict[str, float] = {}
        self.ticks: list[dict[str, float]] = []

    def add(self, phase: str, seconds: float) -> None:
        self.now[phase] = self.now.get(phase, 0.0) + seconds

    def close(self) -> None:
        self.ticks.append(self.now)
        self.now = {}


class TimedRig:
    """A SerialRig whose read and send are timed."""

    def __init__(self, rig: SerialRig, timed: Timed) -> None:
        self._rig, self._timed = rig, timed
        self.hello = None

    def open(self) -> None:
        self._rig.open()
        self.hello = self._rig.hello

    def read(self) -> Reading:
        self._timed.close()  # read is the first thing of every tick
        t = time.perf_counter()
        out = self._rig.read()
        self._timed.add("read", time.perf_counter() - t)
        return out

    def send(self, command: Command) -> None:
        t = time.perf_counter()
        self._rig.send(command)
        self._timed.add("send", time.perf_counter() - t)

    def close(self) -> None:
        self._rig.close()


class TimedLaw:
    """A law whose step is timed (its solver telemetry is not forwarded: this benchmark times, it does not count)."""

    def __init__(self, law: Law, timed: Timed) -> None:
        self._law, self._timed = law, timed

    def reset(self) -> None:
        self._law.reset()

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        t = time.perf_counter()
        out = self._law.step(y, ydot, r)
        self._timed.add("laws", time.perf_counter() - t)
        return out


def gc_watch() -> list[tuple[float, int, float]]:
    """Record every collection as (start perf_counter, generation, duration [s])."""
    events: list[tuple[float, int, float]] = []
    started: list[float] = [0.0]

    def callback(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            started[0] = time.perf_counter()
        else:
            events.append((started[0], info["generation"], time.perf_counter() - started[0]))

    gc.callbacks.append(callback)
    return events


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", type=Path, required=True)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--gc", choices=("default", "freeze"), default="default")
    parser.add_argument("--warm", type=float, default=0.0, help="experiment: rehearse the tick this long [s] before it")
    parser.add_argument("--fifo", type=int, default=0, help="SCHED_FIFO priority of the loop (0: normal scheduling)")
    parser.add_argument("--affinity", action="store_true", help="loop on CPU 0, virtual rig on CPU 1")
    parser.add_argument("--rig-fifo", type=int, default=0, help="SCHED_FIFO priority of the virtual rig (0: normal)")
    parser.add_argument("--rig-args", default="", help="extra arguments of `tune virtual-rig`")
    args = parser.parse_args()

    rig = load_rig("paper")
    rig_cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--watchdog", str(RELAXED), *args.rig_args.split()]
    if args.rig_fifo:
        rig_cmd = ["chrt", "-f", str(args.rig_fifo), *rig_cmd]
    if args.affinity:
        rig_cmd = ["taskset", "-c", "1", *rig_cmd]
        os.sched_setaffinity(0, {0})
    timed = Timed()
    laws = {gf.axis: TimedLaw(_runnable(law_for(gf, rig), rig.sample_time), timed)
            for gf in (load_gain_file(args.gains / f) for f in FILES)}  # fmt: skip
    steps = {a: (0.1745, 5.0) if a != "yaw" else (0.5236, 15.0) for a in laws}
    profile = multistep(steps).until(args.seconds)
    events = gc_watch()
    with subprocess.Popen(rig_cmd, stdout=subprocess.PIPE, text=True) as proc:
        try:
            assert proc.stdout is not None
            port = proc.stdout.readline().strip()
            clock = RealtimeClock()
            if args.warm:
                from runtime.estimator import filter_step
                from runtime.mixer import clamp, mix
                from runtime.protocol import Decoder, Encoder, Motors, Sensor
                shadows = [_runnable(law_for(gf, rig), rig.sample_time)
                           for gf in (load_gain_file(args.gains / f) for f in FILES)]  # fmt: skip
                frame = Encoder().encode(Sensor(0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0), None))

                def rehearse() -> None:
                    for law in shadows:
                        law.step(0.0, 0.0, 0.0)
                    s = Decoder().feed(frame)[0]
                    filter_step(None, s.accel, s.gyro, 0.01, 0.5)  # type: ignore[union-attr]
                    Encoder().encode(Motors(clamp(mix(0.0, 0.0, 0.0, base=90.0))))

                clock = WarmClock(args.warm, rehearse)
            loop = Loop(TimedRig(SerialRig(port), timed), clock, laws, profile,  # type: ignore[arg-type]
                        config=LoopConfig(sample_time=rig.sample_time), limits=SafetyLimits(silence=RELAXED))  # fmt: skip
            if args.gc == "freeze":
                gc.collect()
                gc.freeze()
            if args.fifo:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
            summary = loop.run()
        finally:
            proc.send_signal(2)
            proc.wait(timeout=10)
    timed.close()
    phases = timed.ticks[1:]  # the first entry is the empty tick before the first read
    n = min(len(phases), len(loop._compute))
    compute = np.asarray(loop._compute[:n]) * 1e6
    jitter = np.asarray(loop._jitter[:n]) * 1e6
    cols = {k: np.asarray([p.get(k, 0.0) for p in phases[:n]]) * 1e6 for k in ("read", "laws", "send")}
    cols["rest"] = compute - cols["read"] - cols["laws"] - cols["send"]
    print(f"{summary.ticks} ticks, {summary.overruns} overruns, completed {summary.completed}, faults "
          f"{[f.kind for f in summary.faults]}")  # fmt: skip
    print(f"{'phase':8s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>9s}")
    for name, a in (("late", jitter), ("compute", compute), *cols.items()):
        print(f"{name:8s} {pct(a, 50):8.0f} {pct(a, 99):8.0f} {a.max():9.0f}")
    gens = [sum(1 for e in events if e[1] == g) for g in range(3)]
    durations = {g: np.asarray([e[2] for e in events if e[1] == g]) * 1e6 for g in range(3)}
    print("gc runs per generation", gens, "; max us", [f"{d.max():.0f}" if d.size else "-" for d in durations.values()],
          "; total ms", f"{sum(e[2] for e in events) * 1e3:.1f}")  # fmt: skip
    print(f"phases: compute p50 {pct(compute, 50):.0f} us p99 {pct(compute, 99):.0f} us; "
          f"{summary.overruns} overruns in {summary.ticks} ticks")  # fmt: skip


if __name__ == "__main__":
    main()
