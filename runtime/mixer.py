"""The X-frame mixer: per-axis commands to four motor commands, with the signs of docs/reference.md §1 (paper §2.2).

Positive pitch raises motors 1 and 2 (front) and lowers 3 and 4; positive roll raises 2 and 3 (left)
and lowers 1 and 4; positive yaw raises the diagonal pair 1, 3 and lowers 2, 4::

    m1 = base + up - ur + uy      m2 = base + up + ur - uy
    m3 = base - up + ur + uy      m4 = base - up - ur - uy

each clamped to 0..180 servo PWM. The arithmetic is elementwise, so :func:`mix` also takes numpy
arrays (one value per scenario).
"""

from __future__ import annotations

from runtime.protocol import PWM_MAX, PWM_MIN

__all__ = ["HOVER_PWM", "PWM_MAX", "PWM_MIN", "Motors4", "clamp", "mix"]

HOVER_PWM = 90.0
"""Base (hover) throttle [servo PWM]: half throttle, where the thrust slope of Eq. 22 was measured."""

Motors4 = tuple[float, float, float, float]
"""Commands of motors 1..4 [servo PWM]."""


def mix(pitch: float, roll: float, yaw: float, base: float = HOVER_PWM) -> Motors4:
    """Motor commands 1..4 [PWM] from the pitch, roll and yaw commands [PWM around ``base``]."""
    return (
        base + pitch - roll + yaw,
        base + pitch + roll - yaw,
        base - pitch + roll + yaw,
        base - pitch - roll - yaw,
    )


def clamp(motors: Motors4, low: float = PWM_MIN, high: float = PWM_MAX) -> Motors4:
    """Each command limited to ``low..high`` [PWM]."""
    m1, m2, m3, m4 = (min(max(m, low), high) for m in motors)
    return m1, m2, m3, m4
