"""The constrained offset-free MPC law on OSQP, exactly as it runs at 100 Hz (issue 10).

The law's model, cost, constraints and observer are those of :mod:`runtime.mpc_model` (its
docstring gives every equation). Per tick, with the measured ``y`` [rad], ``ydot`` [rad/s] and the
reference ``r``::

    1. observer correction   z = z⁻ + L ([y; ydot] - Cz z⁻),  z = [x̂; d̂]
    2. target                u_s = r/G - d̂,  x_s = x_s,unit r
    3. deviation state       w0 = [x̂ - x_s; u[k-1] - u_s, .., u[k-m] - u_s]
    4. QP (set up once)      q = F w0; if the unconstrained minimiser -H2^-1 q (computed as -(H2^-1 F) w0) lies in the box
                             [-u_max - u_s, u_max - u_s] it is the exact solution and OSQP is not called;
                             else OSQP.update(q, l, u) and OSQP solves, warm-started from the previous
                             plan shifted one sample (primal and dual), with polishing
    5. command               u = clamp(u_s + v_0, ±u_max)     (see the fallback chain below)
    6. observer prediction   z⁻ = Az z + Bz u[k-D]

What happens on each outcome (each use counted in :attr:`MpcLaw.counters`, the tick's in
:attr:`MpcLaw.last`, both in :data:`FALLBACKS`' words):

- the unconstrained minimiser is in the box → its first input (``"interior"``, no solve);
- OSQP ``solved`` → the plan's first input (``"qp"``);
- OSQP ``solved inaccurate`` → the same, flagged (``"inaccurate"``);
- anything else (iteration or time limit, a numerical failure) → the previous accepted plan,
  shifted by the samples since it was made (``"shifted"``), while it lasts (N - 1 samples);
- no plan left → the saturated LQR of the same model and weights, ``u = clamp(u_s - K w0)``
  (``"lqr"``), the MPC's unconstrained solution.

OSQP's settings (:data:`OSQP_SETTINGS`): ``eps_abs = eps_rel = 1e-7`` with solution polishing, so
that a constrained solution is the exact solution of its active set (OSQP polishes only a
solution with an active bound, which is why the interior case is taken first: OSQP would print a
line on each interior polish). A solve is bounded by ``max_iter = 400``, which is deterministic:
the same QP takes the same iterations on any machine. The runtime adds ``time_limit = 4 ms`` as a
safety net only (a solve measured 37 µs median, 105 µs p99 on this problem, so 4 ms is hit only
when the host stalls, and 4 ms leaves 6 ms of the 10 ms tick for the rest of the loop); each time
it fires is counted in :attr:`MpcLaw.time_limits` and the tick goes down the fallback chain.

A judge must not depend on the load of the machine it runs on: a time limit that fires on a
loaded host would make the same gain file pass on one run and fail on the next. So everything
that judges a law on OSQP (the design's re-check, :func:`tuner.design.mpc_search.osqp_check`) runs
:data:`JUDGE_SETTINGS`: the runtime's settings with the time limit off, iteration-bounded like the
runtime. The law never reads a clock: the solve time it reports is OSQP's own ``run_time``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse

from runtime.laws import LawOutput
from runtime.mpc_model import MpcMatrices, MpcModel, MpcTuning, build

__all__ = ["FALLBACKS", "JUDGE_SETTINGS", "OSQP_SETTINGS", "MpcGains", "MpcLaw", "MpcTick"]

FALLBACKS = ("interior", "qp", "inaccurate", "shifted", "lqr")
"""Where a tick's command came from, best first (module docstring)."""

OSQP_SETTINGS: dict[str, float | int | bool] = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "polishing": True,
    "polish_refine_iter": 3,
    "max_iter": 400,
    "time_limit": 4e-3,  # s: a safety net only, counted when it fires (module docstring)
    "warm_starting": True,
    "verbose": False,
}
"""OSQP's settings in the runtime (module docstring)."""

JUDGE_SETTINGS: dict[str, float | int | bool] = {**OSQP_SETTINGS, "time_limit": 1e10}
"""The runtime's settings without the wall-clock limit (1e10 s, OSQP's own "no limit"): what a judge runs (module docstring)."""

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_TIME_LIMIT = int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED)


@dataclass(frozen=True)
class MpcTick:
    """Telemetry of one tick: the solver's status text, its iterations, its run time [µs], and the fallback used."""

    status: str
    iterations: int
    solve_us: float
    fallback: str  #: one of :data:`FALLBACKS` (empty before the first tick)


@dataclass(frozen=True)
class MpcGains:
    """An MPC law as a gain file records it: the prediction model, the tuning and the box ``u_max`` [PWM].

    :meth:`law` builds the runnable :class:`MpcLaw` for a loop of sample time Ts [s] (validated there).
    """

    model: MpcModel
    tuning: MpcTuning
    u_max: float

    def law(self, sample_time: float, source: str = "mpc", settings: dict[str, float | int | bool] | None = None) -> MpcLaw:
        """The law on OSQP (``settings`` override :data:`OSQP_SETTINGS`)."""
        return MpcLaw(self.model, self.tuning, self.u_max, sample_time, source, dict(settings or {}))

    def matrices(self, sample_time: float, source: str = "mpc") -> MpcMatrices:
        """The law's matrices (:func:`runtime.mpc_model.build`), for the batched twin."""
        return build(self.model, self.tuning, self.u_max, sample_time, source)


@dataclass
class _State:
    z: np.ndarray  #: a-priori observer state [x; d]
    past: np.ndarray  #: u[k-1] .. u[k-m] [PWM]
    plan: np.ndarray | None = None  #: last accepted plan, absolute inputs [PWM]
    plan_age: int = 0  #: samples since it was made
    duals: np.ndarray | None = None


@dataclass
class MpcLaw:
    """One axis's MPC law: ``reset()`` on arm and disarm, ``step(y, ydot, r) -> LawOutput`` each tick.

    Built from a prediction model and a tuning (:func:`runtime.mpc_model.build`; a bad one is a
    :class:`plant.errors.InputError`); ``u_max`` [PWM]; ``sample_time`` the loop's Ts [s];
    ``settings`` overrides :data:`OSQP_SETTINGS` (tests ask for tighter tolerances).
    """

    model: MpcModel
    tuning: MpcTuning
    u_max: float
    sample_time: float
    source: str = "mpc"
    settings: dict[str, float | int | bool] = field(default_factory=dict)
    matrices: MpcMatrices = field(init=False)
    counters: dict[str, int] = field(init=False)
    time_limits: int = field(init=False)  #: solves the wall-clock safety net stopped (module docstring)
    last: MpcTick = field(init=False)

    def __post_init__(self) -> None:
        self.matrices = build(self.model, self.tuning, self.u_max, self.sample_time, self.source)
        m = self.matrices
        n = m.horizon
        self._solver = osqp.OSQP()
        self._solver.setup(
            scipy.sparse.csc_matrix(np.triu(m.h2)), np.zeros(n), scipy.sparse.identity(n, format="csc"),
            -np.full(n, m.u_max), np.full(n, m.u_max), **{**OSQP_SETTINGS, **self.settings},
        )  # fmt: skip
        self._hinv = np.linalg.inv(m.h2)
        self._hinv_f = self._hinv @ m.f  # the unconstrained minimiser is -(H2^-1 F) w0: one product per tick
        self._no_duals = np.zeros(n)
        self.counters = dict.fromkeys(FALLBACKS, 0)
        self.time_limits = 0
        self.reset()

    def reset(self) -> None:
        """Forget the observer state, the past commands and the plan (on arm and disarm)."""
        self._state = _State(np.zeros(4), np.zeros(self.matrices.memory))
        self.last = MpcTick("reset", 0, 0.0, "")

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        """One tick: y measured angle [rad] (yaw: rate [rad/s]), ydot measured rate [rad/s], r the reference.

        Returns the command ``u`` [PWM] within ±u_max. ``demand`` is the unclamped LQR command when
        the LQR fallback runs, else the plan's input clipped to the box (the QP's box is the clamp,
        so a solver tolerance of 1e-7 beyond it is no demand above the limit).
        """
        m, st = self.matrices, self._state
        n = m.horizon
        # 1. observer correction
        z = st.z + m.gain @ (np.array([y, ydot]) - m.cz @ st.z)
        # 2. target, 3. deviation state
        u_s = r * m.inv_gain - z[3]
        w0 = np.concatenate((z[:3] - m.xs_unit * r, st.past - u_s))
        # 4. QP
        lo = -m.u_max - u_s
        hi = m.u_max - u_s
        status, text, iterations, solve_us, x, duals = self._solve(w0, lo, hi, u_s)
        self.time_limits += int(status == _TIME_LIMIT)
        # 5. command, through the fallback chain
        if status in (_SOLVED, _INACCURATE) and x is not None and np.isfinite(x).all():
            fallback = ("interior" if text == "interior" else "qp") if status == _SOLVED else "inaccurate"
            plan = np.clip(x + u_s, -m.u_max, m.u_max)
            st.plan, st.plan_age, st.duals = plan, 0, np.asarray(duals, dtype=np.float64).copy()
            demand = float(plan[0])
        elif st.plan is not None and st.plan_age + 1 < n:
            fallback = "shifted"
            st.plan_age += 1
            demand = float(st.plan[st.plan_age])
        else:
            fallback = "lqr"
            st.plan = None
            demand = float(u_s - m.k @ w0)
        u = min(max(demand, -m.u_max), m.u_max)
        self.counters[fallback] += 1
        self.last = MpcTick(text, iterations, solve_us, fallback)
        # 6. observer prediction with the input that acts during the coming sample
        past = np.concatenate(([u], st.past[:-1]))
        acting = u if m.model.delay == 0 else st.past[m.model.delay - 1]
        st.z = m.az @ z + m.bz * acting
        st.past = past
        return LawOutput(u, demand, abs(demand) >= m.u_max)

    def _solve(
        self, w0: np.ndarray, lo: float, hi: float, u_s: float
    ) -> tuple[int, str, int, float, np.ndarray | None, np.ndarray | None]:
        """The QP's solution: ``(status, status text, iterations, solve µs, v, duals)``; the interior case without OSQP."""
        st = self._state
        unconstrained = -(self._hinv_f @ w0)
        if unconstrained.min() >= lo and unconstrained.max() <= hi:
            return _SOLVED, "interior", 0, 0.0, unconstrained, self._no_duals
        q = self.matrices.f @ w0
        n = q.shape[0]
        self._solver.update(q=q, l=np.full(n, lo), u=np.full(n, hi))  # only when OSQP is called: most ticks are interior
        if st.plan is not None:
            age = st.plan_age + 1
            shifted = np.concatenate((st.plan[age:], np.full(age, st.plan[-1])))
            duals = st.duals if st.duals is not None else np.zeros_like(q)
            self._solver.warm_start(x=np.clip(shifted - u_s, lo, hi), y=np.concatenate((duals[age:], np.zeros(age))))
        res = self._solver.solve(raise_error=False)
        return int(res.info.status_val), str(res.info.status), int(res.info.iter), float(res.info.run_time) * 1e6, res.x, res.y
