"""One encoding of infinity in written files: null, never numpy's largest float (issue 23).

``np.nan_to_num(x, nan=np.inf)`` also replaces +inf by 1.797e308; a law that never settles on some interior plant
once wrote that number into a gain file's ``predicted.interior.worst``.
"""

from __future__ import annotations

import json
import math

from plant.rig import load_rig
from runtime.laws import ServoGains
from tuner.design.interior import interior_check
from tuner.gainfile import GainFile, load_gain_file, write_gain_file
from tuner.judge.spec import load_spec


def test_a_metric_that_never_settles_is_written_as_null(tmp_path):
    rig, spec = load_rig("paper"), load_spec()
    weak = ServoGains(kr=1.0, ky=1.0, ki=0.0, kd=0.0, tf=0.0, u_max=50.0)  # P-only, far from the reference: never settles
    check = interior_check(weak, rig, "pitch", spec.robustness, spec.requirements("pitch"), plants=16)
    assert math.isinf(check.as_dict()["worst"]["settling_time"])
    gains = {"kp": 1.0, "ki": 0.0, "kd": 0.0, "tf": 0.0}
    gf = GainFile("pitch", "pid", 0.01, 50.0, gains, {"predicted": {"interior": check.as_dict()}})
    path = write_gain_file(tmp_path / "weak.json", gf)
    text = path.read_text()
    assert "1.797" not in text and "e+308" not in text
    assert json.loads(text)["predicted"]["interior"]["worst"]["settling_time"] is None
    assert load_gain_file(path).extra["predicted"]["interior"]["worst"]["settling_time"] is None
