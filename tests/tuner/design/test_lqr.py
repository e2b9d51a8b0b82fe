"""The tuner's own Riccati path reproduces the paper's LQR (§4.3.1) and agrees with scipy's solver row by row."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from plant.models import TransferFunction
from plant.rig import load_rig
from tuner.design.families import family
from tuner.design.lqr import design_model, lqr_gains, lqr_gains_batch

PAPER_K, PAPER_KI = (33.1, 7.9), 50.0  # §4.3.1, as printed
PAPER_Q, PAPER_R = (70.0, 5.0, 250.0), 0.1
TABLE_1 = TransferFunction((63.6,), (1.0, 2.66, 15.3))  # Eq. 14 with Table 1's parameters


def test_design_model_of_table_1_is_the_physical_pitch_model() -> None:
    a, b = design_model(TABLE_1, 0.03)  # thrust actuator gain of Eq. 22
    np.testing.assert_array_equal(a, [[0.0, 1.0], [-15.3, -2.66]])
    np.testing.assert_allclose(b, [[0.0], [63.6 * 0.03]], rtol=1e-15)


def test_the_papers_lqr_gains_come_out_of_the_tuners_riccati_path() -> None:
    rig = load_rig()
    fp = rig.models["pitch"]["first-principles"]  # Eq. 13 from the rig file's Table 1 parameters
    a, b = design_model(fp, rig.thrust.gain)
    k, k_i = lqr_gains(a, b, PAPER_Q, PAPER_R)
    np.testing.assert_allclose(k, PAPER_K, atol=0.1)
    assert abs(k_i - PAPER_KI) < 0.1
    [row] = lqr_gains_batch(a, b, np.array([PAPER_Q]), np.array([PAPER_R]))
    np.testing.assert_allclose(row, [*k, k_i], rtol=1e-8)


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_the_batched_riccati_solution_equals_scipys_row_by_row(axis: str) -> None:
    rig = load_rig()
    fam = family("lqr", axis, rig)
    assert fam.a is not None and fam.b is not None
    rng = np.random.default_rng(3)
    theta = fam.from_unit(rng.random((200, fam.dim)))  # log-uniform over the searched bounds
    q, r = theta[:, :-1], theta[:, -1]
    rows = lqr_gains_batch(fam.a, fam.b, q, r)
    at = np.block([[fam.a, np.zeros((fam.a.shape[0], 1))], [-np.eye(1, fam.a.shape[0]), np.zeros((1, 1))]])
    bt = np.vstack([fam.b, [[0.0]]])
    for i in range(theta.shape[0]):
        p = scipy.linalg.solve_continuous_are(at, bt, np.diag(q[i]), np.array([[r[i]]]))
        k = (bt.T @ p).ravel() / r[i]
        np.testing.assert_allclose(rows[i], [*k[:-1], -k[-1]], rtol=1e-6, atol=1e-9)


def test_the_searched_bounds_hold_the_papers_hand_picked_values() -> None:
    rig = load_rig()
    lqr = family("lqr-ff", "pitch", rig)
    for value, lo, hi in zip((*PAPER_Q, PAPER_R, 24.1), lqr.lower, lqr.upper, strict=True):  # kff of the example file
        assert lo < value < hi
    pid = family("pid", "pitch", rig)
    for value, lo, hi in zip((18.0, 50.0, 7.9), pid.lower[:3], pid.upper[:3], strict=True):  # Table 2, kd from Eq. 29
        assert lo < value < hi
