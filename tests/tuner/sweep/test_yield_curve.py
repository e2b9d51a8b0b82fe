"""yield-vs-spread.png is informative (issue 23): the curve is extended until a design's yield falls below the
threshold, or to the largest spread searched (then the plot says so); it was 100 % everywhere to ±40 %."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

from tuner.sweep.margin import MAX_SPREAD

EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def test_the_curve_runs_until_the_yield_falls_or_the_largest_spread(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    run = subprocess.run([sys.executable, "-m", "tuner", "sweep", str(EXAMPLES / "paper-lqr-ff-pitch.json"), "--samples",
                          "64", "--out", str(out)], capture_output=True, text=True, timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    spreads = summary["curve"]["spreads"]
    (design,) = summary["designs"]
    yields, threshold = design["yield_curve"], 0.99
    assert len(yields) == len(spreads) and spreads == sorted(spreads) and spreads[0] == 0.0
    assert spreads[-1] > 2 * 0.2  # beyond the 2x-the-spec's-spread (±40 %) the curve used to stop at
    assert yields[-1] < threshold or spreads[-1] == MAX_SPREAD  # it ends where the yield has fallen, or at the limit
    before_end = [y for s, y in zip(spreads, yields, strict=True) if s <= spreads[-1] / 2]
    assert min(before_end) >= threshold  # extended only while the yield held at the previous end
    assert (out / "yield-vs-spread.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the spreads written as a grid is: 0.15, not linspace's 0.15000000000000002 (issue 23)
    text = (out / "summary.json").read_text()
    written = text.split('"spreads": [', 1)[1].split("]", 1)[0].split(",")
    assert all(len(w.strip().partition(".")[2]) <= 10 for w in written), written
