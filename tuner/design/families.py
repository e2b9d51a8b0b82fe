"""Controller families the tuner searches: their parameters, bounds, and the map to the law's gains.

A family maps a parameter vector ``theta`` to the canonical law parameters of
:class:`runtime.laws.ServoGains` (rows ``[kr, ky, ki, kd, tf, u_max]``). Searches run in the unit
cube; :meth:`Family.from_unit` maps it to ``theta`` (log-uniform where the bound is logarithmic).
Bounds are wide enough that the paper's hand-picked values are inside: Table 2's PID
(18, 50, kd ≈ 7.9) and §4.3.1's Q = diag(70, 5, 250), R = 0.1.

The model-following 2-DOF family (``2dof``, :mod:`runtime.model_following`) searches the trajectory
duration T and the PID (PI on yaw) feedback on the tracking error; its feedforward model is the
rig's nominal model and is NOT searched: a variant that also searched it passed every vertex and
failed interior plants with 13 % overshoot (issue 10). Its candidates bring a reference profile
per T (:meth:`Family.profiles`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from plant.rig import Rig
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains, NominalModel
from tuner.design.lqr import design_model, lqr_gains_batch
from tuner.judge.feedforward import nominal_model, unit_profiles

__all__ = ["MODEL_UNITS", "Family", "family", "model_record"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Family:
    """One controller family on one axis of one rig."""

    controller: str  #: "pid", "pi", "lqr", "lqr-ff" or "2dof"
    axis: str
    names: tuple[str, ...]  #: parameter names, e.g. ("kp", "ki", "kd", "tf")
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    log: tuple[bool, ...]  #: log-uniform in the unit cube
    u_max: float  #: law output limit [PWM]
    a: FloatArray | None = None  #: LQR design model (Riccati families only)
    b: FloatArray | None = None
    model: NominalModel | None = None  #: the 2-DOF family's nominal model (feedforward and reference)

    @property
    def dim(self) -> int:
        """Number of searched parameters."""
        return len(self.names)

    def from_unit(self, x: FloatArray) -> FloatArray:
        """Map points of the unit cube (M, dim) to parameters."""
        lo, hi, lg = np.array(self.lower), np.array(self.upper), np.array(self.log)
        lin = lo + x * (hi - lo)
        with np.errstate(divide="ignore"):
            logv = np.exp(np.log(np.where(lg, lo, 1.0)) + x * (np.log(np.where(lg, hi, 1.0)) - np.log(np.where(lg, lo, 1.0))))
        return np.asarray(np.where(lg, logv, lin), dtype=np.float64)

    def to_unit(self, theta: FloatArray) -> FloatArray:
        """Inverse of :meth:`from_unit`."""
        lo, hi, lg = np.array(self.lower), np.array(self.upper), np.array(self.log)
        with np.errstate(divide="ignore", invalid="ignore"):
            logx = (np.log(np.maximum(theta, 1e-300)) - np.log(np.where(lg, lo, 1.0))) / (
                np.log(np.where(lg, hi, 2.0)) - np.log(np.where(lg, lo, 1.0))
            )
        return np.asarray(np.where(lg, logx, (theta - lo) / (hi - lo)), dtype=np.float64)

    def servo_rows(self, theta: FloatArray) -> FloatArray:
        """Law parameters (M, 6) for parameter rows (M, dim); NaN rows where a Riccati solve fails."""
        th = np.atleast_2d(theta)
        m = th.shape[0]
        out = np.zeros((m, 6))
        out[:, 5] = self.u_max
        if self.controller == "2dof":
            out[:, 0] = out[:, 1] = th[:, 1]
            out[:, 2] = th[:, 2]
            if th.shape[1] > 3:
                out[:, 3] = th[:, 3]
                out[:, 4] = th[:, 4]
            return out
        if self.controller in ("pid", "pi"):
            out[:, 0] = out[:, 1] = th[:, 0]
            out[:, 2] = th[:, 1]
            if self.controller == "pid":
                out[:, 3] = th[:, 2]
                out[:, 4] = th[:, 3]
            return out
        assert self.a is not None and self.b is not None
        n = self.a.shape[0]
        k = lqr_gains_batch(self.a, self.b, th[:, : n + 1], th[:, n + 1])
        out[:, 1] = k[:, 0]
        out[:, 2] = k[:, -1]
        if n == 2:
            out[:, 3] = k[:, 1]
        if self.controller == "lqr-ff":
            out[:, 0] = th[:, n + 2]
        return out

    def profiles(self, theta: FloatArray, n: int) -> FloatArray | None:
        """Unit-step reference profiles (M, n, 3) of parameter rows (M, dim); None for a constant-reference family."""
        if self.model is None:
            return None
        return unit_profiles(self.model, np.atleast_2d(theta)[:, 0], n)

    def law(self, theta: FloatArray) -> ServoGains | ModelFollowingGains:
        """The law of one parameter vector, as the runtime runs it."""
        servo = ServoGains(*(float(v) for v in self.servo_rows(theta)[0]))
        if self.model is None:
            return servo
        return ModelFollowingGains(servo, float(np.atleast_1d(theta)[0]), self.model)

    def gains(self, theta: FloatArray) -> tuple[dict[str, Any], dict[str, Any]]:
        """The gain file's ``gains`` block and the design parameters (Q, R) for one parameter vector."""
        row = self.servo_rows(theta)[0]
        if self.controller == "2dof":
            assert self.model is not None
            g2: dict[str, Any] = {"T": float(np.atleast_1d(theta)[0]), "kp": float(row[0]), "ki": float(row[2])}
            if self.axis != "yaw":
                g2 |= {"kd": float(row[3]), "tf": float(row[4])}
            return g2 | {"model": model_record(self.model)}, {}
        if self.controller in ("pid", "pi"):
            return {"kp": float(row[0]), "ki": float(row[2]), "kd": float(row[3]), "tf": float(row[4])}, {}
        assert self.a is not None
        n = self.a.shape[0]
        k = [float(row[1])] + ([float(row[3])] if n == 2 else [])
        g: dict[str, Any] = {"K": k, "ki": float(row[2])}
        if self.controller == "lqr-ff":
            g["kff"] = float(row[0])
        return g, {"Q": [float(v) for v in theta[: n + 1]], "R": [float(theta[n + 1])]}


def family(controller: str, axis: str, rig: Rig) -> Family:
    """The searched family of ``controller`` on ``axis`` of ``rig``."""
    u_max = rig.u_max
    if controller == "pid":
        if axis == "yaw":
            raise InputError(
                "option", "controller", controller, "pi, lqr or lqr-ff on yaw (a rate loop has no measured derivative)"
            )
        return Family(
            "pid",
            axis,
            ("kp", "ki", "kd", "tf"),
            (0.5, 0.5, 0.05, 0.0),
            (300.0, 1000.0, 60.0, 0.1),
            (True, True, True, False),
            u_max,
        )
    if controller == "pi":
        return Family("pi", axis, ("kp", "ki"), (0.1, 0.1), (300.0, 1000.0), (True, True), u_max)
    if controller in ("lqr", "lqr-ff"):
        _, tf = rig.nominal_model(axis)
        a, b = design_model(tf, rig.actuator(axis).gain, rig.source)
        if a.shape[0] == 2:
            names: tuple[str, ...] = ("q_theta", "q_rate", "q_integral", "r")
            lo: tuple[float, ...] = (0.1, 0.01, 0.1, 1e-3)
            hi: tuple[float, ...] = (1e4, 1e3, 1e5, 1e2)
        else:
            names, lo, hi = ("q_rate", "q_integral", "r"), (0.01, 0.1, 1e-3), (1e4, 1e5, 1e2)
        lg = (True,) * len(names)
        if controller == "lqr-ff":
            names, lo, hi, lg = (*names, "kff"), (*lo, 0.1), (*hi, 500.0), (*lg, True)
        return Family(controller, axis, names, lo, hi, lg, u_max, a, b)
    if controller == "2dof":
        model = nominal_model(rig, axis)
        if axis == "yaw":  # a rate loop: PI feedback on the rate error (no measured derivative)
            return Family(
                "2dof", axis, ("T", "kp", "ki"), (0.2, 0.1, 0.1), (8.0, 300.0, 1000.0), (True, True, True), u_max, model=model
            )
        return Family(
            "2dof",
            axis,
            ("T", "kp", "ki", "kd", "tf"),
            (0.2, 0.5, 0.5, 0.05, 0.0),
            (3.0, 300.0, 1000.0, 60.0, 0.1),
            (True, True, True, True, False),
            u_max,
            model=model,
        )
    raise InputError("option", "controller", controller, "one of pid, pi, lqr, lqr-ff, 2dof (mpc: tuner.design.mpc_design)")


def model_record(model: NominalModel) -> dict[str, Any]:
    """The gain file's ``gains.model`` block: the nominal model the feedforward inverts and the reference model runs."""
    return {
        "num": list(model.num),
        "den": list(model.den),
        "actuator_gain": model.actuator_gain,
        "actuator_tau": model.actuator_tau,
        "delay": model.delay,
        "sample_time": model.sample_time,
        "phi": [list(r) for r in model.phi],
        "gamma": list(model.gamma),
        "cy": list(model.cy),
        "cd": list(model.cd),
        "units": MODEL_UNITS,
    }


MODEL_UNITS = (
    "num/den: plant from actuator output [N, yaw N m] to y [rad, yaw rad/s], highest power of s first; "
    "actuator_gain [N/PWM, yaw N m/PWM]; actuator_tau [s]; delay [samples]; sample_time [s]; "
    "phi, gamma, cy, cd: its ZOH form x[k+1] = phi x[k] + gamma u[k-delay], y = cy x, ydot = cd x, "
    "state [plant (controllable canonical), actuator output]"
)
