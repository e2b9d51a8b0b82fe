"""CPU time of the margin-aware search's margin term in one design per family (issue 11: margin-aware search).

    python benchmarks/margin_search.py lqr 2dof mpc     # pitch, paper rig and spec, seed 0

Prints each design's process CPU time and the part of it spent in
:class:`tuner.design.margin_goal.MarginTerm` (its calls and its final widening check), timed by
wrapping those two methods.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from typing import Any

# A script's own directory comes first on sys.path, and benchmarks/runtime.py would shadow the runtime package.
if os.path.dirname(os.path.abspath(__file__)) in sys.path:
    sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

from plant.rig import load_rig
from tuner.design import margin_goal
from tuner.design.axis import design
from tuner.judge.spec import load_spec

SPENT = {"seconds": 0.0, "calls": 0}


def _timed(method: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any) -> Any:
        t = time.process_time()
        out = method(*args)
        SPENT["seconds"] += time.process_time() - t
        SPENT["calls"] += 1
        return out

    return wrapper


def main(families: list[str]) -> None:
    margin_goal.MarginTerm.__call__ = _timed(margin_goal.MarginTerm.__call__)  # type: ignore[method-assign]
    margin_goal.MarginTerm.widen = _timed(margin_goal.MarginTerm.widen)  # type: ignore[method-assign]
    rig, spec = load_rig("paper"), load_spec()
    for family in families:
        SPENT.update(seconds=0.0, calls=0)
        start = time.process_time()
        design(rig, spec, "pitch", family)
        total = time.process_time() - start
        print(
            f"{family}: design CPU {total:.2f} s, margin term CPU {SPENT['seconds']:.2f} s "
            f"({100 * SPENT['seconds'] / total:.0f} %) in {int(SPENT['calls'])} calls"
        )


if __name__ == "__main__":
    main(sys.argv[1:] or ["lqr", "2dof", "mpc"])
