"""The example gain files hold the paper's designs: Table 2's PID/PI, §4.3.1's LQR from Q and R, and a stated LQR-FF kff.

Every gain is re-derived here from the paper's equations with python-control or by hand.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import control
import numpy as np
import pytest
from numpy.typing import NDArray

from plant.rig import load_rig
from tuner.gainfile import GainFile, load_gain_file

FloatArray = NDArray[np.float64]

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
# The physical pitch model of Eq. 14 with the actuator as its gain (Eq. 26): the paper's Eq. 30 prints
# A with its two coefficients swapped and B = [0; 1]; its gains come from these matrices.
A = np.array([[0.0, 1.0], [-15.3, -2.66]])
B = np.array([[0.0], [63.6 * 0.03]])
C = np.array([[1.0, 0.0]])
Q = np.diag([70.0, 5.0, 250.0])  # §4.3.1
R = np.array([[0.1]])
PAPER_K, PAPER_KI = (33.1, 7.9), 50.0  # §4.3.1, as printed
EQ_29_POLE = complex(-1.5, 2.0)  # printed "s = 1.5 ± 2i"; the sign is lost, a stable target is meant


def example(name: str) -> GainFile:
    return load_gain_file(EXAMPLES / name)


def augmented() -> tuple[FloatArray, FloatArray]:
    """Ã, B̃ of Eq. 31-33: state [x, xi] with xi' = r - C x (r = 0 in the regulator form)."""
    a = np.block([[A, np.zeros((2, 1))], [-C, np.zeros((1, 1))]])
    b = np.vstack((B, np.zeros((1, 1))))
    return a, b


def test_lqr_gains_from_q_and_r() -> None:
    a, b = augmented()
    k_tilde, _, _ = control.lqr(a, b, Q, R)
    k, k_i = k_tilde[0, :2], -k_tilde[0, 2]  # K̃ = [K, -kI] (Eq. 34)
    np.testing.assert_allclose(k, PAPER_K, atol=0.1)
    assert abs(k_i - PAPER_KI) < 0.1


@pytest.mark.parametrize(
    "name", ["paper-lqr-pitch.json", "paper-lqr-roll.json", "paper-lqr-ff-pitch.json", "paper-lqr-ff-roll.json"]
)
def test_lqr_examples_hold_the_papers_gains(name: str) -> None:
    gf = example(name)
    assert gf.gains["K"] == list(PAPER_K) and gf.gains["ki"] == PAPER_KI
    assert gf.extra["design"]["Q"] == [70, 5, 250] and gf.extra["design"]["R"] == [0.1]


def test_lqr_ff_kff_cancels_the_slowest_pole_of_the_papers_loop() -> None:
    a, b = augmented()
    k_tilde = np.array([[*PAPER_K, -PAPER_KI]])
    poles = np.linalg.eigvals(a - b @ k_tilde)
    slowest = poles[np.argmin(np.abs(poles.real))]
    assert abs(slowest.imag) < 1e-12  # a real pole: the feedforward zero -kI/kff can sit on it
    kff = PAPER_KI / abs(slowest.real)
    for name in ("paper-lqr-ff-pitch.json", "paper-lqr-ff-roll.json"):
        assert abs(example(name).gains["kff"] - kff) < 0.05  # the file states kff to one decimal
    assert "kff" not in example("paper-lqr-pitch.json").gains


def test_pid_kd_from_the_eq_29_target_pole() -> None:
    kp, ki = 18.0, 50.0  # Table 2
    # Eq. 28 at the target pole s0 is p0 + kd p1 with p1 = 1.9 s0^2; the real kd nearest a root
    # minimises |p0 + kd p1|^2, i.e. kd = -Re(p0 conj(p1)) / |p1|^2.
    s0 = EQ_29_POLE
    p0 = s0**3 + 2.66 * s0**2 + (15.3 + 1.9 * kp) * s0 + 1.9 * ki
    p1 = 1.9 * s0**2
    kd = -(p0 * p1.conjugate()).real / abs(p1) ** 2
    # The same by numerical least squares on the real and imaginary parts.
    lsq = np.linalg.lstsq(np.array([[p1.real], [p1.imag]]), -np.array([p0.real, p0.imag]), rcond=None)[0][0]
    assert kd == pytest.approx(lsq, rel=1e-12)
    for name in ("paper-pid-pitch.json", "paper-pid-roll.json"):
        gf = example(name)
        assert (gf.gains["kp"], gf.gains["ki"]) == (kp, ki)
        assert abs(gf.gains["kd"] - kd) < 0.05  # the file states kd to one decimal
        assert gf.gains["tf"] == 0.0
        assert "kd" in gf.extra["design"]["method"]  # the file says kd is derived, and how


def test_yaw_pi_is_table_2() -> None:
    gf = example("paper-pi-yaw.json")
    assert (gf.axis, gf.controller) == ("yaw", "pi")
    assert (gf.gains["kp"], gf.gains["ki"], gf.gains["kd"]) == (10.0, 50.0, 0.0)


def test_every_example_is_for_the_paper_rig_at_100_hz() -> None:
    names = sorted(p.name for p in EXAMPLES.glob("*.json"))
    # The paper's designs: LQR and LQR-FF (§4.3-4.4) and Table 2's PID for pitch and roll, Table 2's yaw PI.
    paper = {f"paper-{c}-{a}.json" for c in ("lqr", "lqr-ff", "pid") for a in ("pitch", "roll")} | {"paper-pi-yaw.json"}
    assert paper <= set(names)
    for name in names:
        gf = example(name)
        assert (gf.sample_time, gf.u_max) == (0.01, 50.0)
        assert gf.extra["rig"] == {"name": "paper", "sha256": load_rig("paper").sha256}
        # The roll designs are the pitch designs (geometric symmetry, §4.1.1, §4.3.1).
        if gf.axis == "roll":
            assert gf.gains == example(name.replace("roll", "pitch")).gains
