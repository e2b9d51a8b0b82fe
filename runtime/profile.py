"""Step profiles: the references (and open-loop excitations) the loop plays, piecewise constant in time.

A profile starts when the motors have spun up (t = 0) and ends at :attr:`Profile.end`. Each axis
may have a reference (pitch and roll angles [rad], yaw rate [rad/s]) that its law tracks, and an
excitation [PWM] added to its command after the law, so a profile can drive an axis open loop (no
law: the command is the excitation) or excite it under a stabilising law.

Profile files are CSV with a header row: ``t`` [s] and any of ``pitch``, ``roll`` [deg], ``yaw``
[deg/s] (references) and ``u_pitch``, ``u_roll``, ``u_yaw`` [PWM around hover] (excitations). Each row
holds from its time until the next row's; the last row's time is the end of the profile. Degrees
only at this edge: inside, everything is SI. For example::

    t,pitch
    0,0
    1,10
    6,0
    11,0
"""

from __future__ import annotations

import bisect
import csv
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["AXES", "Profile", "ProfileError", "Step", "multistep", "read_profile", "write_profile"]

AXES = ("pitch", "roll", "yaw")
_DEG = math.radians(1.0)  # file unit (deg, deg/s) -> SI (rad, rad/s)


class ProfileError(ValueError):
    """A bad profile file: names the file, the field, the value and what was expected."""

    def __init__(self, source: str, field: str, value: object, expected: str) -> None:
        self.source, self.field, self.value, self.expected = source, field, value, expected
        super().__init__(f"{source}: {field} = {value!r}: expected {expected}")


@dataclass(frozen=True)
class Step:
    """One step of a reference: from ``before`` to ``after`` at ``start``, judged until ``stop`` [s]."""

    axis: str
    start: float  #: [s from the profile's start]
    stop: float  #: the next change of any input, or the end [s]
    before: float  #: reference before the step [rad or rad/s]
    after: float  #: reference after it


@dataclass(frozen=True)
class Profile:
    """Breakpoints ``times`` [s] (increasing, from 0) and the value of each input from each breakpoint on.

    ``references[axis]`` [rad, yaw rad/s] and ``excitations[axis]`` [PWM] hold one value per breakpoint;
    an axis without an entry is held at 0.
    """

    times: tuple[float, ...]
    end: float  #: [s]
    references: dict[str, tuple[float, ...]] = field(default_factory=dict)
    excitations: dict[str, tuple[float, ...]] = field(default_factory=dict)

    def index(self, t: float) -> int:
        """The breakpoint in force at ``t`` [s] (found by bisection, not stepped through)."""
        return max(0, bisect.bisect_right(self.times, t + 1e-9) - 1)

    def reference(self, axis: str, i: int) -> float:
        """Reference of ``axis`` at breakpoint ``i`` [rad or rad/s]."""
        values = self.references.get(axis)
        return values[i] if values else 0.0

    def excitation(self, axis: str, i: int) -> float:
        """Excitation of ``axis`` at breakpoint ``i`` [PWM]."""
        values = self.excitations.get(axis)
        return values[i] if values else 0.0

    def steps(self) -> list[Step]:
        """Every change of a reference, with the window until the next change of any input."""
        out = []
        changes = [0.0, *(t for i, t in enumerate(self.times) if i > 0 and self._changed(i)), self.end]
        for axis, values in self.references.items():
            for i in range(1, len(self.times)):
                if values[i] != values[i - 1] and self.times[i] < self.end:
                    stop = min(c for c in changes if c > self.times[i])
                    out.append(Step(axis, self.times[i], stop, values[i - 1], values[i]))
        return sorted(out, key=lambda s: s.start)

    def until(self, end: float) -> Profile:
        """The same profile ending at ``end`` [s] (cut short, or the last values held longer)."""
        keep = [i for i, t in enumerate(self.times) if t < end] or [0]
        return Profile(
            tuple(self.times[i] for i in keep),
            end,
            {a: tuple(v[i] for i in keep) for a, v in self.references.items()},
            {a: tuple(v[i] for i in keep) for a, v in self.excitations.items()},
        )

    def _changed(self, i: int) -> bool:
        return any(v[i] != v[i - 1] for v in (*self.references.values(), *self.excitations.values()))


def multistep(steps: dict[str, tuple[float, float]], quiet: float = 1.0) -> Profile:
    """The paper's multistep test (Figs. 14, 16, 18), one axis at a time.

    steps: per axis ``(size, hold)``: the reference goes ``+size, 0, -size, 0``, each held ``hold`` [s]
    (size in rad, yaw rad/s); axes in pitch, roll, yaw order. quiet: time at rest before the first
    step [s].
    """
    times = [0.0]
    refs: dict[str, list[float]] = {a: [0.0] for a in steps}
    t = quiet
    for axis in (a for a in AXES if a in steps):
        size, hold = steps[axis]
        for level in (size, 0.0, -size, 0.0):
            times.append(t)
            for a in refs:
                refs[a].append(level if a == axis else 0.0)
            t += hold
    return Profile(tuple(times), t, {a: tuple(v) for a, v in refs.items()})


def read_profile(path: str | Path) -> Profile:
    """Parse a profile file (module docstring); every problem is a :class:`ProfileError`."""
    source = str(path)
    try:
        rows = list(csv.reader(Path(path).read_text(encoding="utf-8").splitlines()))
    except OSError as exc:
        raise ProfileError(source, "(file)", source, f"a readable profile file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ProfileError(
            source, "(file)", f"byte 0x{exc.object[exc.start]:02x} at offset {exc.start}", "UTF-8 text (a profile file is CSV)"
        ) from None
    except csv.Error as exc:  # a NUL byte, a field over csv.field_size_limit()
        raise ProfileError(source, "(syntax)", str(exc), "CSV text: a header row, then rows of numbers") from None
    numbered = [(n, r) for n, r in enumerate(rows, start=1) if r and not r[0].startswith("#")]  # lines as the file counts them
    rows = [r for _, r in numbered]
    if len(rows) < 3:
        raise ProfileError(source, "(rows)", len(rows), "a header and at least two rows (the last one ends the profile)")
    header = [h.strip() for h in rows[0]]
    known = ("t", *AXES, *(f"u_{a}" for a in AXES))
    for name in header:
        if name not in known:
            raise ProfileError(source, "(header)", name, "columns t, " + ", ".join(known[1:]))
    if header[0] != "t" or len(set(header)) != len(header):
        raise ProfileError(source, "(header)", ",".join(header), "t first, then each column at most once")
    columns: dict[str, list[float]] = {h: [] for h in header}
    lines = [n for n, _ in numbered[1:]]
    for line, row in zip(lines, rows[1:], strict=True):
        if len(row) != len(header):
            raise ProfileError(source, f"line {line}", ",".join(row), f"{len(header)} values")
        for name, text in zip(header, row, strict=True):
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise ProfileError(source, f"line {line}: {name}", text, "a finite number")
            columns[name].append(value)
    times = columns.pop("t")
    if times[0] < 0:
        raise ProfileError(source, "t", times[0], f"times >= 0 (line {lines[0]})")
    back = next((i for i, (a, b) in enumerate(itertools.pairwise(times), start=1) if b <= a), None)
    if back is not None:  # the first offending line, not the whole column (a profile is thousands of rows)
        raise ProfileError(
            source, "t", times[back], f"strictly increasing times (line {lines[back]} is not after line {lines[back - 1]})"
        )
    if times[0] > 0:  # before the first row every input rests at 0
        times.insert(0, 0.0)
        for values in columns.values():
            values.insert(0, 0.0)
    refs = {a: tuple(v * _DEG for v in columns[a][:-1]) for a in AXES if a in columns}
    excitations = {a: tuple(columns[f"u_{a}"][:-1]) for a in AXES if f"u_{a}" in columns}
    return Profile(tuple(times[:-1]), times[-1], refs, excitations)


def write_profile(path: str | Path, profile: Profile) -> Path:
    """Write ``profile`` as a profile file (degrees, deg/s and PWM); refuses to overwrite."""
    p = Path(path)
    names = [*(a for a in AXES if a in profile.references), *(f"u_{a}" for a in AXES if a in profile.excitations)]
    with p.open("x", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", *names])
        for i, t in enumerate((*profile.times, profile.end)):
            j = min(i, len(profile.times) - 1)
            row = [profile.reference(n, j) / _DEG if n in AXES else profile.excitation(n[2:], j) for n in names]
            w.writerow([format(t, ".9g"), *(format(v, ".9g") for v in row)])
    return p
