"""The constants a version-2 rig declares in HELLO (docs/protocol.md §4.6): adopted by the PC, or refused with the reason.

What the PC does with each (docs/protocol.md §7, "What the PC does with the HELLO constants"):

- ``sample_period_us`` must be the rig file's sample time: the laws were designed and judged at it.
- ``idle`` [PWM] is adopted as the first tick of the PC's safe stop, ``min(command, idle)``
  (:attr:`runtime.safety.SafetyLimits.idle`), so the PC's stop and the rig's FAILSAFE agree; it must
  be finite and in ``0 .. hover`` (an idle above the hover command would raise the motors on a stop).
- ``watchdog_ms`` is adopted as what the PC says of a rig it could not disarm (only the rig's own
  watchdog stops it, within this time: :attr:`runtime.safety.SafetyLimits.rig_watchdog`); it must be at
  least two sample periods (the PC feeds it once a period) and at most :data:`MAX_RIG_WATCHDOG`.
- ``status_period_ms`` sets the PC's STATUS timeout to :data:`STATUS_PERIODS` periods
  (:attr:`runtime.safety.SafetyLimits.status_silence`; 0.5 s for the protocol's 100 ms); it must be
  at least one sample period (a rig sends STATUS with a SENSOR frame, the PC reads once a tick: a
  shorter one is a rig that cannot keep it, and a timeout shorter than a tick) and at most :data:`MAX_STATUS_PERIOD`.
- ``idle_hold_ms`` is shown, not used: the PC disarms the rig itself.

A version-1 rig (no HELLO) is served with the constants of §7, the defaults of
:class:`runtime.safety.SafetyLimits`.
"""

from __future__ import annotations

import dataclasses
import math

from runtime.protocol import Hello
from runtime.safety import SafetyLimits

__all__ = ["MAX_RIG_WATCHDOG", "MAX_STATUS_PERIOD", "STATUS_PERIODS", "Refused", "adopt", "described"]

MAX_RIG_WATCHDOG = 1.0
"""Longest rig watchdog the PC accepts [s]: the motors hold their last command this long after the PC stops
(the same second as the PC's longest sensor-silence timeout, ``tune deploy --silence``)."""

STATUS_PERIODS = 5
"""The PC's STATUS timeout in the rig's declared STATUS periods (0.5 s for the protocol's 100 ms)."""

MAX_STATUS_PERIOD = 0.2
"""Longest STATUS period the PC accepts [s]: its timeout (5 periods) is then at most 1 s."""


class Refused(Exception):
    """A HELLO constant the PC will not work with: the field, its value and what was expected."""

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field, self.value, self.expected = field, value, expected
        super().__init__(f"HELLO {field} = {value!r}: expected {expected}")


def adopt(hello: Hello, limits: SafetyLimits, sample_time: float, hover: float) -> SafetyLimits:
    """The safety limits the PC runs a rig with, given its HELLO; :class:`Refused` for a constant it cannot accept.

    Parameters
    ----------
    hello : the rig's answer
    limits : the PC's limits before the rig spoke (the §7 defaults, or the user's)
    sample_time : the rig file's sample time [s]
    hover : the hover command the loop spins up to [PWM]
    """
    if abs(hello.sample_period_us - sample_time * 1e6) > 0.5:
        raise Refused("sample_period_us", hello.sample_period_us, f"{sample_time * 1e6:.0f} us, the rig file's sample_time")
    if not (math.isfinite(hello.idle) and 0.0 <= hello.idle <= hover):
        raise Refused("idle", hello.idle, f"a finite idle command in 0..{hover:g} PWM (at most the hover command)")
    watchdog = hello.watchdog_ms * 1e-3
    if not 2.0 * sample_time <= watchdog <= MAX_RIG_WATCHDOG:
        raise Refused("watchdog_ms", hello.watchdog_ms, f"{2e3 * sample_time:.0f}..{MAX_RIG_WATCHDOG * 1e3:.0f} ms "
                      "(at least two sample periods, the PC feeding it once a period; at most "
                      f"{MAX_RIG_WATCHDOG:g} s of motors left on their last command)")  # fmt: skip
    period = hello.status_period_ms * 1e-3
    if not sample_time - 1e-9 <= period <= MAX_STATUS_PERIOD:
        raise Refused("status_period_ms", hello.status_period_ms, f"{sample_time * 1e3:.0f}..{MAX_STATUS_PERIOD * 1e3:.0f} ms "
                      "(at least one sample period: the rig sends STATUS with its SENSOR frames, and the PC reads "
                      f"once a tick; the PC's STATUS timeout is {STATUS_PERIODS} periods, at most 1 s)")  # fmt: skip
    return dataclasses.replace(limits, idle=float(hello.idle), rig_watchdog=watchdog, status_period=period,
                               status_silence=STATUS_PERIODS * period)  # fmt: skip


def described(hello: Hello, limits: SafetyLimits) -> str:
    """The rig's HELLO and what the PC adopted from it, in one line (for `tune deploy`'s note)."""
    state, fault = (getattr(v, "name", v) for v in (hello.state, hello.fault))
    longer = (
        f" (longer than the protocol's 50 ms: the motors hold their last command up to {hello.watchdog_ms} ms after the PC stops)"
        if hello.watchdog_ms > 50 else ""
    )  # fmt: skip
    return (f"{hello.name!r}, protocol version {hello.version}, {state} (fault {fault}); adopted: idle {hello.idle:g} PWM "
            f"(held {hello.idle_hold_ms} ms), watchdog {hello.watchdog_ms} ms{longer}, STATUS every {hello.status_period_ms} ms "
            f"(timeout {limits.status_silence:g} s)")  # fmt: skip
