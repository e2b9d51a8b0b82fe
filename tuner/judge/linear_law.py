"""Each law without active constraints as a linear controller: a discrete state space from the measurements to the command.

The loop's robustness is judged on the loop broken at the actuator input (:mod:`tuner.judge.margins`),
so every law is written as the linear system it is while nothing clamps, with the reference at 0::

    xc[k+1] = Ak xc[k] + Bk m[k],     u[k] = Ck xc[k] + Dk m[k],     m = [y [rad], ydot [rad/s]]

- The servo laws (PID, PI, LQR, LQR-FF of :mod:`runtime.laws`, and the feedback of the 2-DOF law of
  :mod:`runtime.model_following`, whose reference model only shapes ``r``): the state is the law's
  stored ``[I, D]`` [PWM]; integrate-first, ``I_k = I_{k-1} - ki Ts y_k``, ``D_k = a D_{k-1} - (1 - a) kd ydot_k``
  with ``a = tf / (tf + Ts)``, and ``u_k = -ky y_k + I_k + D_k``. The reference gain ``kr`` and any
  feedforward act outside the loop and do not enter it.
- The MPC (:mod:`runtime.mpc`) while no bound of its QP is active: the QP's minimiser is
  ``V = -H2^-1 F w0``, so the applied input is ``u = u_s - kq w0`` with ``kq`` the first row of
  ``H2^-1 F`` (the LQR gain of the same weights, as the terminal cost is the Riccati solution). With
  r = 0 the target is ``u_s = -d̂``, ``x_s = 0``. The state is the observer's a-priori ``z⁻ = [x̂; d̂]``
  and the law's past commands ``u[k-1] .. u[k-m]``; correction, command and prediction are those of
  :meth:`runtime.mpc.MpcLaw.step`, substituted into one another.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.mpc_model import MpcMatrices
from runtime.robust_ff import RobustFfGains

__all__ = ["LinearLaw", "linear_law", "mpc_linear_law", "servo_linear_law"]

FloatArray = NDArray[np.float64]


class LinearLaw(NamedTuple):
    """``xc+ = a xc + b m``, ``u = c xc + d m`` with ``m = [y, ydot]``; unpacks as ``a, b, c, d``."""

    a: FloatArray  #: (nc, nc)
    b: FloatArray  #: (nc, 2)
    c: FloatArray  #: (nc,)
    d: FloatArray  #: (2,) [PWM/rad, PWM s/rad]


def servo_linear_law(servo: ServoGains, sample_time: float) -> LinearLaw:
    """The canonical servo law of :func:`runtime.laws.servo_step` at r = 0, unclamped; state ``[I, D]`` [PWM]."""
    ts = sample_time
    a = servo.tf / (servo.tf + ts)
    kit = servo.ki * ts
    kdd = (1.0 - a) * servo.kd
    return LinearLaw(
        np.diag([1.0, a]),
        np.array([[-kit, 0.0], [0.0, -kdd]]),
        np.array([1.0, a]),
        np.array([-(servo.ky + kit), -kdd]),
    )


def mpc_linear_law(m: MpcMatrices) -> LinearLaw:
    """The MPC of ``m`` while its QP has no active bound, at r = 0; state ``[z⁻ (4), u[k-1] .. u[k-mem]]``."""
    kq = np.linalg.solve(m.h2, m.f)[0]  # v0 = -kq w0: the first input of the QP's minimiser
    kx, kb = kq[:3], kq[3:]
    mem = m.memory
    nc = 4 + mem
    # w0 = [z[:3]; past - u_s], u_s = -z[3]: u = u_s - kq w0 = g z - kb past
    g = np.concatenate((-kx, [-(1.0 + kb.sum())]))
    corr = np.eye(4) - m.gain @ m.cz  # z = corr z⁻ + L meas
    c = np.concatenate((g @ corr, -kb))
    d = g @ m.gain
    mz = np.zeros((4, nc))
    mz[:, :4] = corr
    a = np.zeros((nc, nc))
    b = np.zeros((nc, 2))
    a[:4] = m.az @ mz
    b[:4] = m.az @ m.gain
    delay = m.model.delay
    if delay == 0:  # the observer predicts with the command it has just computed
        a[:4] += np.outer(m.bz, c)
        b[:4] += np.outer(m.bz, d)
    else:
        a[:4, 4 + delay - 1] += m.bz
    a[4] = c
    b[4] = d
    for i in range(1, mem):
        a[4 + i, 4 + i - 1] = 1.0
    return LinearLaw(a, b, c, d)


def linear_law(gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains, sample_time: float) -> LinearLaw:
    """The linear law of any family (module docstring): a 2-DOF law's feedback, an MPC's unconstrained law.

    A robust-ff law (:mod:`runtime.robust_ff`) at r = 0 is the MPC's unconstrained law of the same model and weights.
    """
    if isinstance(gains, MpcGains | RobustFfGains):
        return mpc_linear_law(gains.matrices(sample_time))
    if isinstance(gains, ModelFollowingGains):
        return servo_linear_law(gains.feedback, sample_time)
    return servo_linear_law(gains, sample_time)
