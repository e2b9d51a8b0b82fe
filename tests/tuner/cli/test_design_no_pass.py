"""`tune design` when no design can pass (issue 23, a new user's report items 2, 3 and 6), read from a real process
with stdout a file, as ``tune design ... > log``.

The spec is the paper's with the yaw settling time 0.05 s and a peak |u| of 0.5 PWM, both impossible by hand:

- settling: the yaw torque actuator 0.0006/(0.1 s + 1) (Eq. 23; its time constant is at least 0.05 s on the set) gives
  from rest at most 0.03 (1 - e^{-t/0.05}) N m for |u| <= 50 PWM; the rate plant b/(s + a) (Eq. 20, b <= 1.2 x 306)
  has a positive impulse response at most b. So the rate at 0.05 s is at most 367.2 x 0.03 x 0.05 e^{-1} = 0.20 rad/s,
  below 95 % of the 30 deg/s step (0.497 rad/s): no response is in the band at 0.05 s;
- peak |u|: a steady 30 deg/s needs u = r a / (b 0.0006), at least 0.5236 x 0.957 / (367.2 x 0.0006) = 2.27 PWM on
  the vertex of the largest gain and the smallest pole: within the 0.5 % steady-state error it is above 0.5 PWM, so a
  design fails peak |u| or the steady-state error, besides the settling time.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest


def _spec(directory: Path) -> Path:
    text = (resources.files("tuner") / "specs" / "paper.toml").read_text(encoding="utf-8")
    head, yaw = text.split("\n[yaw]", 1)
    yaw = re.sub(r"(?m)^settling_time = 8\.0", "settling_time = 0.05", yaw, count=1)
    yaw = re.sub(r"(?m)^u_max = 50\.0", "u_max = 0.5", yaw, count=1)
    assert "settling_time = 0.05" in yaw and "u_max = 0.5" in yaw
    path = directory / "impossible-yaw.toml"
    path.write_text(head + "\n[yaw]" + yaw)
    return path


@pytest.mark.slow
def test_a_job_where_nothing_passes_says_so_whole_names_every_failure_and_shows_progress(tmp_path: Path) -> None:
    out, log = tmp_path / "gains", tmp_path / "log.txt"
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    with log.open("w") as stdout:
        run = subprocess.run([sys.executable, "-m", "tuner", "design", "--axis", "yaw", "--controller", "pi", "--spec",
                              str(_spec(tmp_path)), "--out", str(out)], stdout=stdout, stderr=subprocess.PIPE, text=True,
                             env=env, timeout=1800, check=False)  # fmt: skip
    assert "Traceback" not in run.stderr, run.stderr
    assert run.returncode == 1
    lines = log.read_text().splitlines()
    # item 6: progress when stdout is not a terminal, a line per design as it is done
    assert lines[0] == "tune design: 1 design to tune; a line as each is done"
    done = [ln for ln in lines if ln.startswith("done 1/1 (")]
    assert len(done) == 1 and " yaw pi FAILS (" in done[0] and "settling time" in done[0]
    # item 2: the sentence is whole, and the failing design is not called recommended
    verdict = [ln for ln in lines if ln.startswith("yaw: ")]
    assert verdict == [verdict[0]] and verdict[0].startswith("yaw: NO DESIGN PASSES; the best failing design is yaw-pi.json")
    assert verdict[0].endswith("written but not recommended")
    assert not any("recommended yaw-pi.json" in ln for ln in lines)
    # item 3: every failure named, with its bound, on the terminal and in summary.md and the gain file
    fails = lines[lines.index(verdict[0]) + 1]
    assert fails.startswith("  it fails ") and "settling time" in fails and "required below 0.05 s" in fails
    assert "peak |u|" in fails or "steady-state error" in fails
    doc = json.loads((out / "yaw-pi.json").read_text())
    listed = {f["requirement"] for f in doc["predicted"]["failing"]}
    assert "settling_time" in listed and listed & {"peak_u", "steady_state_error"}
    summary = (out / "summary.md").read_text()
    recommended = summary.split("## Recommended", 1)[1].split("\n## ", 1)[0]
    assert "none is recommended" in recommended and "most robust" not in recommended
    assert "settling time" in recommended and ("peak |u|" in recommended or "steady-state error" in recommended)
    # item 16: the interior column says what it measures, beside the vertex margin that counts more requirements
    assert "| worst step-response margin inside (5 step requirements) |" in summary
    # item 17: the certificate explanation once
    certificates = summary.split("## Certificates", 1)[1].split("\n## ", 1)[0]
    assert certificates.count("This is not a sign of instability") <= 1
    assert not [ln for ln in lines if ln != ln.rstrip()]
