"""The unsaturated sampled closed loop as one linear system: ZOH plant, computational delay and the servo law.

This is the loop :func:`tuner.judge.evaluator.evaluate` simulates, written as matrices: at tick k the law
of :func:`runtime.laws.servo_step` (Eq. 24, Fig. 15, Fig. 17 in canonical form) measures
``y_k = Cy x_k`` and ``ydot_k = Cd x_k`` and computes, integrate-first::

    D_k = a D_{k-1} - (1 - a) kd ydot_k,      a = tf / (tf + Ts)
    I_k = I_{k-1} + ki Ts (r - y_k)
    u_k = kr r - ky y_k + I_k + D_k

and the plant steps ``x_{k+1} = Phi x_k + Gamma u_{k-delay}`` (:class:`plant.models.DiscretePlant`).
With the state ``z_k = [x_k, u_{k-1}, ..., u_{k-m}, I_{k-1}, D_{k-1}]`` (the law's stored state
before tick k, and the last m commands) the loop is::

    z_{k+1} = Acl z_k + Bcl r_k,      [y_k, u_k] = Ccl z_k + Dcl r_k

``Dcl`` is not zero: the demand u_k responds to r_k within the same tick (``kr + ki Ts``). The
±u_max clamp and the anti-windup hold are left out, so this is the loop only while it does not
saturate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from plant.models import DiscretePlant
from runtime.laws import ServoGains

__all__ = ["ClosedLoop", "closed_loop_matrices"]

FloatArray = NDArray[np.float64]


class ClosedLoop(NamedTuple):
    """State-space matrices of the sampled closed loop (input r, outputs [y, u]); unpacks as ``a, b, c, d``."""

    a: FloatArray  #: Acl (N, N), N = n + m + 2
    b: FloatArray  #: Bcl (N, 1)
    c: FloatArray  #: Ccl (2, N): rows y [rad or rad/s] and the demand u [PWM]
    d: FloatArray  #: Dcl (2, 1)


def closed_loop_matrices(servo: ServoGains, plant: DiscretePlant, *, buffer: int | None = None) -> ClosedLoop:
    """The unsaturated closed loop of ``servo`` on ``plant`` at the plant's sample time.

    Parameters
    ----------
    servo : canonical law parameters (``u_max`` is not used: the loop is the unsaturated one)
    plant : ZOH plant with its computational delay [samples]
    buffer : number m >= ``plant.delay`` of past commands kept in the state (default
        ``plant.delay``). A longer buffer than the delay adds states that nothing reads, so the
        loop gains only eigenvalues at 0; it lets loops with different delays share one state
        (see :mod:`tuner.judge.certificate`).

    Returns
    -------
    ClosedLoop
        ``(Acl, Bcl, Ccl, Dcl)`` on the state ``[x (n), u_{k-1} .. u_{k-m}, I_{k-1} [PWM], D_{k-1} [PWM]]``.
    """
    m = plant.delay if buffer is None else buffer
    if m < plant.delay:
        raise ValueError(f"buffer {m} is shorter than the delay {plant.delay}")
    n = plant.phi.shape[0]
    ts = plant.sample_time
    a = servo.tf / (servo.tf + ts)
    cy = np.asarray(plant.cy, dtype=float)
    cd = np.asarray(plant.cd, dtype=float)
    ix, ii, idd = slice(0, n), n + m, n + m + 1
    size = n + m + 2

    # The law's new states and the demand, each as a row on z plus a gain on r.
    d_row = np.zeros(size)
    d_row[ix] = -(1.0 - a) * servo.kd * cd
    d_row[idd] = a
    i_row = np.zeros(size)
    i_row[ix] = -servo.ki * ts * cy
    i_row[ii] = 1.0
    i_r = servo.ki * ts
    u_row = i_row + d_row
    u_row[ix] -= servo.ky * cy
    u_r = servo.kr + i_r

    big_a = np.zeros((size, size))
    big_b = np.zeros(size)
    big_a[ix, ix] = plant.phi
    gamma = np.asarray(plant.gamma, dtype=float)
    if plant.delay == 0:
        big_a[ix, :] += np.outer(gamma, u_row)
        big_b[ix] = gamma * u_r
    else:
        big_a[ix, n + plant.delay - 1] = gamma
    if m > 0:
        big_a[n, :] = u_row
        big_b[n] = u_r
        big_a[n + 1 : n + m, n : n + m - 1] = np.eye(m - 1)
    big_a[ii, :] = i_row
    big_b[ii] = i_r
    big_a[idd, :] = d_row

    big_c = np.zeros((2, size))
    big_c[0, ix] = cy
    big_c[1, :] = u_row
    big_d = np.array([[0.0], [u_r]])
    return ClosedLoop(big_a, big_b.reshape(-1, 1), big_c, big_d)
