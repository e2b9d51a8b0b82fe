"""Error messages in the user's words: values as a TOML or JSON file spells them, no Python identifiers."""

from __future__ import annotations

from pathlib import Path

import pytest

from plant.errors import InputError
from plant.rig import load_rig
from support import REPO, run_tune
from tuner.deploy.session import MAX_RUN, deploy


@pytest.mark.parametrize(
    ("value", "shown"),
    [(None, "(missing)"), (False, "false"), (True, "true"), ([True, None], "[true, (missing)]"), ("abc", "'abc'"), (2.5, "2.5")],
)
def test_values_are_spelled_as_the_user_writes_them(value: object, shown: str) -> None:
    assert str(InputError("g.json", "predicted.pass", value, "true")) == f"g.json: predicted.pass = {shown}: expected true"


def test_a_missing_rig_field_is_missing_not_none(tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"
    paper = (REPO / "plant/rigs/paper.toml").read_text().splitlines(True)
    rig.write_text("".join(line for line in paper if not line.startswith("inertia")))
    done = run_tune("evaluate", str(REPO / "tuner/examples/paper-pi-yaw.json"), "--rig", str(rig))
    assert done.returncode == 2
    assert done.stderr.strip() == f"tune: error: {rig}: params.inertia = (missing): expected a finite number"


def test_a_gain_file_that_is_not_an_object_is_named_in_json_words(tmp_path: Path) -> None:
    path = tmp_path / "g.json"
    path.write_text("[1, 2]")
    done = run_tune("evaluate", str(path))
    assert done.stderr.strip() == f"tune: error: {path}: (top level) = 'an array': expected a JSON object"


def test_the_longest_run_is_said_in_seconds_not_by_a_constant(tmp_path: Path) -> None:
    with pytest.raises(InputError) as caught:
        deploy([REPO / "tuner/examples/paper-pi-yaw.json"], load_rig("paper"), duration=MAX_RUN + 1.0, log=tmp_path / "x.csv")
    assert "MAX_RUN" not in str(caught.value) and "3600" in str(caught.value)
    assert "MAX_RUN" not in run_tune("deploy", "--help").stdout
