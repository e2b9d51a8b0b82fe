"""The spin and sign check before a run: a short doublet per axis whose response must have the model's sign.

As ArduPilot's motor test and PX4's actuator test do before a first flight, the PC checks that the
motors turn the rig the way the rig file's model says, before any loop is closed on them: with the
motors at hover (after the ramp) and no law running, each axis with a law gets a doublet on its
command, ``+amplitude`` for :data:`PULSE` then ``-amplitude`` for as long (so the rig ends near where
it started), then :data:`QUIET` of nothing. The deploy (:mod:`tuner.deploy.prediction`) chooses the
amplitude from the axis's nominal model (a few degrees, or deg/s, of response; at most a fifth of
``u_max``) and predicts the response of the axis's output (the angle the law uses; the yaw rate).

The verdict is the least-squares gain of the measured response on the predicted one, over the ticks
the machine served: ``g = sum(y p) / sum(p^2)``, ``y`` and ``p`` taken from their values when the
pulse began. ``g`` below :data:`MIN_GAIN` refuses the run: negative, the motors turn the rig the
wrong way (a reversed spin, motors swapped or wired to the wrong ESC); near zero, they hardly turn it
(not spinning, props off). The model's own error (the ±20 % of the uncertainty set) is far inside.

An axis that is unstable without its law (an inverted rig's pitch and roll: gravity's pole in the right
half-plane) cannot be left to rest open loop, and its law cannot be closed before its sign is known (a
reversed sign makes the law itself the destabiliser, at a rate set by its gains). Its pulse is
``unstable``: pulsed first, right after the ramp, a doublet of :data:`UNSTABLE_PULSE` each half and no
rest, judged as soon as those ticks are served, and from then on held at 0 by its own law (for
:data:`UNSTABLE_HOLD`, then through the other axes' pulses into the run). Open loop the divergence is
gravity's, whatever the motors' sign (a reversed sign only flips the response), so the short window
bounds the excursion either way: :data:`UNSTABLE_BOUND` (docs/decisions.md, issue 20 (load)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

__all__ = [
    "MIN_GAIN",
    "MOTORS",
    "PULSE",
    "QUIET",
    "UNSTABLE_BOUND",
    "UNSTABLE_HOLD",
    "UNSTABLE_PULSE",
    "Pulse",
    "Refusal",
    "SpinCheck",
    "verdict",
]

PULSE = 0.15
"""Length of each half of the doublet [s]."""

QUIET = 2.0
"""Time after the doublet, still judged, before the next axis's (or the run) [s]: the response is seen to its end, and
the axis is back at rest before the run starts (about three time constants of the paper rig's slowest open-loop pole,
yaw's 1/1.196 s; 0.3 s left pitch moving into the run, and a 2-DOF design's first step overshot 1.7 % against 0 %
predicted)."""

UNSTABLE_PULSE = 0.1
"""Length of each half of an unstable axis's doublet [s], the whole of its open-loop window (no rest): with the
inverted example rig's pole at +2.8 /s, whatever tilt the axis had at the window's start grows 1.75 times over it."""

UNSTABLE_HOLD = 1.0
"""Time an unstable axis is held at 0 by its own law after its window, before the next pulse (or the run) [s]."""

UNSTABLE_BOUND = 6.0
"""The stated bound on an unstable axis's excursion in its open-loop window, from rest [deg]: 3 deg predicted on the
nominal model, at most 5.8 on the rig's 33 scenarios (their faster actuators, stiffer gravity pole); a reversed sign the same
with the other sign."""

MIN_GAIN = 0.3
"""Smallest accepted ratio of the measured response to the predicted one (1 is the model exactly)."""

MOTORS = {
    "pitch": ("1, 2", "3, 4", "nose up"),
    "roll": ("2, 3", "1, 4", "right side down"),
    "yaw": ("1, 3", "2, 4", "nose right"),
}
"""Per axis, the motors a positive command raises and lowers, and the way the model says the rig then turns (DESIGN.md)."""


@dataclass(frozen=True)
class Pulse:
    """One axis's doublet: its command and predicted response per tick from the pulse's start.

    ``commands`` [PWM] is added to the axis's command around hover; ``predicted`` [rad, yaw rad/s] is the
    change of the axis's output the nominal model predicts at each tick (0 at the first), over the ticks judged.
    A stable axis's pulse is judged over all of its ticks. An ``unstable`` one is judged over its open-loop window
    (``predicted``'s length) as soon as that is served; for its other ticks its law holds it at 0 (``commands``
    there are zero and unused).
    """

    axis: str
    amplitude: float  #: [PWM]
    commands: tuple[float, ...]
    predicted: tuple[float, ...]
    unstable: bool = False


@dataclass(frozen=True)
class SpinCheck:
    """The doublets played one after another, with the rig's name for the refusal's words."""

    pulses: tuple[Pulse, ...]
    rig: str = ""

    @property
    def ticks(self) -> int:
        """Ticks the whole check takes."""
        return sum(len(p.commands) for p in self.pulses)

    def at(self, k: int) -> tuple[int, int]:
        """``(pulse, tick within it)`` of the check's tick ``k`` (``(len(pulses), 0)`` once it is over)."""
        for i, p in enumerate(self.pulses):
            if k < len(p.commands):
                return i, k
            k -= len(p.commands)
        return len(self.pulses), 0


class Refusal(NamedTuple):
    """A failed pulse: its axis, the gain of its response on the predicted one, and what was expected in words."""

    axis: str
    gain: float
    expected: str

    def line(self) -> str:
        """One line: ``<axis> response = <gain> x the predicted: expected ...``."""
        return f"spin check {self.axis}: response {self.gain:+.2f} x the predicted: expected {self.expected}"


def verdict(pulse: Pulse, served: Sequence[tuple[int, float]], rig: str = "") -> Refusal | None:
    """The refusal if the response ``served`` (``(tick in the pulse, output change)`` pairs) is wrong, else None."""
    num = sum(y * pulse.predicted[j] for j, y in served if j < len(pulse.predicted))
    den = sum(pulse.predicted[j] ** 2 for j, _ in served if j < len(pulse.predicted))
    gain = num / den if den > 0.0 else 0.0
    if gain >= MIN_GAIN:
        return None
    raised, lowered, way = MOTORS[pulse.axis]
    model = f"the model of rig {rig!r}" if rig else "the model"
    cause = ("the rig turned the wrong way: motors spinning the other way from docs/protocol.md §4, swapped, or on the "
             "wrong ESCs" if gain < 0.0 else "the rig hardly turned: motors not spinning, or propellers off")  # fmt: skip
    expected = (f"raising motors {raised} and lowering {lowered} by {pulse.amplitude:.1f} PWM to turn the rig {way}, as "
                f"{model} predicts (at least {MIN_GAIN:g} x); {cause}. Nothing was flown; --skip-spin-check runs without "
                "this check")  # fmt: skip
    return Refusal(pulse.axis, gain, expected)
