"""robust-ff gain files: the law they give back, and bad input refused in one line naming the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import load_rig
from runtime.mpc_model import MpcTuning
from runtime.robust_ff import RobustFfGains
from tuner.gainfile import GainFile, load_gain_file, write_gain_file
from tuner.gainfile_robust_ff import robust_ff_record
from tuner.judge.mpc_twin import prediction_model

RIG = load_rig()
TUNING = MpcTuning(q_y=1e4, q_v=250.0, r_u=1.0, r_du=0.25, horizon=1, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=30.0, sigma_d=0.7)
GAINS = RobustFfGains(prediction_model(RIG, "pitch"), TUNING, RIG.u_max, (200.0, -80.0, 7.5))


def _written(tmp_path: Path, **changes: Any) -> Path:
    gains = robust_ff_record(GAINS)
    for key, value in changes.items():
        if value is None:
            gains.pop(key)
        else:
            gains[key] = value
    gf = GainFile("pitch", "robust-ff", RIG.sample_time, RIG.u_max, gains)
    path = tmp_path / "pitch-robust-ff.json"
    path.write_text(json.dumps(gf.to_json()))
    return path


def test_a_written_file_gives_back_the_law(tmp_path: Path) -> None:
    gf = GainFile("pitch", "robust-ff", RIG.sample_time, RIG.u_max, robust_ff_record(GAINS))
    path = write_gain_file(tmp_path / "g.json", gf)
    law = load_gain_file(path).servo()
    assert isinstance(law, RobustFfGains)
    assert law.feedforward == GAINS.feedforward and law.tuning == TUNING and law.u_max == RIG.u_max
    np.testing.assert_array_equal(law.model.phi, GAINS.model.phi)
    assert law.model.delay == GAINS.model.delay


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"feedforward": "fast"}, "gains.feedforward"),
        ({"feedforward": []}, "gains.feedforward"),
        ({"feedforward": [1.0, None]}, "gains.feedforward"),
        ({"q_y": None}, "gains.q_y"),
        ({"r_u": -1.0}, "gains.r_u"),
        ({"horizon": 30}, "gains.horizon"),
        ({"model": {"phi": [[1.0]]}}, "gains.model.phi"),
    ],
)
def test_bad_input_names_the_field(tmp_path: Path, changes: dict[str, Any], field: str) -> None:
    with pytest.raises(InputError) as err:
        load_gain_file(_written(tmp_path, **changes))
    assert err.value.field == field


def test_yaw_is_refused(tmp_path: Path) -> None:
    path = _written(tmp_path)
    doc = json.loads(path.read_text())
    doc["axis"] = "yaw"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        load_gain_file(path)
    assert err.value.field == "axis"
