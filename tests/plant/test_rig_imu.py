"""The rig file's [imu] table: the IMU's noise figures and the complementary filter's t_c, with the defaults in code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import Imu, load_rig
from plant.uncertainty import scenarios
from tuner.gainfile import load_gain_file
from tuner.judge.command_noise import command_noise
from tuner.sweep.noise import noise_of

PAPER = Path(__file__).resolve().parents[2] / "plant" / "rigs" / "paper.toml"
EXAMPLE = Path(__file__).resolve().parents[2] / "tuner" / "examples" / "paper-lqr-ff-pitch.json"


def _rig(tmp_path: Path, imu: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(PAPER.read_text() + "\n[imu]\n" + imu)
    return path


def test_the_paper_rig_has_the_defaults_the_judge_always_used() -> None:
    assert load_rig("paper").imu == Imu(accel_noise=0.2, gyro_noise=0.005, filter_time_constant=0.5)


def test_a_rig_file_sets_each_figure_and_keeps_the_others_default(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path, "gyro_noise = 0.01\nfilter_time_constant = 0.3\n"))
    assert rig.imu == Imu(accel_noise=0.2, gyro_noise=0.01, filter_time_constant=0.3)


@pytest.mark.parametrize(("line", "field"), [("gyro_noise = -1.0", "imu.gyro_noise"), ('accel_noise = "x"', "imu.accel_noise")])
def test_a_bad_figure_is_one_line_naming_the_field(tmp_path: Path, line: str, field: str) -> None:
    with pytest.raises(InputError, match=field):
        load_rig(_rig(tmp_path, line + "\n"))


def test_a_misspelled_key_is_warned(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    load_rig(_rig(tmp_path, "gyro_nosie = 0.01\n"))
    assert "imu.gyro_nosie" in capsys.readouterr().err


def test_the_command_noise_is_judged_on_the_rigs_figures(tmp_path: Path) -> None:
    """The loop is linear in the noise: twice the figures (same t_c), twice the RMS."""
    base = load_rig("paper")
    loud = load_rig(_rig(tmp_path, "accel_noise = 0.4\ngyro_noise = 0.01\n"))
    law = load_gain_file(EXAMPLE).servo()
    plants = [c.discrete(base.sample_time) for c in scenarios(base, "pitch")[:5]]
    quiet_rms = command_noise(law, plants, True, noise_of(base))
    loud_rms = command_noise(law, plants, True, noise_of(loud))
    np.testing.assert_allclose(loud_rms, 2.0 * quiet_rms, rtol=1e-9)
