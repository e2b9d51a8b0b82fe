"""The rig's SENSOR time stamps, watched in flight (docs/protocol.md §7, "Time stamps"): fault ``bad_stamps``.

Each SENSOR frame carries the rig's clock at its sample instant (§4.1, uint32 µs, wrapping after
2**32 µs). Differences are taken as signed 32-bit numbers, so a wrap is an advance. Two checks:

- **Every stamp advances.** A stamp equal to the one before (the same sample sent twice, a frozen
  clock) or behind it (a replay, a clock gone back) is the fault at once: a rig samples at a new
  instant every period, and a rig that does not is not one whose samples can be trusted.
- **At the declared rate.** Over the last :data:`WINDOW` samples received, the median advance per
  sample must be within :data:`RATE_BOUNDS` times the sample period (the rig file's, which a HELLO
  must declare). Below, a rig sampling faster than it declares (200 Hz declaring 100 Hz: 0.5), which
  no load can cause: a rig held up only ever advances more per frame. Above, the bound is wide: a
  healthy rig that misses periods (its process not scheduled) sends fewer frames, each advanced by
  the periods missed, and the virtual rig behind a proxy on a busy 2-core machine showed a median of 1.5
  over 50 samples, so a rig at half its declared rate (2.0) cannot be told from a starved one by its stamps;
  one at a third or less (25 Hz declaring 100 Hz: 4.0) can.
"""

from __future__ import annotations

from collections import deque
from statistics import median

__all__ = ["RATE_BOUNDS", "WINDOW", "StampWatch"]

WINDOW = 100
"""Samples the rate is judged over (1 s at 100 Hz); judged once that many advances have arrived."""
RATE_BOUNDS = (0.7, 3.0)
"""Accepted median advance per sample, in sample periods."""

_WRAP = 1 << 32


def _advance(before: int, after: int) -> int:
    """``after - before`` as a signed 32-bit difference [µs]."""
    d = (after - before) % _WRAP
    return d - _WRAP if d >= _WRAP // 2 else d


class StampWatch:
    """One link's SENSOR stamps; :meth:`update` per sample returns a complaint, or None.

    Parameters
    ----------
    sample_time : the rig's sample period [s]
    """

    def __init__(self, sample_time: float) -> None:
        self._period_us = sample_time * 1e6
        self._last: int | None = None
        self._advances: deque[int] = deque(maxlen=WINDOW)

    def update(self, stamp_us: int) -> str | None:
        """Take the next sample's stamp [µs]; what is wrong with the stamps so far, or None."""
        last, self._last = self._last, stamp_us
        if last is None:
            return None
        step = _advance(last, stamp_us)
        if step <= 0:
            how = "did not advance" if step == 0 else f"went back {-step} us"
            return f"SENSOR time stamp {stamp_us} us {how} (the one before: {last} us): a replayed sample or a broken clock"
        self._advances.append(step)
        if len(self._advances) < WINDOW:
            return None
        rate = median(self._advances) / self._period_us
        low, high = RATE_BOUNDS
        if not low <= rate <= high:
            return (f"SENSOR time stamps advance {rate:.2f} sample periods a sample (median of the last {WINDOW}; "
                    f"expected {low:g}..{high:g} of the declared {self._period_us:.0f} us): the rig does not sample "
                    "at the rate it declares")  # fmt: skip
        return None
