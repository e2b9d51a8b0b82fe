"""`tune deploy` refuses a gain file whose designer judged it failing in one line that names what binds.

The file: the LQR `tune design --axis pitch --controller lqr` finds on the paper rig, which fails the
paper spec's disk-margin floor (0.2) on its worst vertex, saved with ``"pass": false``. The line must name
the requirement, the scenario, the value and the limit; the value is checked against
``control.disk_margins`` on that vertex's loop built from python-control alone.
"""

from __future__ import annotations

import json
import re
from importlib import resources
from pathlib import Path

import control as ct
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from reference_loop import attitude_loop
from support import run_tune
from tuner.judge.spec import load_spec

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
K, KI = (61.23244689464366, 13.863123292410139), 132.94900559747362  # the searched LQR (pitch, paper rig, seed 0)


@pytest.mark.filterwarnings("ignore:Badly conditioned")
def test_a_pass_false_file_is_refused_naming_requirement_scenario_value_and_limit(tmp_path: Path) -> None:
    data = json.loads((EXAMPLES / "paper-lqr-pitch.json").read_text())
    data["gains"] = {"K": list(K), "ki": KI}
    data["predicted"] = {"pass": False}
    path = tmp_path / "fails.json"
    path.write_text(json.dumps(data))
    run = run_tune("deploy", "--sim", str(path), cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    line = run.stderr.strip().splitlines()[-1]
    assert "Traceback" not in run.stderr and line.startswith("tune: error: ")
    # issue 23: every failing requirement is named, worst first; the disk margin is the binding one
    found = re.search(r"it fails disk margin on (.+?): ([0-9.]+), required at least 0\.2[;(]", line)
    assert found, line
    assert f"{load_spec().requirements('pitch').disk_margin:g}" == "0.2"
    label, value = found.group(1), float(found.group(2))
    rig = load_rig("paper")
    (vertex,) = [c for c in scenarios(rig, "pitch") if c.label == label]
    loop = attitude_loop(
        vertex.plant.num, vertex.plant.den, vertex.actuator.gain, vertex.actuator.tau, vertex.delay, K[0], KI, K[1],
        rig.sample_time,
    )  # fmt: skip
    dm, _, _ = ct.disk_margins(loop, np.geomspace(1e-2, 0.999 * np.pi / rig.sample_time, 100001), skew=0.0)
    assert value == pytest.approx(dm, rel=2e-3)  # printed to 3 significant digits
    assert value < 0.2
    assert not (tmp_path / "run.csv").exists()
