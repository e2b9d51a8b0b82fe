"""The LMI certificate against hand cases and against facts that any quadratic Lyapunov function implies."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.models import DiscretePlant
from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import PIDGains, ServoGains
from tuner.gainfile import load_gain_file
from tuner.judge.certificate import certify, certify_matrices
from tuner.judge.closed_loop import closed_loop_matrices
from tuner.judge.spec import load_spec

RIG = load_rig("paper")
TS = RIG.sample_time
ROBUSTNESS = load_spec(None).robustness
PITCH = [s.discrete(TS) for s in scenarios(RIG, "pitch", ROBUSTNESS)]
EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def _radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def _vertex_loops(servo: ServoGains, plants: list[DiscretePlant]) -> list[np.ndarray]:
    m = max(p.delay for p in plants)
    return [closed_loop_matrices(servo, p, buffer=m).a for p in plants]


def test_a_symmetric_vertex_is_certified_at_its_spectral_radius() -> None:
    # For a symmetric A, P = I gives A^T A = A^2 ⪯ rho(A)^2 I: the best rho is the spectral radius itself.
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(4, 4)))
    a = q @ np.diag([0.9, -0.5, 0.3, 0.0]) @ q.T
    cert = certify_matrices([a], 0.01, tol=1e-6)
    assert cert.holds and cert.rho is not None and cert.decay_rate is not None
    assert 0.9 <= cert.rho <= 0.9 + 1e-5
    assert cert.decay_rate == pytest.approx(-math.log(0.9) / 0.01, rel=1e-4)
    assert cert.vertices == 1 and cert.max_vertex_radius == pytest.approx(0.9)


def test_stable_vertices_whose_hull_holds_an_unstable_matrix_are_not_certified() -> None:
    # Each vertex is nilpotent (spectral radius 0); their midpoint [[0, 1.5], [1.5, 0]] has eigenvalues ±1.5.
    a1 = np.array([[0.0, 3.0], [0.0, 0.0]])
    a2 = a1.T
    assert _radius(a1) == 0.0 and _radius(a2) == 0.0
    assert _radius(0.5 * (a1 + a2)) == pytest.approx(1.5)
    cert = certify_matrices([a1, a2], 0.01)
    assert not cert.holds and cert.rho is None and cert.decay_rate is None
    # every vertex is stable (numpy above): the text says so, and that only the hull is unproven
    assert cert.covers.startswith("no stability proof beyond the vertices")
    assert "Each of the 2 vertex closed loops is stable" in cert.covers


def test_an_unstable_design_is_not_certified() -> None:
    servo = PIDGains(500.0, 50.0, 7.9, 0.0).servo(50.0)  # huge kp against the delay
    assert max(_radius(a) for a in _vertex_loops(servo, PITCH)) > 1.0
    cert = certify(servo, PITCH)
    assert not cert.holds and cert.max_vertex_radius > 1.0
    assert cert.covers.startswith("no stability proof: a vertex closed loop is unstable")


def test_paper_lqr_ff_on_the_default_pitch_set_is_stable_at_every_vertex_but_not_certified() -> None:
    # docs/decisions.md: ±20 % plant gain with the 0.05/0.15 s actuator spread leaves no common P for
    # the paper's LQR-FF, though every vertex loop is stable; the certificate must say so, not claim it.
    servo = load_gain_file(EXAMPLES / "paper-lqr-ff-pitch.json").servo()
    cert = certify(servo, PITCH)
    assert cert.vertices == len(PITCH) == 66
    radius = max(_radius(a) for a in _vertex_loops(servo, PITCH))
    assert radius < 1.0 and radius == pytest.approx(cert.max_vertex_radius, abs=1e-9)
    assert not cert.holds and cert.rho is None and cert.decay_rate is None
    assert cert.covers.startswith("no stability proof beyond the vertices: no common quadratic Lyapunov function")
    assert "Each of the 66 vertex closed loops is stable" in cert.covers and "not a sign of instability" in cert.covers


def _measured(plant: DiscretePlant, size: int) -> np.ndarray:
    """[y, ydot, F, ...] = T z: the physical coordinates the certificate's covers text names."""
    t = np.eye(size)
    t[:3, :3] = np.array([plant.cy, plant.cd, np.eye(3)[-1]])
    return t


def test_a_moderate_pid_is_certified_on_the_pitch_set_and_p_proves_it() -> None:
    servo = PIDGains(5.0, 10.0, 3.0, 0.0).servo(50.0)
    cert = certify(servo, PITCH)
    assert cert.holds and cert.rho is not None and cert.lyapunov is not None
    assert cert.rho < 1.0 and cert.decay_rate == pytest.approx(-math.log(cert.rho) / TS)
    loops = _vertex_loops(servo, PITCH)
    assert max(_radius(a) for a in loops) <= cert.rho
    # P itself, checked here in the measured coordinates: V = z^T P z shrinks at every vertex.
    p = cert.lyapunov
    assert np.linalg.eigvalsh(p)[0] > 0.0
    rho = cert.rho + 1e-4  # a little slack for rounding in these unbalanced coordinates
    measured = []
    for a, plant in zip(loops, PITCH, strict=True):
        t = _measured(plant, a.shape[0])
        am = t @ a @ np.linalg.inv(t)
        measured.append(am)
        m = am.T @ p @ am - rho**2 * p
        assert np.linalg.eigvalsh(0.5 * (m + m.T))[-1] < 0.0
    # Quadratic stability of the hull implies every matrix in it has spectral radius below rho.
    rng = np.random.default_rng(0)
    for w in rng.dirichlet(np.full(len(measured), 0.2), size=200):
        assert _radius(sum(wi * am for wi, am in zip(w, measured, strict=True))) < cert.rho


def test_the_paper_pi_is_certified_on_the_yaw_set() -> None:
    servo = load_gain_file(EXAMPLES / "paper-pi-yaw.json").servo()
    yaw = [s.discrete(TS) for s in scenarios(RIG, "yaw", ROBUSTNESS)]
    cert = certify(servo, yaw)
    assert cert.holds and cert.rho is not None
    assert max(_radius(a) for a in _vertex_loops(servo, yaw)) <= cert.rho < 1.0


def test_as_dict_is_the_gain_file_block() -> None:
    cert = certify(PIDGains(5.0, 10.0, 3.0, 0.0).servo(50.0), PITCH[:1])
    block = json.loads(json.dumps(cert.as_dict(), allow_nan=False))
    assert block == {
        "holds": cert.holds,
        "rho": cert.rho,
        "decay_rate": cert.decay_rate,
        "vertices": 1,
        "max_vertex_radius": cert.max_vertex_radius,
        "solver": cert.solver,
        "covers": cert.covers,
    }
    assert "convex hull" in cert.covers and "clamp" in cert.covers and "parameter box" in cert.covers


def test_vertices_of_different_plant_orders_are_refused() -> None:
    yaw = scenarios(RIG, "yaw", ROBUSTNESS)[0].discrete(TS)
    with pytest.raises(ValueError, match="plant order"):
        certify(PIDGains(10.0, 50.0, 0.0).servo(50.0), [PITCH[0], yaw])
