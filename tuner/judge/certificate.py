"""A quadratic-stability certificate of the sampled closed loop over the polytope of the uncertainty set's vertices (cvxpy LMIs).

Sampling many plants shows a design works on those plants; this module looks for one quadratic
Lyapunov function ``V(z) = z^T P z`` that shrinks by at least ``rho^2`` per sample on every
vertex closed loop ``A_i`` (:func:`tuner.judge.closed_loop.closed_loop_matrices`)::

    P ≻ 0,    A_i^T P A_i - rho^2 P ≺ 0    for every vertex i.

These LMIs are linear in P, so they then hold for every matrix in the convex hull of the ``A_i``,
even one that changes from sample to sample inside the hull: ``||z[k+1]||_P < rho ||z[k]||_P``.
The smallest such rho is found by bisection (each step one semidefinite problem, compiled once
with rho as a cvxpy parameter) and reported per sample and as the continuous-equivalent decay
rate ``-ln(rho) / Ts`` [1/s]. What a certificate covers, precisely, is :attr:`Certificate.covers`.

A common state. A Lyapunov function of the uncertain loop must be a function of the same
physical quantities at every vertex, so the vertices are expressed in *measured coordinates*
``[y, ydot, F, u[k-1] .. u[k-m], I, D]`` (``[y, F, ...]`` for a first-order plant such as yaw):
the output [rad] and its rate [rad/s] that the law measures, the actuator output F [N or N m],
the last m commands [PWM], and the law's integrator I and derivative term D [PWM]. (The plant's
controllable-canonical states of :func:`plant.models.augmented_state_space` would not do: there
``y = b0 x2``, so the same state means a different angle at each gain vertex.) For an all-pole
plant the continuous loop matrix is then affine in the plant coefficients and in 1/tau, so the
hull is close to the parameter box; the ZOH exponentials make the sampled loop only
approximately so. Delays 0..m share the state of the longest delay m: a delay-d loop keeps m - d
commands that nothing reads, which adds only eigenvalues at 0 (``buffer=m``); a delay-0 vertex is
the loop whose command acts at once while u[k-1] is merely remembered. Delays are vertices like
any other parameter: a matrix between a delay-0 and a delay-1 vertex splits the command between
this sample and the next. Vertices of different plant orders cannot share a state and are refused.

Conditioning. The loop runs at 100 Hz, so ``A_i ≈ I``: the LMI is written in delta form,
``(A^T P A - rho^2 P) / Ts = c P + F^T P + P F + Ts F^T P F`` with ``F = (A - I) / Ts`` and
``c = (1 - rho^2) / Ts``, which avoids the cancellation of two nearly equal terms in the solver's
data. The states mix radians and PWM, so all vertices are balanced first by one diagonal
similarity of powers of 2 (exact in floating point; quadratic stability is invariant under it).
The LMIs are homogeneous in P: P is normalised by ``P ⪯ I`` and the solver maximises the strict
margin m in ``P ⪰ m I`` and ``(A_i^T P A_i - rho^2 P) / Ts ⪯ -m I``, so a feasible P is as far
from the boundary as the solver can put it. The solver's P is then checked with numpy
eigenvalues (P positive definite and every ``A_i^T P A_i - rho^2 P`` negative definite by more
than its rounding error, in the balanced coordinates): the certificate holds only if that check
passes.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.models import DiscretePlant
from runtime.laws import ServoGains
from tuner.judge.closed_loop import closed_loop_matrices
from tuner.judge.lmi_direct import DirectLMI

__all__ = ["SOLVERS", "Certificate", "certify", "certify_matrices"]

FloatArray = NDArray[np.float64]

SOLVERS = ("CLARABEL", "SCS")  #: cvxpy's bundled conic solvers, tried in this order


@dataclass(frozen=True)
class Certificate:
    """The outcome of :func:`certify`: whether a common quadratic Lyapunov function was found, and for which rate.

    ``rho`` and ``decay_rate`` are None when the certificate does not hold.
    """

    holds: bool
    rho: float | None  #: guaranteed contraction of ||z||_P per sample (< 1)
    decay_rate: float | None  #: -ln(rho) / Ts [1/s], the continuous-equivalent guaranteed decay rate
    vertices: int  #: number of vertex closed-loop matrices
    max_vertex_radius: float  #: largest spectral radius over the vertices (no rho can be smaller)
    solver: str  #: cvxpy solver that produced P ("none" if no LMI was solved)
    covers: str  #: what exactly is (or is not) certified
    lyapunov: FloatArray | None = field(default=None, compare=False, repr=False)  #: P, in the state of ``covers``

    def as_dict(self) -> dict[str, Any]:
        """The gain file's ``certificate`` block (JSON-ready)."""
        return {
            "holds": self.holds,
            "rho": self.rho,
            "decay_rate": self.decay_rate,
            "vertices": self.vertices,
            "max_vertex_radius": self.max_vertex_radius,
            "solver": self.solver,
            "covers": self.covers,
        }


def certify(servo: ServoGains, plants: Sequence[DiscretePlant], *, tol: float = 1e-5) -> Certificate:
    """Certify ``servo`` on the polytope spanned by the closed loops of ``plants`` (the uncertainty set's vertices).

    Parameters
    ----------
    servo : canonical law parameters (the clamp ``u_max`` is not part of the certificate)
    plants : vertex plants of one axis, e.g. ``[s.discrete(Ts) for s in plant.uncertainty.scenarios(...)]``;
        one sample time and plant order, delays may differ
    tol : bisection tolerance on rho

    Examples
    --------
    >>> from plant.rig import load_rig
    >>> from plant.uncertainty import scenarios
    >>> from runtime.laws import PIDGains
    >>> rig = load_rig("paper")
    >>> plants = [s.discrete(rig.sample_time) for s in scenarios(rig, "yaw")]
    >>> certify(PIDGains(10.0, 50.0, 0.0).servo(50.0), plants).holds
    True
    """
    if not plants:
        raise ValueError("certify needs at least one vertex plant")
    times = {p.sample_time for p in plants}
    orders = {p.phi.shape[0] for p in plants}
    if len(times) != 1 or len(orders) != 1:
        raise ValueError(f"vertices must share one sample time and plant order: {sorted(times)} s, {sorted(orders)} states")
    m = max(p.delay for p in plants)
    matrices = [_measured(closed_loop_matrices(servo, p, buffer=m).a, p) for p in plants]
    measured = "[y, ydot, F" if orders.pop() == 3 else "[y, F"
    commands = f", u[k-1]..u[k-{m}]" if m > 1 else ", u[k-1]" if m == 1 else ""
    state = f"{measured}{commands}, I, D]"
    if m:
        state += f" (delays {sorted({p.delay for p in plants})} share a {m}-sample command buffer)"
    return certify_matrices(matrices, times.pop(), state=state, tol=tol)


def certify_matrices(matrices: Sequence[FloatArray], sample_time: float, *, state: str = "z", tol: float = 1e-5) -> Certificate:
    """Find the smallest rho for which ``P ≻ 0, A_i^T P A_i - rho^2 P ≺ 0`` holds for every ``A_i`` (bisection on rho).

    Parameters
    ----------
    matrices : vertex matrices A_i, all (N, N), in one common state
    sample_time : Ts [s], to express rho as a decay rate [1/s]
    state : what the state is, quoted in :attr:`Certificate.covers`
    tol : bisection tolerance on rho
    """
    mats = [np.asarray(a, dtype=float) for a in matrices]
    radius = max(float(np.max(np.abs(np.linalg.eigvals(a)))) for a in mats)
    if radius >= 1.0:
        return _fails(len(mats), radius, "none", f"a vertex closed loop is unstable (spectral radius {radius:.6g} >= 1)")
    scale = _balancing(mats)
    balanced = [a * scale[None, :] / scale[:, None] for a in mats]  # T^-1 A T with T = diag(scale)
    lmi = _Lmi(balanced, sample_time)
    lo, hi = radius, 1.0 - tol  # start below 1 so that a certificate that holds always has rho < 1
    best = lmi.solve(hi)
    if best is None:
        why = f"no common quadratic Lyapunov function was found for the hull (max vertex spectral radius {radius:.6g} < 1)"
        return _fails(len(mats), radius, lmi.solver, why)
    p_hat, solver = best, lmi.solver
    hi = _tightest(p_hat, balanced, hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        found = lmi.solve(mid)
        if found is None:
            lo = mid
        else:
            p_hat, solver = found, lmi.solver
            hi = _tightest(p_hat, balanced, mid)
    lyapunov = p_hat / scale[:, None] / scale[None, :]  # P = T^-1 P_hat T^-1
    decay = -math.log(hi) / sample_time
    covers = (
        f"quadratic stability, ||z[k+1]||_P < {hi:.6g} ||z[k]||_P (decay rate {decay:.4g} 1/s), of z[k+1] = A z[k] for every "
        f"A in the convex hull of the {len(mats)} vertex closed-loop matrices, also when A changes inside the hull from one "
        f"sample to the next; z = {state}. The unsaturated loop only: the ±u_max clamp and the anti-windup hold are not "
        "covered. The hull is not the parameter box: the sampled loop is not affine in the plant coefficients and the "
        "actuator lag (ZOH exponentials), so a plant inside the box maps into the hull only approximately; delays are "
        "vertices too (a matrix between two delays splits the command between samples)."
    )
    return Certificate(True, hi, decay, len(mats), radius, solver, covers, lyapunov)


def _measured(loop: FloatArray, plant: DiscretePlant) -> FloatArray:
    """``loop`` in measured coordinates: the plant states replaced by [y, ydot, F] (second order) or [y, F] (first order)."""
    n = plant.phi.shape[0]
    rows = [*[plant.cy, plant.cd][: n - 1], np.eye(n)[-1]]  # the actuator output F is the last plant state
    t = np.eye(loop.shape[0])
    t[:n, :n] = np.array(rows)
    if np.linalg.cond(t) > 1e12:
        raise ValueError("the plant's output and rate do not determine its state (a pole-zero cancellation)")
    return np.asarray(t @ loop @ np.linalg.inv(t))


def _fails(vertices: int, radius: float, solver: str, why: str) -> Certificate:
    if radius >= 1.0:
        return Certificate(False, None, None, vertices, radius, solver, f"no stability proof: {why}")
    said = (
        f"no stability proof beyond the vertices: {why}. Each of the {vertices} vertex closed loops is stable on its own "
        "(the step judgement sees that too); what is not proven is stability for every plant between the vertices and "
        "for a plant that changes while it runs. This is not a sign of instability: one quadratic Lyapunov function "
        "for all vertices is a sufficient condition, often too strict for a wide uncertainty set"
    )
    return Certificate(False, None, None, vertices, radius, solver, said)


def _balancing(mats: Sequence[FloatArray]) -> FloatArray:
    """Diagonal scaling (powers of 2) that balances the elementwise largest |A_i - I|."""
    eye = np.eye(mats[0].shape[0])
    envelope = np.max(np.abs(np.stack([a - eye for a in mats])), axis=0)
    _, (scale, _) = scipy.linalg.matrix_balance(envelope, permute=False, separate=True)
    return np.asarray(scale, dtype=float)


class _Lmi:
    """The LMIs solved by Clarabel directly (:mod:`tuner.judge.lmi_direct`, no cvxpy compilation); through cvxpy
    (:class:`_LyapunovLMI`: Clarabel, then SCS) from the first solve that ends without a usable point."""

    def __init__(self, mats: Sequence[FloatArray], sample_time: float) -> None:
        self.direct = DirectLMI(mats, sample_time, _verified)
        self.mats, self.sample_time = mats, sample_time
        self.fallback: _LyapunovLMI | None = None
        self.solver = DirectLMI.solver

    def solve(self, rho: float) -> FloatArray | None:
        if self.fallback is None:
            try:
                return self.direct.solve(rho)
            except RuntimeError:
                self.fallback = _LyapunovLMI(self.mats, self.sample_time)
        found = self.fallback.solve(rho)
        self.solver = self.fallback.solver
        return found


class _LyapunovLMI:
    """The LMIs at a given rho in delta form, compiled once (c = (1 - rho^2) / Ts is a cvxpy parameter)."""

    def __init__(self, mats: Sequence[FloatArray], sample_time: float) -> None:
        import cvxpy as cp  # only here: the fallback is rare, and importing cvxpy costs every `tune design` 0.2 s

        self.cp = cp
        size = mats[0].shape[0]
        eye = np.eye(size)
        self.mats = mats
        self.p = cp.Variable((size, size), symmetric=True)
        self.margin = cp.Variable()
        self.c = cp.Parameter()
        constraints = [self.p << eye, self.p >> self.margin * eye]
        for a in mats:
            f = (a - eye) / sample_time
            decrease = self.c * self.p + f.T @ self.p + self.p @ f + sample_time * (f.T @ self.p @ f)
            constraints.append(0.5 * (decrease + decrease.T) << -self.margin * eye)
        self.problem = cp.Problem(cp.Maximize(self.margin), constraints)
        self.sample_time = sample_time
        self.solver = SOLVERS[0]

    def solve(self, rho: float) -> FloatArray | None:
        """A P (balanced coordinates) that passes the numpy check at ``rho``, or None."""
        cp = self.cp
        self.c.value = (1.0 - rho * rho) / self.sample_time
        for name in SOLVERS:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # "may be inaccurate": the numpy check below decides
                    self.problem.solve(solver=name)  # type: ignore[no-untyped-call]
            except cp.error.SolverError:
                continue
            self.solver = name
            if self.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.p.value is None:
                continue
            if self.margin.value is None or self.margin.value <= 0.0:
                return None  # P = 0 is always feasible with margin 0: no strict solution exists
            p = 0.5 * (self.p.value + self.p.value.T)
            return p if _verified(p, self.mats, rho) else None
        return None


def _verified(p: FloatArray, mats: Sequence[FloatArray], rho: float) -> bool:
    """The a-posteriori check with numpy: P ≻ 0 and A^T P A - rho^2 P ≺ 0 by more than rounding, for every vertex."""
    eig_p = np.linalg.eigvalsh(p)
    if eig_p[0] <= 0.0:
        return False
    unit = np.finfo(float).eps * p.shape[0]
    for a in mats:
        m = a.T @ p @ a - rho * rho * p
        rounding = 8.0 * unit * eig_p[-1] * max(1.0, float(np.linalg.norm(a, 2))) ** 2
        if np.linalg.eigvalsh(0.5 * (m + m.T))[-1] >= -rounding:
            return False
    return True


def _tightest(p: FloatArray, mats: Sequence[FloatArray], rho: float) -> float:
    """The smallest rho' <= rho that ``p`` itself proves (generalised eigenvalues of (A^T P A, P)), if it passes the check."""
    achieved = math.sqrt(max(float(scipy.linalg.eigh(a.T @ p @ a, p, eigvals_only=True)[-1]) for a in mats))
    candidate = achieved * (1.0 + 1e-9)
    return candidate if candidate < rho and _verified(p, mats, candidate) else rho
