"""A gain file's law and its sampled loop on one scenario as linear state-space matrices (python-control, MATLAB, C).

Three systems, all discrete at the rig's sample time Ts, all without the ±u_max clamp and the
anti-windup hold (the law while nothing saturates):

- **controller**: the law from its measurements to its command. The constant-reference laws (PID, PI,
  LQR, LQR-FF: :func:`runtime.laws.servo_step` with ``rdot = u_ff = 0``) take ``m = [r, y, ydot]``;
  their state is the law's stored ``[I, D]`` [PWM] before the tick, integrate-first::

      xc[k+1] = [[1, 0], [0, a]] xc[k] + [[ki Ts, -ki Ts, 0], [0, 0, -(1 - a) kd]] m[k]
      u[k]    = [1, a] xc[k] + [kr + ki Ts, -(ky + ki Ts), -(1 - a) kd] m[k],      a = tf / (tf + Ts)

  The 2-DOF law's reference is a trajectory in time, not a linear filter of r, and the MPC's target
  comes from a QP: for those the controller is their linear feedback at r = 0 from ``m = [y, ydot]``
  (:mod:`tuner.judge.linear_law`: a 2-DOF law's PID, an MPC's unconstrained law), the one the margins judge.
- **closed loop** (constant-reference laws only): from the step ``r`` to ``[y, u]``, the loop the
  evaluator simulates (:func:`tuner.judge.closed_loop.closed_loop_matrices`: ZOH plant, actuator lag,
  computational delay, the law), so its step response is the judged one while ``|u| <= u_max``.
- **loop at the actuator input**: ``L(z) = -z^-D K(z) [Py(z); Pd(z)]`` (:mod:`tuner.judge.margins`), the
  loop the judge's margins are taken on, with python-control's negative-feedback convention: the closed
  loop is ``feedback(L, 1)`` and ``control.stability_margins(L)`` are its margins. Every family has one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from plant.models import DiscretePlant
from runtime.laws import ServoGains
from tuner.judge.closed_loop import closed_loop_matrices
from tuner.judge.linear_law import linear_law

if TYPE_CHECKING:
    import control

    from tuner.gainfile import GainFile

__all__ = ["SERVO_FAMILIES", "Matrices", "closed_loop_of", "controller_of", "loop_at_input_of"]

SERVO_FAMILIES = ("pid", "pi", "lqr", "lqr-ff")
"""The constant-reference laws: their closed loop from r is linear (the 2-DOF's and the MPC's are not)."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Matrices:
    """``x[k+1] = a x[k] + b in[k]``, ``out[k] = c x[k] + d in[k]`` at ``sample_time`` [s], signals named."""

    a: FloatArray  #: (n, n)
    b: FloatArray  #: (n, inputs)
    c: FloatArray  #: (outputs, n)
    d: FloatArray  #: (outputs, inputs)
    sample_time: float  #: Ts [s]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]

    def to_control(self) -> control.StateSpace:
        """The python-control ``StateSpace`` (discrete, ``dt = sample_time``) with these signal names."""
        import control

        return control.ss(
            self.a, self.b, self.c, self.d, self.sample_time,
            inputs=list(self.inputs), outputs=list(self.outputs), states=list(self.states),
        )  # fmt: skip

    def as_dict(self) -> dict[str, object]:
        """Plain lists, for JSON and MAT files."""
        return {
            "A": self.a.tolist(), "B": self.b.tolist(), "C": self.c.tolist(), "D": self.d.tolist(),
            "Ts": self.sample_time, "inputs": list(self.inputs), "outputs": list(self.outputs), "states": list(self.states),
        }  # fmt: skip


def controller_of(gain_file: GainFile) -> Matrices:
    """The law of ``gain_file`` as a linear controller (module docstring): ``m = [r, y, ydot]``; 2-DOF, MPC: ``[y, ydot]``."""
    ts = gain_file.sample_time
    law = gain_file.servo()
    if isinstance(law, ServoGains):
        a = law.tf / (law.tf + ts)
        kit = law.ki * ts
        kdd = (1.0 - a) * law.kd
        return Matrices(
            np.diag([1.0, a]),
            np.array([[kit, -kit, 0.0], [0.0, 0.0, -kdd]]),
            np.array([[1.0, a]]),
            np.array([[law.kr + kit, -(law.ky + kit), -kdd]]),
            ts, ("r", "y", "ydot"), ("u",), ("I", "D"),
        )  # fmt: skip
    lin = linear_law(law, ts)
    n = lin.a.shape[0]
    return Matrices(
        np.asarray(lin.a, float).reshape(n, n), np.asarray(lin.b, float).reshape(n, 2), np.asarray(lin.c, float).reshape(1, n),
        np.asarray(lin.d, float).reshape(1, 2), ts, ("y", "ydot"), ("u",), tuple(f"xc{i}" for i in range(n)),
    )  # fmt: skip


def closed_loop_of(gain_file: GainFile, plant: DiscretePlant) -> Matrices:
    """The unsaturated sampled closed loop of a constant-reference law on ``plant``: input r, outputs ``[y, u]``."""
    law = gain_file.servo()
    from runtime.robust_ff import RobustFfGains

    if isinstance(law, RobustFfGains):  # linear in r without its clamp: FIR, reference model, observer (issue 23)
        from tuner.robust_ff_loop import robust_ff_closed_loop

        a, b, c, d, states = robust_ff_closed_loop(law, plant)
        return Matrices(a, b, c, d, plant.sample_time, ("r",), ("y", "u"), states)
    if not isinstance(law, ServoGains):
        raise InputError(
            gain_file.source or "gain file", "controller", gain_file.controller,
            f"one of {', '.join(SERVO_FAMILIES)} for a closed loop from r (a {gain_file.controller} law's reference is "
            "not a linear filter of r; its controller and its loop at the actuator input are linear)",
        )  # fmt: skip
    a, b, c, d = closed_loop_matrices(law, plant)
    n = plant.phi.shape[0]
    states = (*(f"x{i}" for i in range(n)), *(f"u[k-{j}]" for j in range(1, plant.delay + 1)), "I", "D")
    return Matrices(a, b, c, d, plant.sample_time, ("r",), ("y", "u"), states)


def loop_at_input_of(gain_file: GainFile, plant: DiscretePlant) -> Matrices:
    """``L = -z^-D K [Py; Pd]`` of the law on ``plant``, broken at the actuator input (module docstring)."""
    ctl = controller_of(gain_file)
    if ctl.inputs[0] == "r":  # the reference is 0 in the broken loop
        ctl = Matrices(ctl.a, ctl.b[:, 1:], ctl.c, ctl.d[:, 1:], ctl.sample_time, ctl.inputs[1:], ctl.outputs, ctl.states)
    n, dl = plant.phi.shape[0], plant.delay
    npl = n + dl
    ap = np.zeros((npl, npl))
    bp = np.zeros((npl, 1))
    ap[:n, :n] = plant.phi
    if dl == 0:
        bp[:n, 0] = plant.gamma
    else:  # the delay line u[k-1] .. u[k-D]: the plant takes the oldest
        ap[:n, n + dl - 1] = plant.gamma
        bp[n, 0] = 1.0
        for j in range(1, dl):
            ap[n + j, n + j - 1] = 1.0
    cm = np.zeros((2, npl))
    cm[0, :n], cm[1, :n] = plant.cy, plant.cd
    nc = ctl.a.shape[0]
    a = np.zeros((npl + nc, npl + nc))
    a[:npl, :npl] = ap
    a[npl:, :npl] = ctl.b @ cm
    a[npl:, npl:] = ctl.a
    b = np.vstack((bp, np.zeros((nc, 1))))
    c = -np.hstack((ctl.d @ cm, ctl.c))
    states = (*(f"x{i}" for i in range(n)), *(f"u[k-{j}]" for j in range(1, dl + 1)), *ctl.states)
    return Matrices(a, b, c, np.zeros((1, 1)), plant.sample_time, ("u_in",), ("-u",), states)
