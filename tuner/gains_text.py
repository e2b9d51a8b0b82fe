"""A design's gains as one line of text, for the terminal and summary.md: what would go on the rig, at a glance.

Written from a gain file's blocks, not from a family's code, so that every family, present or new, is shown the
same way: its ``gains`` block in the file's order and names (PID ``kp, ki, kd, tf``; LQR ``K, ki`` and LQR-FF's
``kff``; the 2-DOF's ``T`` and feedback; the MPC's ``horizon`` and weights), its ``design`` block's ``Q`` and ``R``,
and any sequence longer than :data:`SHORT` (a feedforward table) by its length and peak, with the unit the block's
``units`` text gives it (``feedforward [PWM/rad] ...``: ``peak 40 PWM/rad``). The model blocks the laws
carry (``model``) and the units texts are left out: they are the rig's, not gains.

Example
-------
>>> gains_text({"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, {"Q": [70, 5, 250], "R": [0.1]})
'K [33.1, 7.9], ki 50, kff 20; Q [70, 5, 250], R [0.1]'
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["SHORT", "gains_text"]

SHORT = 4
"""Sequences of at most this many numbers are shown whole; longer ones by their length and peak |value|."""

_SKIPPED = frozenset({"model", "units"})
_WEIGHTS = ("Q", "R")


def _number(v: float) -> str:
    return f"{v:.4g}"


def _unit(name: str, units: str) -> str:
    """`` <unit>`` of ``name`` in a block's ``units`` text (``name [unit]``), else ``''``."""
    found = re.search(rf"(?<![\w.]){re.escape(name)} \[([^\]]+)\]", units)
    return f" {found.group(1)}" if found else ""


def _value(name: str, v: Any, units: str = "") -> str | None:
    """One entry as text, or None for what is not a gain (text, flags, the model); ``units``: the block's units text."""
    if isinstance(v, bool | str) or name in _SKIPPED:
        return None
    if isinstance(v, int | float):
        return f"{name} {_number(float(v))}"
    if isinstance(v, Mapping):
        inner = _entries(v)
        return f"{name} ({inner})" if inner else None
    if isinstance(v, Sequence):
        flat = _flat(v)
        if flat is None:
            return None
        if len(flat) <= SHORT and all(not isinstance(x, Sequence) for x in v):
            return f"{name} [{', '.join(_number(x) for x in flat)}]"
        return f"{name} {len(v)} samples, peak {_number(max(abs(x) for x in flat))}{_unit(name, units)}" if flat else None
    return None


def _flat(v: Sequence[Any]) -> list[float] | None:
    out: list[float] = []
    for x in v:
        if isinstance(x, bool):
            return None
        if isinstance(x, int | float):
            out.append(float(x))
        elif isinstance(x, Sequence) and not isinstance(x, str):
            inner = _flat(x)
            if inner is None:
                return None
            out += inner
        else:
            return None
    return out


def _entries(block: Mapping[str, Any]) -> str:
    units = block.get("units")
    text = units if isinstance(units, str) else ""
    return ", ".join(t for k, v in block.items() if (t := _value(str(k), v, text)) is not None)


def gains_text(gains: Mapping[str, Any], design: Mapping[str, Any] | None = None) -> str:
    """``gains`` (a gain file's ``gains`` block) and the weights of ``design`` (its ``Q``, ``R``) as one line."""
    text = _entries(gains)
    weights = _entries({k: design[k] for k in _WEIGHTS if design is not None and k in design})
    return f"{text}; {weights}" if weights else text
