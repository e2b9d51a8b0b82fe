"""Unit-slip guards on the time options: a number of seconds that reads as milliseconds is refused unless ``--force``.

Every time option of `tune` is in seconds. A value beyond the option's plausible range in seconds whose
reading in milliseconds falls inside it (``--settling 600`` meant as 0.6 s, ``--watchdog 50`` meant as the
protocol's 50 ms) is what a unit slip looks like: it is refused with one line naming the option, the value,
the plausible range and the reading in milliseconds, exit 2, before any work; ``--force`` takes it as given.
The spec files' time fields are guarded the same way (:func:`tuner.judge.spec.load_spec`, with
:func:`slip_reading`); a spec file has no ``--force``: its bounds are generous. The options whose range
is already bounded (``tune excite --duration`` and ``--hold``, ``tune deploy --duration`` and
``--silence``) refuse a slip by their bounds.
"""

from __future__ import annotations

import math

from plant.errors import InputError

__all__ = ["WATCHDOG_MAX", "check_seconds", "slip_reading"]

WATCHDOG_MAX = 1.0
"""Longest plausible rig command timeout [s]: the protocol's is 50 ms, and `tune deploy --silence` stops at most 1 s."""


def check_seconds(option: str, value: float, low: float, high: float, *, force: bool, what: str) -> None:
    """Refuse (InputError) ``value`` [s] of ``option`` above ``high`` [s] unless ``force``: a unit slip (module docstring).

    ``low``..``high`` [s] is the plausible range of ``what`` (for the message); values below ``low`` are the
    option's own check to refuse.
    """
    if force or not math.isfinite(value) or value <= high:
        return
    reading = slip_reading(value, low, high)
    reading = f"; {reading}" if reading else ""
    raise InputError(
        "option", option, value,
        f"{what} in seconds, at most {high:g} s (a unit slip? the option is in s{reading}); pass --force to use {value:g} s",
    )  # fmt: skip


def slip_reading(value: float, low: float, high: float) -> str:
    """``800 ms would be 0.8 s`` when ``value`` read in milliseconds falls in ``low``..``high`` [s], else empty."""
    as_ms = value / 1000.0
    return f"{value:g} ms would be {as_ms:g} s" if low <= as_ms <= high else ""
