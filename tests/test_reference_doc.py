"""docs/reference.md is enough to rebuild the judge: a re-implementation written from it alone reproduces the claims.

Everything between the two rulers below uses numpy, scipy and tomllib only, reads the rig and spec files
as TOML and the gain files as JSON, and follows the reference's sections (§2 plant, §3 uncertainty set,
§4 loop, §5 and §18 laws, §7 metrics, §8 verdict, §9 margins, §10 disturbance, §11 command noise). It is checked
against what quadtune's judge says of the paper's examples (``tuner.api.evaluate``): every metric of every scenario
to 1e-6; and against the claims (``predicted``) of gain files `tune design` wrote (tests/data/): 2dof, mpc and robust-ff, to 1e-6.
The last section checks the rules no shipped file exercises (several gain crossovers, an unstable loop, a push
crossing zero, an active box, a spread of 0, the interior draws, the digest) on constructed or hand-derived cases.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import tuner.api as qt
from support import REPO

# ---------------------------------------------------------------------------------------------------------------
# A judge from docs/reference.md


def _monic(num, den):
    return [c / den[0] for c in num], [c / den[0] for c in den]


def _models(rig, axis):
    """§2: the axis's models, nominal first (identified, then first-principles for pitch/roll)."""
    tables = rig.get("models", {})
    table = tables.get(axis, tables.get("pitch") if axis == "roll" else None) or {}
    out = {}
    if "identified" in table:
        out["identified"] = _monic(table["identified"]["num"], table["identified"]["den"])
    if axis != "yaw":
        p = rig["params"]
        b0 = 4 * p["arm"] * math.cos(p["arm_angle"]) / p["inertia"]
        a0 = p["mass"] * p["gravity"] * p["cg_offset"] / p["inertia"]
        out["first-principles"] = ([b0], [1.0, p["damping"] / p["inertia"], a0])
    return out


def _scenarios(rig, spec, axis):
    """§3, in order: (num, den, actuator gain, tau, delay) of each scenario."""
    act = rig["actuator"]["torque" if axis == "yaw" else "thrust"]
    models = _models(rig, axis)
    rob = spec["robustness"]
    nominal_name = next(iter(models))
    out = [(*models[nominal_name], act["gain"], act["tau"], rig.get("delay", 1))]
    for name in rob["models"]:
        if name not in models:
            continue
        num, den = models[name]
        if rob["nominal"] and name != nominal_name:
            out.append((num, den, act["gain"], act["tau"], rig.get("delay", 1)))
        names = ["gain", "damping", "stiffness"] if len(den) == 3 else ["gain", "pole"]
        spreads = [(k, rob[k]) for k in names if rob[k] > 0]
        for signs in itertools.product((-1.0, 1.0), repeat=len(spreads)):
            f = {k: 1 + sg * s for (k, s), sg in zip(spreads, signs, strict=True)}
            d = list(den)
            d[-1] *= f.get("stiffness", f.get("pole", 1.0))
            if len(den) == 3:
                d[1] *= f.get("damping", 1.0)
            n = [c * f.get("gain", 1.0) for c in num]
            for tau in rob["actuator_tau"]:
                for delay in rob["delay"]:
                    out.append((n, d, act["gain"], tau, delay))
    return out


def _labels(rig, spec, axis):
    """§3's labels, in the scenarios' order."""
    models, rob = _models(rig, axis), spec["robustness"]
    tau0, d0 = rig["actuator"]["torque" if axis == "yaw" else "thrust"]["tau"], rig.get("delay", 1)
    nominal_name = next(iter(models))
    out = [f"{nominal_name} nominal tau={tau0:g}s delay={d0}"]
    for name in rob["models"]:
        if name not in models:
            continue
        if rob["nominal"] and name != nominal_name:
            out.append(f"{name} nominal tau={tau0:g}s delay={d0}")
        names = ["gain", "damping", "stiffness"] if len(models[name][1]) == 3 else ["gain", "pole"]
        spreads = [(k, rob[k]) for k in names if rob[k] > 0]
        for signs in itertools.product((-1.0, 1.0), repeat=len(spreads)):
            text = " ".join(f"{k}{((1 + sg * s) - 1) * 100:+.0f}%" for (k, s), sg in zip(spreads, signs, strict=True))
            out += [f"{name} {text} tau={tau:g}s delay={delay}" for tau in rob["actuator_tau"] for delay in rob["delay"]]
    return out


def _zoh(num, den, k, tau, ts):
    """§2: the augmented continuous state space, then the zero-order hold."""
    n = len(den) - 1
    a = np.zeros((n + 1, n + 1))
    a[0, :n] = -np.array(den[1:])
    a[1:n, : n - 1] = np.eye(n - 1)
    a[0, n] = 1.0
    a[n, n] = -1.0 / tau
    b = np.zeros(n + 1)
    b[n] = k / tau
    cy = np.zeros(n + 1)
    cy[n - len(num) : n] = num
    cd = cy @ a
    m = np.zeros((n + 2, n + 2))
    m[: n + 1, : n + 1], m[: n + 1, n + 1] = a, b
    e = scipy.linalg.expm(m * ts)
    return e[: n + 1, : n + 1], e[: n + 1, n + 1], cy, cd


def _canonical(gf):
    """§5.1's table: (kr, ky, ki, kd, tf)."""
    g = gf["gains"]
    if gf["controller"] in ("pid", "pi"):
        return g["kp"], g["kp"], g["ki"], g.get("kd", 0.0), g.get("tf", 0.0)
    k = g["K"]
    return g.get("kff", 0.0), k[0], g["ki"], k[1] if len(k) > 1 else 0.0, 0.0


def _simulate(law, u_max, plant, delay, r, n, ts):
    """§4 with §5.1's step, from rest; returns y and the demand."""
    kr, ky, ki, kd, tf = law
    phi, gamma, cy, cd = plant
    x = np.zeros(phi.shape[0])
    integ = deriv = 0.0
    sent = []
    ys, us = np.empty(n), np.empty(n)
    for k in range(n):
        y, ydot = cy @ x, cd @ x
        e = r - y
        a = tf / (tf + ts)
        deriv = a * deriv - (1 - a) * kd * ydot
        held = integ
        integ = integ + ki * ts * e
        demand = kr * r - ky * y + integ + deriv
        if (demand > u_max and e > 0) or (demand < -u_max and e < 0):
            integ = held
            demand = kr * r - ky * y + integ + deriv
        u = min(max(demand, -u_max), u_max)
        sent.append(u)
        acting = sent[k - delay] if k >= delay else 0.0
        ys[k], us[k] = y, demand
        x = phi @ x + gamma * acting
    return ys, us


def _smooth(tau):
    """§5.2: s and its first three derivatives, tau clipped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    s0 = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    s1 = 140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6
    s2 = 420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5
    return s0, s1, s2, 840 * tau - 5040 * tau**2 + 8400 * tau**3 - 4200 * tau**4


def _reference_model(g, r, n, ts):
    """§5.2 steps 1-3 and 5 for a step r at tick 0 from rest: (y_ref, ydot_ref, u_ff) per tick."""
    m = g["model"]
    d = list(reversed(m["den"]))
    poly = [d[i] + (m["actuator_tau"] * d[i - 1] if i > 0 else 0.0) for i in range(len(d))] + [m["actuator_tau"] * d[-1]]
    p = [c / (m["actuator_gain"] * m["num"][-1]) for c in poly] + [0.0] * (4 - len(poly))
    phi, gamma, cy, cd = (np.array(m[k]) for k in ("phi", "gamma", "cy", "cd"))
    x = np.zeros(len(gamma))
    ring = []
    out = np.empty((n, 3))
    for k in range(n):
        s, s1, s2, s3 = _smooth((k + 0.5) * ts / g["T"])
        u_ff = p[0] * r * s + (r / g["T"]) * (p[1] * s1 + (1 / g["T"]) * (p[2] * s2 + (1 / g["T"]) * p[3] * s3))
        out[k] = cy @ x, cd @ x, u_ff
        ring.append(u_ff)
        x = phi @ x + gamma * (ring[k - m["delay"]] if k >= m["delay"] else 0.0)
    return out


def _simulate_2dof(g, u_max, plant, delay, r, n, ts):
    """§4 with §5.2's feedback on the reference model's trajectory."""
    phi, gamma, cy, cd = plant
    ref = _reference_model(g, r, n, ts)
    x = np.zeros(phi.shape[0])
    integ = deriv = 0.0
    sent = []
    ys, us = np.empty(n), np.empty(n)
    a = g["tf"] / (g["tf"] + ts)
    for k in range(n):
        y, ydot = cy @ x, cd @ x
        y_ref, ydot_ref, u_ff = ref[k]
        e = y_ref - y
        deriv = a * deriv - (1 - a) * g["kd"] * (ydot - ydot_ref)
        held = integ
        integ = integ + g["ki"] * ts * e
        demand = g["kp"] * y_ref - g["kp"] * y + integ + deriv + u_ff
        if (demand > u_max and e > 0) or (demand < -u_max and e < 0):
            integ = held
            demand = g["kp"] * y_ref - g["kp"] * y + integ + deriv + u_ff
        sent.append(min(max(demand, -u_max), u_max))
        ys[k], us[k] = y, demand
        x = phi @ x + gamma * (sent[k - delay] if k >= delay else 0.0)
    return ys, us


def _mpc(g, u_max):
    """§5.4: the law's matrices from the recorded model and tuning."""
    m = g["model"]
    phi, gamma, cy, cd = (np.array(m[k], dtype=float) for k in ("phi", "gamma", "cy", "cd"))
    d, mem, n = m["delay"], max(m["delay"], 1), g["horizon"]
    nw = 3 + mem
    a, b = np.zeros((nw, nw)), np.zeros(nw)
    a[:3, :3] = phi
    if d == 0:
        b[:3] = gamma
    else:
        a[:3, 3 + d - 1] = gamma
    b[3] = 1.0
    for i in range(1, mem):
        a[3 + i, 3 + i - 1] = 1.0
    cw = np.zeros((2, nw))
    cw[0, :3], cw[1, :3] = cy, cd
    e1 = np.eye(nw)[3]
    q = cw.T @ np.diag([g["q_y"], g["q_v"]]) @ cw + g["r_du"] * np.outer(e1, e1)
    r, s = g["r_u"] + g["r_du"], -g["r_du"] * e1
    p = scipy.linalg.solve_discrete_are(a, b[:, None], q, np.array([[r]]), s=s[:, None])
    p = 0.5 * (p + p.T)
    sx = np.vstack([np.linalg.matrix_power(a, i) for i in range(n + 1)])
    su = np.zeros(((n + 1) * nw, n))
    for i in range(1, n + 1):
        for j in range(i):
            su[i * nw : (i + 1) * nw, j] = np.linalg.matrix_power(a, i - 1 - j) @ b
    qb = scipy.linalg.block_diag(*([q] * n), p)
    sb = np.zeros(((n + 1) * nw, n))
    for i in range(n):
        sb[i * nw : (i + 1) * nw, i] = s
    h2 = 2 * (su.T @ qb @ su + r * np.eye(n) + su.T @ sb + sb.T @ su)
    h2 = 0.5 * (h2 + h2.T)
    f = 2 * (su.T @ qb + sb.T) @ sx
    steady = np.linalg.solve(np.eye(3) - phi, gamma)
    dc = cy @ steady
    az = np.eye(4)
    az[:3, :3], az[:3, 3] = phi, gamma
    bz = np.append(gamma, 0.0)
    cz = np.zeros((2, 4))
    cz[0, :3], cz[1, :3] = cy, cd
    gn = np.zeros((4, 2))
    gn[:3, 0], gn[3, 1] = gamma, 1.0
    qn = gn @ np.diag([g["sigma_u"] ** 2, g["sigma_d"] ** 2]) @ gn.T + 1e-12 * np.eye(4)
    rn = np.diag([g["sigma_y"] ** 2, g["sigma_ydot"] ** 2])
    pk = scipy.linalg.solve_discrete_are(az.T, cz.T, qn, rn)
    gain = pk @ cz.T @ np.linalg.inv(cz @ pk @ cz.T + rn)
    return {"h2": h2, "f": f, "k": (b @ p @ a + s) / (r + b @ p @ b), "xs": steady / dc, "inv_gain": 1 / dc, "az": az,
            "bz": bz, "cz": cz, "L": gain, "d": d, "mem": mem, "u_max": u_max}  # fmt: skip


def _box_qp(h2, q, lo, hi):
    """The exact minimiser of 1/2 V' H2 V + q' V on the box: bounded least squares (an active-set method)."""
    v = -np.linalg.solve(h2, q)
    if v.min() >= lo and v.max() <= hi:
        return v
    chol = np.linalg.cholesky(h2).T  # H2 = R' R
    return scipy.optimize.lsq_linear(chol, -np.linalg.solve(chol.T, q), bounds=(lo, hi), method="bvls", tol=1e-14).x


def _simulate_mpc(g, u_max, plant, delay, r, n, ts):
    """§4 with §5.4's tick."""
    m = _mpc(g, u_max)
    phi, gamma, cy, cd = plant
    x = np.zeros(phi.shape[0])
    z, past, sent = np.zeros(4), np.zeros(m["mem"]), []
    ys, us = np.empty(n), np.empty(n)
    for k in range(n):
        y, ydot = cy @ x, cd @ x
        zc = z + m["L"] @ (np.array([y, ydot]) - m["cz"] @ z)
        u_s = r * m["inv_gain"] - zc[3]
        w0 = np.concatenate((zc[:3] - m["xs"] * r, past - u_s))
        v = _box_qp(m["h2"], m["f"] @ w0, -u_max - u_s, u_max - u_s)
        u = min(max(u_s + v[0], -u_max), u_max)
        acting_model = u if m["d"] == 0 else past[m["d"] - 1]
        z = m["az"] @ zc + m["bz"] * acting_model
        past = np.concatenate(([u], past[:-1]))
        sent.append(u)
        ys[k], us[k] = y, u
        x = phi @ x + gamma * (sent[k - delay] if k >= delay else 0.0)
    return ys, us


def _simulate_robust_ff(g, u_max, plant, delay, r, n, ts):
    """§4 with §18.3's tick: the FIR on the reference (§18.2), the observer, the LQR on the tracking error."""
    m = _mpc({**g, "horizon": 1}, u_max)  # §18.2: §5.4's matrices with N = 1
    kq = m["k"]  # §18.2: the LQR gain K = (B'PA + S') / (R + B'PB)
    mod = g["model"]
    rphi, rgamma = np.array(mod["phi"], dtype=float), np.array(mod["gamma"], dtype=float)
    taps = np.diff(np.concatenate(([0.0], g["feedforward"], [m["inv_gain"]])))
    d, mem = m["d"], m["mem"]
    phi, gamma, cy, cd = plant
    x = np.zeros(phi.shape[0])
    z, xr, refs = np.zeros(4), np.zeros(3), np.zeros(len(taps))
    past, past_ff, sent = np.zeros(mem), np.zeros(mem), []
    ys, us = np.empty(n), np.empty(n)
    for k in range(n):
        y, ydot = cy @ x, cd @ x
        refs = np.concatenate(([r], refs[:-1]))
        u_ff = taps @ refs
        zc = z + m["L"] @ (np.array([y, ydot]) - m["cz"] @ z)
        d_hat = zc[3]
        w = np.concatenate((zc[:3] - xr, past - past_ff + d_hat))
        demand = u_ff - d_hat - kq @ w
        u = min(max(demand, -u_max), u_max)
        acting, acting_ff = (u, u_ff) if d == 0 else (past[d - 1], past_ff[d - 1])
        xr = rphi @ xr + rgamma * acting_ff
        z = m["az"] @ zc + m["bz"] * acting
        past, past_ff = np.concatenate(([u], past[:-1])), np.concatenate(([u_ff], past_ff[:-1]))
        sent.append(u)
        ys[k], us[k] = y, demand
        x = phi @ x + gamma * (sent[k - delay] if k >= delay else 0.0)
    return ys, us


def _metrics(t, y, u, r, band):
    """§7."""
    z = y / r

    def crossing(level):
        for k in range(len(z)):
            if z[k] >= level:
                return t[0] if k == 0 else t[k - 1] + (t[k] - t[k - 1]) * (level - z[k - 1]) / (z[k] - z[k - 1])
        return math.inf

    t90 = crossing(0.9)
    rise = math.inf if math.isinf(t90) else t90 - crossing(0.1)
    outside = [k for k in range(len(z)) if abs(z[k] - 1) > band]
    if not outside:
        settling = 0.0
    elif outside[-1] == len(z) - 1:
        settling = math.inf
    else:
        k = outside[-1]
        level = 1 + band if z[k] > 1 else 1 - band
        settling = t[k] + (t[k + 1] - t[k]) * (z[k] - level) / (z[k] - z[k + 1]) - t[0]
    window = z[t[-1] - t <= 0.5]
    return [rise, settling, max(0.0, (z.max() - 1) * 100), abs(1 - window.mean()) * 100, np.abs(u).max()]


def _feedback(gf):
    """§5.3: the law's linear form about rest (the 2-DOF law's PID): (ky, ki, kd, tf)."""
    if gf["controller"] == "2dof":
        g = gf["gains"]
        return g["kp"], g["ki"], g["kd"], g["tf"]
    _, ky, ki, kd, tf = _canonical(gf)
    return ky, ki, kd, tf


def command_noise(gain_file_path, rig_path, spec_path):
    """§11 on every scenario: the stationary RMS [PWM] of the demand from the IMU's white noise."""
    gf = json.loads(gain_file_path.read_text())
    rig = tomllib.loads(rig_path.read_text())
    spec = tomllib.loads(spec_path.read_text())
    imu = {"accel_noise": 0.2, "gyro_noise": 0.005, "filter_time_constant": 0.5, **rig.get("imu", {})}
    ts, angle = gf["sample_time"], gf["axis"] != "yaw"
    ky, ki, kd, tf = _feedback(gf)
    w = np.diag([(imu["accel_noise"] / rig["params"]["gravity"]) ** 2, imu["gyro_noise"] ** 2])
    out = []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        phi, gamma, cy, cd = _zoh(num, den, k, tau, ts)
        nx, ne = phi.shape[0], 1 if angle else 0

        def tick(xv, noise, nx=nx, ne=ne, phi=phi, gamma=gamma, cy=cy, cd=cd, delay=delay):
            x, ring = xv[:nx], xv[nx : nx + delay]
            est, integ, deriv = xv[nx + delay : nx + delay + ne], xv[-2], xv[-1]
            y, ydot = cy @ x, cd @ x
            if angle:
                rate = ydot + noise[1]
                a = imu["filter_time_constant"] / (imu["filter_time_constant"] + ts)
                meas = a * (est[0] + rate * ts) + (1 - a) * (y + noise[0])
            else:
                meas, rate = y + noise[1], ydot
            af = tf / (tf + ts)
            deriv = af * deriv - (1 - af) * kd * rate
            integ = integ + ki * ts * (0.0 - meas)
            u = -ky * meas + integ + deriv
            acting = u if delay == 0 else ring[delay - 1]
            nxt = [phi @ x + gamma * acting, [u, *ring[: delay - 1]] if delay else [], [meas] if angle else [], [integ, deriv]]
            return np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)) for v in nxt]), u

        n = nx + delay + ne + 2
        a_cl = np.column_stack([tick(e, np.zeros(2))[0] for e in np.eye(n)])
        c_cl = np.array([tick(e, np.zeros(2))[1] for e in np.eye(n)])
        b_cl = np.column_stack([tick(np.zeros(n), e)[0] for e in np.eye(2)])
        d_cl = np.array([tick(np.zeros(n), e)[1] for e in np.eye(2)])
        p = scipy.linalg.solve_discrete_lyapunov(a_cl, b_cl @ w @ b_cl.T)
        out.append(math.sqrt(c_cl @ p @ c_cl + d_cl @ w @ d_cl))
    return np.array(out)


def disturbance(gain_file_path, rig_path, spec_path):
    """§10 for a servo or 2-DOF law on every scenario: (peak [deg], recovery [s], peak |u| [PWM]) rows."""
    gf = json.loads(gain_file_path.read_text())
    rig = tomllib.loads(rig_path.read_text())
    spec = tomllib.loads(spec_path.read_text())
    req, ts, u_max = spec[gf["axis"]], gf["sample_time"], gf["u_max"]
    ky, ki, kd, tf = _feedback(gf)
    p = rig["params"]
    per_torque = 1.0 if gf["axis"] == "yaw" else 1.0 / (4 * p["arm"] * math.cos(p["arm_angle"]))
    push = req["disturbance_torque"] * per_torque
    band_deg = req.get("disturbance_band_deg", 0.0)
    band = math.radians(band_deg) if band_deg > 0 else req["settling_band"] * req["step"]
    n = round(req["horizon"] / ts) + 1
    t = np.arange(n) * ts
    out = []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        phi, gamma, cy, cd = _zoh(num, den, k, tau, ts)
        order = len(den) - 1
        a = np.zeros((order + 1, order + 1))  # §2's continuous A, for gd = A^-1 (Phi - I) e1
        a[0, :order] = -np.array(den[1:])
        a[1:order, : order - 1] = np.eye(order - 1)
        a[0, order], a[order, order] = 1.0, -1.0 / tau
        gd = np.linalg.solve(a, phi[:, 0] - np.eye(order + 1)[:, 0])
        x = np.zeros(order + 1)
        integ = deriv = 0.0
        sent, ys, peak_u = [], np.empty(n), 0.0
        af = tf / (tf + ts)
        for j in range(n):
            y, ydot = cy @ x, cd @ x
            e = -y
            deriv = af * deriv - (1 - af) * kd * ydot
            held = integ
            integ = integ + ki * ts * e
            demand = -ky * y + integ + deriv
            if (demand > u_max and e > 0) or (demand < -u_max and e < 0):
                integ = held
                demand = -ky * y + integ + deriv
            sent.append(min(max(demand, -u_max), u_max))
            ys[j], peak_u = y, max(peak_u, abs(demand))
            x = phi @ x + gamma * (sent[j - delay] if j >= delay else 0.0) + gd * push
        outside = [j for j in range(n) if abs(ys[j]) > band]
        if not outside:
            recovery = 0.0
        elif outside[-1] == n - 1:
            recovery = math.inf
        else:
            j = outside[-1]
            level = band if ys[j] > 0 else -band
            recovery = t[j] + (t[j + 1] - t[j]) * (ys[j] - level) / (ys[j] - ys[j + 1]) - t[0]
        out.append((math.degrees(np.abs(ys).max()), recovery, peak_u))
    return np.array(out)


def _observer_form(m, k):
    """§18.4: the law of §5.4's matrices ``m`` whose command is u = -d̂ - k w, at r = 0, as (Ak, Bk, Ck, Dk) on
    xc = [z⁻ (4), past (m)], meas = [y, ydot]."""
    d, mem = m["d"], m["mem"]
    gz = np.concatenate((-k[:3], [-(1.0 + k[3:].sum())]))
    corr = np.eye(4) - m["L"] @ m["cz"]
    ck, dk = np.concatenate((gz @ corr, -k[3:])), gz @ m["L"]
    nc = 4 + mem
    ak, bk = np.zeros((nc, nc)), np.zeros((nc, 2))
    ak[:4, :4], bk[:4] = m["az"] @ corr, m["az"] @ m["L"]
    if d == 0:
        ak[:4] += np.outer(m["bz"], ck)
        bk[:4] += np.outer(m["bz"], dk)
    else:
        ak[:4, 4 + d - 1] += m["bz"]
    ak[4], bk[4] = ck, dk
    for i in range(1, mem):
        ak[4 + i, 4 + i - 1] = 1.0
    return ak, bk, ck, dk


def robust_ff_noise_and_push(gain_file_path, rig_path, spec_path):
    """§11 and §10 of a robust-ff file through §18.4's linear form, every scenario: (RMS [PWM], peak [deg], recovery [s],
    peak |u| [PWM]) rows."""
    gf = json.loads(gain_file_path.read_text())
    rig = tomllib.loads(rig_path.read_text())
    spec = tomllib.loads(spec_path.read_text())
    req, ts, u_max = spec[gf["axis"]], gf["sample_time"], gf["u_max"]
    ak, bk, ck, dk = _law_linear_form(gf)  # §18.4 (the MPC: with the row (H2^-1 F)[0] for K)
    imu = {"accel_noise": 0.2, "gyro_noise": 0.005, "filter_time_constant": 0.5, **rig.get("imu", {})}
    w = np.diag([(imu["accel_noise"] / rig["params"]["gravity"]) ** 2, imu["gyro_noise"] ** 2])
    a_f = imu["filter_time_constant"] / (imu["filter_time_constant"] + ts)
    p = rig["params"]
    push = req["disturbance_torque"] / (4 * p["arm"] * math.cos(p["arm_angle"]))
    band_deg = req.get("disturbance_band_deg", 0.0)
    band = math.radians(band_deg) if band_deg > 0 else req["settling_band"] * req["step"]
    n = round(req["horizon"] / ts) + 1
    t = np.arange(n) * ts
    nc = ak.shape[0]
    out = []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        phi, gamma, cy, cd = _zoh(num, den, k, tau, ts)
        nx = phi.shape[0]

        def tick(xv, noise, nx=nx, phi=phi, gamma=gamma, cy=cy, cd=cd, delay=delay):
            x, ring, est, xc = xv[:nx], xv[nx : nx + delay], xv[nx + delay], xv[nx + delay + 1 :]
            rate = cd @ x + noise[1]
            meas = a_f * (est + rate * ts) + (1 - a_f) * (cy @ x + noise[0])  # §6's filter (an angle axis)
            u = ck @ xc + dk @ [meas, rate]
            acting = u if delay == 0 else ring[delay - 1]
            nxt = [phi @ x + gamma * acting, [u, *ring[: delay - 1]] if delay else [], [meas], ak @ xc + bk @ [meas, rate]]
            return np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)) for v in nxt]), u

        size = nx + delay + 1 + nc
        a_cl = np.column_stack([tick(e, np.zeros(2))[0] for e in np.eye(size)])
        c_cl = np.array([tick(e, np.zeros(2))[1] for e in np.eye(size)])
        b_cl = np.column_stack([tick(np.zeros(size), e)[0] for e in np.eye(2)])
        d_cl = np.array([tick(np.zeros(size), e)[1] for e in np.eye(2)])
        pn, power = b_cl @ w @ b_cl.T, a_cl  # P = A P A' + B W B' by doubling: sum of A^j B W B' A'^j, j < 2^40
        for _ in range(40):
            pn, power = pn + power @ pn @ power.T, power @ power
        rms = math.sqrt(c_cl @ pn @ c_cl + d_cl @ w @ d_cl)
        # §10: the torque step on the linear law (no sensor model), gd = A^-1 (Phi - I) e1
        order = len(den) - 1
        a = np.zeros((order + 1, order + 1))
        a[0, :order] = -np.array(den[1:])
        a[1:order, : order - 1] = np.eye(order - 1)
        a[0, order], a[order, order] = 1.0, -1.0 / tau
        gd = np.linalg.solve(a, phi[:, 0] - np.eye(order + 1)[:, 0])
        x, xc, sent, ys, peak_u = np.zeros(nx), np.zeros(nc), [], np.empty(n), 0.0
        for j in range(n):
            meas = np.array([cy @ x, cd @ x])
            u = ck @ xc + dk @ meas
            xc = ak @ xc + bk @ meas
            sent.append(u)
            ys[j], peak_u = meas[0], max(peak_u, abs(u))
            x = phi @ x + gamma * (sent[j - delay] if j >= delay else 0.0) + gd * push
        outside = [j for j in range(n) if abs(ys[j]) > band]
        if peak_u >= u_max or (outside and outside[-1] == n - 1):
            recovery = math.inf
        elif not outside:
            recovery = 0.0
        else:
            j = outside[-1]
            level = band if ys[j] > 0 else -band
            recovery = t[j] + (t[j + 1] - t[j]) * (ys[j] - level) / (ys[j] - ys[j + 1]) - t[0]
        out.append((rms, math.degrees(np.abs(ys).max()), recovery, peak_u))
    return np.array(out)


def _robust_ff_unit_maps(gf, rig, spec):
    """§18.5's affine maps per unit step, the clamp off: y0, u0 (S, n) and Y, U (S, n, N), by §18.3's tick run on the
    tables 0, e_0 .. e_{N-1} at once (one column each)."""
    g, req, ts = gf["gains"], spec[gf["axis"]], gf["sample_time"]
    big_n = len(g["feedforward"])
    n = round(req["horizon"] / ts) + 1
    m = _mpc({**g, "horizon": 1}, math.inf)
    rphi, rgamma = np.array(g["model"]["phi"], dtype=float), np.array(g["model"]["gamma"], dtype=float)
    d, mem, cols = m["d"], m["mem"], big_n + 1
    tables = np.vstack([np.zeros(big_n), np.eye(big_n)])
    taps = np.diff(np.hstack([np.zeros((cols, 1)), tables, np.full((cols, 1), m["inv_gain"])]), axis=1)
    ys_all, us_all = [], []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        phi, gamma, cy, cd = _zoh(num, den, k, tau, ts)
        x, z, xr = np.zeros((phi.shape[0], cols)), np.zeros((4, cols)), np.zeros((3, cols))
        refs, past, past_ff, sent = np.zeros((big_n + 1, cols)), np.zeros((mem, cols)), np.zeros((mem, cols)), []
        ys, us = np.empty((cols, n)), np.empty((cols, n))
        for j in range(n):
            y, ydot = cy @ x, cd @ x
            refs = np.vstack([np.ones((1, cols)), refs[:-1]])
            u_ff = np.einsum("ij,ji->i", taps, refs)
            zc = z + m["L"] @ (np.vstack([y, ydot]) - m["cz"] @ z)
            u = u_ff - zc[3] - m["k"] @ np.vstack([zc[:3] - xr, past - past_ff + zc[3]])
            acting, acting_ff = (u, u_ff) if d == 0 else (past[d - 1], past_ff[d - 1])
            xr, z = rphi @ xr + np.outer(rgamma, acting_ff), m["az"] @ zc + np.outer(m["bz"], acting)
            past, past_ff = np.vstack([u, past[:-1]]), np.vstack([u_ff, past_ff[:-1]])
            sent.append(u)
            ys[:, j], us[:, j] = y, u
            x = phi @ x + np.outer(gamma, sent[j - delay] if j >= delay else np.zeros(cols))
        ys_all.append(ys)
        us_all.append(us)
    y, u = np.array(ys_all), np.array(us_all)
    return y[:, 0], np.moveaxis(y[:, 1:] - y[:, :1], 1, 2), u[:, 0], np.moveaxis(u[:, 1:] - u[:, :1], 1, 2)


def robust_ff_lp_margin(gf, rig, spec, maps, k_star):
    """§18.5's program at settling index k*, every row at once: its largest tau (None if infeasible)."""
    y0, ym, u0, um = maps
    g, req, ts, u_max = gf["gains"], spec[gf["axis"]], gf["sample_time"], gf["u_max"]
    r, b, o, e, c = req["step"], req["settling_band"], req["overshoot"] / 100, req["steady_state_error"] / 100, 0.12
    big_n, (n_s, n) = len(g["feedforward"]), y0.shape
    scale = u_max / r  # f = scale g
    window = np.arange(n) * ts >= (n - 1) * ts - 0.5 - 1e-12  # §7's final window
    k = np.arange(n)
    rows, rhs = [], []

    def add(coef_g, coef_tau, bound):  # coef_g g + coef_tau tau <= bound
        rows.append(np.hstack([coef_g, np.broadcast_to(coef_tau, (coef_g.shape[0],))[:, None]]))
        rhs.append(bound)

    for s in range(n_s):
        yg, err0, ug = ym[s] * scale, y0[s] - 1.0, um[s] * scale * r / u_max
        o_s = 0.0 if s == 0 else o
        early, late = (k < k_star) | (o < b), k >= k_star
        add(yg[early], o_s, o_s - err0[early])
        add(yg[late], b, b - err0[late])
        add(-yg[late], b, b + err0[late])
        add(ug, 1.0, 1.0 - c - u0[s] * r / u_max)
        add(-ug, 1.0, 1.0 - c + u0[s] * r / u_max)
        mean_g, mean_0 = yg[window].mean(axis=0)[None], np.array([err0[window].mean()])
        add(mean_g, e, e - mean_0)
        add(-mean_g, e, e + mean_0)
    rphi, rgamma = np.array(g["model"]["phi"], dtype=float), np.array(g["model"]["gamma"], dtype=float)
    rest, v = np.empty((3, big_n)), rgamma.copy()
    for j in range(big_n - 1, -1, -1):
        rest[:, j], v = v, rphi @ v
    steady = np.linalg.solve(np.eye(3) - rphi, rgamma)
    res = scipy.optimize.linprog(
        np.r_[np.zeros(big_n), -1.0], A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
        A_eq=np.hstack([rest * scale, np.zeros((3, 1))]), b_eq=steady / (np.array(g["model"]["cy"]) @ steady),
        bounds=[(-1.0, 1.0)] * big_n + [(0.0, 1.0)], method="highs-ds",
    )  # fmt: skip
    return -res.fun if res.status == 0 else None


def _law_linear_form(gf):
    """§9's law: the linear form (Ak, Bk, Ck, Dk) at r = 0 of §5.3 (servo, the 2-DOF's PID) or §18.4 (the MPC with the
    row (H2^-1 F)[0] of §5.4, robust-ff with §18.2's K)."""
    g, ts = gf["gains"], gf["sample_time"]
    if gf["controller"] in ("mpc", "robust-ff"):
        m = _mpc(g if gf["controller"] == "mpc" else {**g, "horizon": 1}, gf["u_max"])
        k = np.linalg.solve(m["h2"], m["f"])[0] if gf["controller"] == "mpc" else m["k"]
        return _observer_form(m, k)
    ky, ki, kd, tf = _feedback(gf)
    a = tf / (tf + ts)
    return (np.diag([1.0, a]), np.array([[-ki * ts, 0.0], [0.0, -(1 - a) * kd]]), np.array([1.0, a]),
            np.array([-(ky + ki * ts), -(1 - a) * kd]))  # fmt: skip


def _loop(plant, delay, law, ts, w):
    """§9: L(w) = -z^-D K(z) P(z) at the frequencies w [rad/s] (an array)."""
    phi, gamma, cy, cd = plant
    ak, bk, ck, dk = law
    z = np.exp(1j * np.atleast_1d(w) * ts)
    n = len(gamma)
    xp = np.linalg.solve(z[:, None, None] * np.eye(n) - phi, np.broadcast_to(gamma[:, None] + 0j, (z.size, n, 1)))[..., 0]
    p = np.stack((xp @ cy, xp @ cd), axis=1)  # (W, 2): [Py, Pd]
    kz = np.linalg.solve(z[:, None, None] * np.eye(len(ck)) - ak, np.broadcast_to(bk + 0j, (z.size, *bk.shape)))
    k = np.einsum("i,wij->wj", ck, kz) + dk
    return -(z ** (-delay)) * np.einsum("wj,wj->w", k, p)


def _closed_loop_stable(plant, delay, law):
    """§9: every eigenvalue of the unsaturated closed loop on X = [x; u[k-1] .. u[k-D]; xc] inside the unit circle."""
    phi, gamma, cy, cd = plant
    ak, bk, ck, dk = law
    nx, nc = len(gamma), len(ck)
    n = nx + delay + nc
    cm = np.vstack((cy, cd))
    urow = np.concatenate((dk @ cm, np.zeros(delay), ck))  # u_k = Ck xc + Dk [Cy; Cd] x
    a = np.zeros((n, n))
    a[:nx, :nx] = phi
    if delay == 0:
        a[:nx] += np.outer(gamma, urow)
    else:
        a[:nx, nx + delay - 1] = gamma
        a[nx] = urow
        for i in range(1, delay):
            a[nx + i, nx + i - 1] = 1.0
    a[nx + delay :, :nx] = bk @ cm
    a[nx + delay :, nx + delay :] = ak
    return np.abs(np.linalg.eigvals(a)).max() < 1.0


def _crossings(fun, w):
    """Every zero of fun (of w [rad/s], vectorised) between the grid points w: bracketed by a sign change, refined by Brent
    in log w to 1e-14."""
    v = fun(w)
    out = []
    for i in np.flatnonzero(v[:-1] * v[1:] < 0):
        out.append(math.exp(scipy.optimize.brentq(lambda u: fun(math.exp(u)), math.log(w[i]), math.log(w[i + 1]), xtol=1e-14)))
    return out


def loop_margins(gain_file_path, rig_path, spec_path, points=20_000):
    """§9 on every scenario: rows (upper [dB], lower [dB], phase [deg], delay [ms], disk [1]) and stable flags, from a dense
    log grid of ``points`` frequencies over [1e-3, pi/Ts] and Brent's method (not the judge's grid)."""
    gf = json.loads(gain_file_path.read_text())
    rig = tomllib.loads(rig_path.read_text())
    spec = tomllib.loads(spec_path.read_text())
    ts = gf["sample_time"]
    law = _law_linear_form(gf)
    nyquist = math.pi / ts
    w = np.geomspace(1e-3, nyquist, points)
    rows, stable = [], []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        plant = _zoh(num, den, k, tau, ts)
        if not _closed_loop_stable(plant, delay, law):
            rows.append([0.0] * 5)
            stable.append(False)
            continue
        stable.append(True)

        def at(x, plant=plant, delay=delay):
            v = _loop(plant, delay, law, ts, x)
            return v if np.ndim(x) else complex(v[0])

        upper = lower = phase = dmargin = math.inf
        # phase crossovers: Im L / sin(w Ts) = 0 below Nyquist with Re L < 0, and Nyquist itself if L(-1) < 0
        real_axis = [at(x).real for x in _crossings(lambda x: at(x).imag / np.sin(x * ts), w[:-1])]
        nyq = at(nyquist).real
        for re in real_axis + ([nyq] if nyq < 0 else []):
            if re < 0:
                g = -20 * math.log10(-re)
                if g > 0:
                    upper = min(upper, g)
                else:  # |L| >= 1: the lower margin, 0 dB through -1 (§9)
                    lower = min(lower, -g)
        for x in _crossings(lambda x: np.log(np.abs(at(x))), w):
            pm = math.degrees(math.atan2(at(x).imag, at(x).real)) % 360 - 180
            phase = min(phase, pm)
            dmargin = min(dmargin, 1000 * math.radians(pm % 360) / x)
        bal = np.abs(1 / (1 + at(w)) - 0.5)
        i = int(np.argmax(bal))
        lo, hi = math.log(w[max(i - 1, 0)]), math.log(w[min(i + 1, w.size - 1)])
        peak = scipy.optimize.minimize_scalar(lambda u: -abs(1 / (1 + at(math.exp(u))) - 0.5), bounds=(lo, hi), method="bounded",
                                              options={"xatol": 1e-13})  # fmt: skip
        rows.append([upper, lower, phase, dmargin, 1 / max(bal[i], -peak.fun)])
    return np.array(rows), np.array(stable)


def judge(gain_file_path, rig_path, spec_path):
    """Every scenario's five metrics of the gain file's step (§3, §4, §7): an (S, 5) array."""
    gf = json.loads(gain_file_path.read_text())
    rig = tomllib.loads(rig_path.read_text())
    spec = tomllib.loads(spec_path.read_text())
    req = spec[gf["axis"]]
    ts = gf["sample_time"]
    n = round(req["horizon"] / ts) + 1
    t = np.arange(n) * ts
    out = []
    for num, den, k, tau, delay in _scenarios(rig, spec, gf["axis"]):
        plant = _zoh(num, den, k, tau, ts)
        if gf["controller"] == "mpc":
            y, u = _simulate_mpc(gf["gains"], gf["u_max"], plant, delay, req["step"], n, ts)
        elif gf["controller"] == "robust-ff":
            y, u = _simulate_robust_ff(gf["gains"], gf["u_max"], plant, delay, req["step"], n, ts)
        elif gf["controller"] == "2dof":
            y, u = _simulate_2dof(gf["gains"], gf["u_max"], plant, delay, req["step"], n, ts)
        else:
            y, u = _simulate(_canonical(gf), gf["u_max"], plant, delay, req["step"], n, ts)
        out.append(_metrics(t, y, u, req["step"], req["settling_band"]))
    return np.array(out)


# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "tuner" / "examples").glob("*.json")))
def test_a_judge_written_from_the_reference_agrees_with_quadtunes(name):
    path = REPO / "tuner" / "examples" / name
    mine = judge(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    theirs = qt.evaluate(path).evaluation.metrics[0]
    assert mine.shape == theirs.shape
    assert np.array_equal(np.isinf(mine), np.isinf(theirs))
    finite = np.isfinite(theirs)
    np.testing.assert_allclose(mine[finite], theirs[finite], rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", ["pitch-2dof.json", "pitch-mpc.json", "pitch-robust-ff.json"])
def test_the_2dof_mpc_and_robust_ff_laws_written_from_the_reference_reproduce_a_gain_files_claim(name):
    """Gain files of `tune design` (tests/data/, the paper rig, seed 0): their claimed nominal and worst metrics, rebuilt
    from §5.2, §5.4 and §18."""
    path = REPO / "tests" / "data" / name
    claim = json.loads(path.read_text())["predicted"]
    mine = judge(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    names = ("rise_time", "settling_time", "overshoot", "steady_state_error", "peak_u")
    np.testing.assert_allclose(mine[0], [claim["nominal"][k] for k in names], rtol=0, atol=1e-6)
    np.testing.assert_allclose(mine.max(axis=0), [claim["worst"][k] for k in names], rtol=0, atol=1e-6)
    assert len(mine) == claim["scenarios"]


def test_command_noise_written_from_the_reference_reproduces_the_claim():
    """§11 on the 2-DOF gain file: the claimed worst and nominal command noise [PWM RMS]."""
    path = REPO / "tests" / "data" / "pitch-2dof.json"
    claim = json.loads(path.read_text())["predicted"]["command_noise"]
    rms = command_noise(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    assert rms[0] == pytest.approx(claim["nominal"], abs=1e-6)
    assert rms.max() == pytest.approx(claim["worst"], abs=1e-6)


def test_the_disturbance_response_written_from_the_reference_reproduces_the_claim():
    """§10 on the 2-DOF gain file (its PID, the reference model at rest): the claimed nominal and worst push."""
    path = REPO / "tests" / "data" / "pitch-2dof.json"
    claim = json.loads(path.read_text())["predicted"]["disturbance"]
    rows = disturbance(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    nominal = claim["nominal"]
    np.testing.assert_allclose(rows[0], [nominal["peak_deg"], nominal["recovery_time"], nominal["peak_u"]], rtol=0, atol=1e-6)
    worst = claim["worst"]
    assert rows[:, 0].max() == pytest.approx(worst["peak_deg"]["value"], abs=1e-6)
    assert rows[:, 1].max() == pytest.approx(worst["recovery_time"]["value"], abs=1e-6)
    assert rows[:, 2].max() == pytest.approx(worst["peak_u"], abs=1e-6)


@pytest.mark.parametrize("name", ["pitch-mpc.json", "pitch-robust-ff.json"])
def test_mpc_and_robust_ff_command_noise_and_push_from_the_reference_linear_form_reproduce_the_claims(name):
    """§18.4's linear form (the MPC's unconstrained law: K of §18.2, or the MPC's row (H2^-1 F)[0]) in §11 and §10."""
    path = REPO / "tests" / "data" / name
    claim = json.loads(path.read_text())["predicted"]
    rows = robust_ff_noise_and_push(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    noise, push = claim["command_noise"], claim["disturbance"]
    assert rows[0, 0] == pytest.approx(noise["nominal"], abs=1e-6)
    assert rows[:, 0].max() == pytest.approx(noise["worst"], abs=1e-6)
    nominal = push["nominal"]
    np.testing.assert_allclose(rows[0, 1:], [nominal["peak_deg"], nominal["recovery_time"], nominal["peak_u"]], rtol=0, atol=1e-6)
    worst = push["worst"]
    assert rows[:, 1].max() == pytest.approx(worst["peak_deg"]["value"], abs=1e-6)
    assert rows[:, 2].max() == pytest.approx(worst["recovery_time"]["value"], abs=1e-6)
    assert rows[:, 3].max() == pytest.approx(worst["peak_u"], abs=1e-6)


@pytest.mark.slow
def test_the_lp_written_from_the_reference_finds_the_robust_ff_files_settling_index_and_margin():
    """§18.5's program, every row at once: at the recorded k* its tau is the recorded margin (and >= 0.12), one sample
    sooner it is below 0.12, so the bisection stops at k*. (The table itself need not be unique: not asserted.)"""
    path = REPO / "tests" / "data" / "pitch-robust-ff.json"
    gf = json.loads(path.read_text())
    rig = tomllib.loads((REPO / "plant" / "rigs" / "paper.toml").read_text())
    spec = tomllib.loads((REPO / "tuner" / "specs" / "paper.toml").read_text())
    lp = gf["design"]["feedforward_lp"]
    maps = _robust_ff_unit_maps(gf, rig, spec)
    at = robust_ff_lp_margin(gf, rig, spec, maps, lp["settling_index"])
    sooner = robust_ff_lp_margin(gf, rig, spec, maps, lp["settling_index"] - 1)
    assert at == pytest.approx(lp["margin"], abs=1e-6)
    assert at >= 0.12
    assert sooner is None or sooner < 0.12


@pytest.mark.parametrize("name", ["pitch-2dof.json", "pitch-mpc.json", "pitch-robust-ff.json"])
def test_the_margins_written_from_the_reference_reproduce_a_gain_files_claim(name):
    """§9 on every scenario (the law's linear form of §5.3 / §18.4, a dense grid and Brent's method, not the judge's grid):
    the claimed worst margin of each kind, the scenario that has it, the nominal values and the unstable count."""
    path = REPO / "tests" / "data" / name
    claim = json.loads(path.read_text())["predicted"]["margins"]
    rows, stable = loop_margins(path, REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml")
    labels = _labels(tomllib.loads((REPO / "plant" / "rigs" / "paper.toml").read_text()),
                     tomllib.loads((REPO / "tuner" / "specs" / "paper.toml").read_text()), "pitch")  # fmt: skip
    assert len(rows) == len(labels)
    assert claim["unstable_scenarios"] == int((~stable).sum())
    fields = ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
    for j, field in enumerate(fields):
        nominal, worst = claim["nominal"][field], claim["worst"][field]
        if nominal is None:
            assert math.isinf(rows[0, j]), field
        else:
            assert rows[0, j] == pytest.approx(nominal, abs=1e-6), field
        i = int(np.argmin(rows[:, j]))
        if worst["value"] is None:
            assert math.isinf(rows[i, j]) and worst["scenario"] is None, field
        else:
            assert rows[i, j] == pytest.approx(worst["value"], abs=1e-6), field
            assert labels[i] == worst["scenario"], field


def test_the_verdict_written_from_the_reference_reproduces_the_2dof_files_margin_and_binding():
    """§8 on §7's metrics, §9's margins, §10's push and §11's command noise, each rebuilt above from the doc: the claimed
    `predicted.margin` (the smallest relative margin), its binding requirement and scenario, and `pass`. (The interior
    check's margin, §12, is the third candidate of the fold; its claim of 0.52 is far above, so it cannot bind here.)"""
    path = REPO / "tests" / "data" / "pitch-2dof.json"
    rig_path, spec_path = REPO / "plant" / "rigs" / "paper.toml", REPO / "tuner" / "specs" / "paper.toml"
    claim = json.loads(path.read_text())["predicted"]
    spec = tomllib.loads(spec_path.read_text())
    req = spec["pitch"]
    labels = _labels(tomllib.loads(rig_path.read_text()), spec, "pitch")
    metrics = judge(path, rig_path, spec_path)
    rows, _ = loop_margins(path, rig_path, spec_path)
    push = disturbance(path, rig_path, spec_path)
    rms = command_noise(path, rig_path, spec_path)

    def limit(value, lim):  # §8: (l - value) / l, 1 without a limit, -inf for an inf value
        return np.where(np.isinf(value), -np.inf, (lim - value) / lim) if math.isfinite(lim) else np.ones_like(value)

    candidates = {}  # requirement -> per-scenario relative margins
    names = {"rise_time": "rise_time", "settling_time": "settling_time", "overshoot": "overshoot",
             "steady_state_error": "steady_state_error", "peak_u": "u_max"}  # fmt: skip  # §8: the name binding uses, its limit
    for j, (key, lim) in enumerate(names.items()):
        candidates[key] = limit(metrics[:, j], req[lim])
    floors = {"gain_margin_db": np.minimum(rows[:, 0], rows[:, 1]), "phase_margin_deg": rows[:, 2],
              "delay_margin_ms": rows[:, 3], "disk_margin": rows[:, 4]}  # fmt: skip
    for key, value in floors.items():
        if req[key] > 0:
            candidates[key] = np.where(np.isinf(value), 1.0, (value - req[key]) / req[key])
    candidates["disturbance_peak_deg"] = limit(push[:, 0], req["disturbance_peak_deg"])
    candidates["disturbance_recovery"] = limit(push[:, 1], req["disturbance_recovery"])
    key, i = min(((k, int(np.argmin(v))) for k, v in candidates.items()), key=lambda c: candidates[c[0]][c[1]])
    step_margin = candidates[key][i]
    noise_margin = (req["command_noise"] - rms.max()) / req["command_noise"]
    assert step_margin < noise_margin and step_margin < claim["interior"]["margin"]
    assert step_margin == pytest.approx(claim["margin"], abs=1e-6)
    assert claim["binding"] == {"requirement": key, "scenario": labels[i]}
    assert claim["pass"] is bool(step_margin >= 0 and rms.max() <= req["command_noise"] and claim["interior"]["pass"])


# ---------------------------------------------------------------------------------------------------------------
# The rules no shipped file exercises (the clean-room rebuild's list, issue 23): constructed or hand-derived cases


def _resonant_loop(kp, kd, delay=0):
    """A constructed loop: y = 0.5 w0^2 / (s^2 + 0.1 w0 s + w0^2) (w0 = 10 rad/s) behind a 1 / (0.05 s + 1) actuator at
    100 Hz, the static law u = kp y + kd ydot (one idle law state, a pole at 0.5 the loop does not see)."""
    plant = _zoh([50.0], [1.0, 1.0, 100.0], 1.0, 0.05, 0.01)
    law = (np.array([[0.5]]), np.zeros((1, 2)), np.zeros(1), np.array([kp, kd]))
    return plant, delay, law


def _judges_margins(plant, delay, law):
    from plant.models import DiscretePlant
    from tuner.judge.linear_law import LinearLaw
    from tuner.judge.margins import loop_margins as judged

    return judged(LinearLaw(*law), [DiscretePlant(*plant, delay, 0.01)])


def test_the_phase_margin_is_the_smallest_signed_one_over_several_gain_crossovers():
    """§9: a stable loop with two gain crossovers of PM -170.6 deg and +27.2 deg (found on a dense grid by Brent from
    the doc's L) reports -170.6, the signed minimum, not the one of least magnitude; the delay margin is its own
    minimum of (PM mod 360) / w over both."""
    plant, delay, law = _resonant_loop(-1.78, -0.24)
    assert _closed_loop_stable(plant, delay, law)

    def at(x):
        v = _loop(plant, delay, law, 0.01, x)
        return v if np.ndim(x) else complex(v[0])

    crossings = _crossings(lambda x: np.log(np.abs(at(x))), np.geomspace(1e-3, math.pi / 0.01, 20_000))
    assert len(crossings) == 2
    pms = [math.degrees(math.atan2(at(x).imag, at(x).real)) % 360 - 180 for x in crossings]
    assert min(pms) < -150 and 0 < max(pms) < 40  # the two readings differ: signed -170, least magnitude +27
    delays = [1000 * math.radians(pm % 360) / x for pm, x in zip(pms, crossings, strict=True)]
    m = _judges_margins(plant, delay, law)
    assert bool(m.stable[0])
    assert float(m.phase_margin_deg[0]) == pytest.approx(min(pms), abs=1e-8)
    assert float(m.delay_margin_ms[0]) == pytest.approx(min(delays), abs=1e-6)


def _doc_margins(plant, delay, law, ts=0.01, points=20_000):
    """§9's five margins of one stable loop from the doc's words (dense grid, Brent), with the real-axis crossings used:
    ``(upper, lower, phase, delay, disk), [(w, L) of each phase crossover]``."""

    def at(x):
        v = _loop(plant, delay, law, ts, x)
        return v if np.ndim(x) else complex(v[0])

    nyquist = math.pi / ts
    w = np.geomspace(1e-3, nyquist, points)
    crossings = [(x, at(x).real) for x in _crossings(lambda x: at(x).imag / np.sin(x * ts), w[:-1])]
    crossings = [(x, re) for x, re in [*crossings, (nyquist, at(nyquist).real)] if re < 0]
    upper = min([-20 * math.log10(-re) for _, re in crossings if -re < 1], default=math.inf)
    lower = min([20 * math.log10(-re) for _, re in crossings if -re >= 1], default=math.inf)
    pms = [
        (x, math.degrees(math.atan2(at(x).imag, at(x).real)) % 360 - 180) for x in _crossings(lambda x: np.log(np.abs(at(x))), w)
    ]
    phase = min([pm for _, pm in pms], default=math.inf)
    dmargin = min([1000 * math.radians(pm % 360) / x for x, pm in pms], default=math.inf)
    bal = np.abs(1 / (1 + at(w)) - 0.5)
    peaks = [i for i in range(1, w.size - 1) if bal[i - 1] < bal[i] >= bal[i + 1]]  # every local maximum, refined
    best = float(bal.max())
    for i in peaks:
        r = scipy.optimize.minimize_scalar(lambda u: -abs(1 / (1 + at(math.exp(u))) - 0.5),
                                           bounds=(math.log(w[i - 1]), math.log(w[i + 1])), method="bounded",
                                           options={"xatol": 1e-13})  # fmt: skip
        best = max(best, -r.fun)
    return (upper, lower, phase, dmargin, 1 / best), crossings


def _margin_values(m):
    fields = ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
    return [float(getattr(m, f)[0]) for f in fields]


def test_the_lower_gain_margin_is_a_phase_crossover_with_re_l_negative_and_l_above_one():
    """§9 on a constructed conditionally stable loop (plant 50 / (s^2 + 0.5 s + 5), a lag in the law): it has phase
    crossovers with |L| < 1 and with |L| > 1, both with Re L < 0, so both gain margins are finite (no shipped file has
    a lower one); the judge's five margins are the doc's to 1e-6."""
    plant = _zoh([50.0], [1.0, 0.5, 5.0], 1.0, 0.05, 0.01)
    law = (np.array([[0.9]]), np.array([[0.12, 0.0]]), np.array([-3.1]), np.array([1.23, -0.33]))
    assert _closed_loop_stable(plant, 0, law)
    mine, crossings = _doc_margins(plant, 0, law)
    assert any(-re > 1 for _, re in crossings) and any(-re < 1 for _, re in crossings)
    assert math.isfinite(mine[1]) and mine[1] > 1
    np.testing.assert_allclose(_margin_values(_judges_margins(plant, 0, law)), mine, rtol=0, atol=1e-6)


def test_the_nyquist_frequency_is_a_phase_crossover_when_l_there_is_negative():
    """§9: on the constructed resonant loop with u = y the only phase crossover is the Nyquist frequency (L(-1) real,
    negative, |L| < 1): the upper gain margin is -20 log10 |L(-1)|, found at pi/Ts."""
    plant, delay, law = _resonant_loop(1.0, 0.0)
    assert _closed_loop_stable(plant, delay, law)
    mine, crossings = _doc_margins(plant, delay, law)
    assert [x for x, _ in crossings] == [math.pi / 0.01]
    m = _judges_margins(plant, delay, law)
    assert float(m.gain_freq[0]) == pytest.approx(math.pi / 0.01, rel=1e-12)
    np.testing.assert_allclose(_margin_values(m), mine, rtol=0, atol=1e-6)


def test_an_unstable_closed_loop_has_every_margin_zero():
    """§9: the closed-loop matrix written out in the doc has an eigenvalue outside the unit circle for a large
    proportional gain on the constructed loop; the judge then reports all five margins 0 (not inf) and unstable."""
    plant, delay, law = _resonant_loop(-20.0, 0.0, delay=1)
    assert not _closed_loop_stable(plant, delay, law)
    m = _judges_margins(plant, delay, law)
    assert not bool(m.stable[0])
    for field in ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin"):
        assert float(getattr(m, field)[0]) == 0.0, field


def test_the_recovery_time_interpolates_to_the_signed_band_edge_across_a_sign_change():
    """§10, hand-derived: y = 0, 0.3, -0.05, 0 (band 0.1, Ts 1 s). The last sample outside is k = 1 (0.3 > 0), so
    the edge is +0.1 and the crossing is at 1 + (0.3 - 0.1) / (0.3 + 0.05) = 1.5714 s, not 1 + 0.2 / 0.25 = 1.8 s
    (|y|). Then y = 0, -0.3, 0.3, 0: the last outside is k = 2, edge +0.1, 2 + 0.2 / 0.3 s."""
    from tuner.judge.disturbance import recovery_time

    t = np.arange(4.0)
    assert recovery_time(t, np.array([0.0, 0.3, -0.05, 0.0]), 0.1) == pytest.approx(1 + 0.2 / 0.35, abs=1e-15)
    assert recovery_time(t, np.array([0.0, -0.3, 0.3, 0.0]), 0.1) == pytest.approx(2 + 0.2 / 0.3, abs=1e-15)
    assert recovery_time(t, np.array([0.0, 0.05, -0.05, 0.0]), 0.1) == 0.0
    assert recovery_time(t, np.array([0.0, 0.0, 0.0, 0.2]), 0.1) == math.inf


def test_the_judges_box_qp_is_the_exact_minimiser_on_an_active_box():
    """§5.4: any exact box-QP solver reproduces the judge's. Bounded least squares (scipy's BVLS) on the Cholesky form
    of random positive definite QPs whose unconstrained minimiser leaves the box agrees with ``box_qp`` to 1e-9."""
    from tuner.judge.mpc_qp import box_qp

    rng = np.random.default_rng(23)
    active = 0
    for _ in range(20):
        n = int(rng.integers(2, 12))
        a = rng.normal(size=(n, n))
        h = a @ a.T + 0.1 * np.eye(n)
        g = rng.normal(size=n) * 5
        lo, hi = -1.0, 0.5
        v = np.empty(n)
        box_qp(h, np.linalg.inv(h), g, n, lo, hi, v)
        lc = np.linalg.cholesky(h)  # H = Lc Lc': 1/2 V'HV + g'V = 1/2 |Lc' V + Lc^-1 g|^2 + const
        ref = scipy.optimize.lsq_linear(lc.T, -np.linalg.solve(lc, g), bounds=(lo, hi), method="bvls", tol=1e-15)
        unconstrained = -np.linalg.solve(h, g)
        active += bool(np.any(unconstrained < lo) or np.any(unconstrained > hi))
        np.testing.assert_allclose(v, ref.x, rtol=0, atol=1e-9)
    assert active >= 15  # the box binds on most of them


def test_a_coefficient_without_spread_is_left_out_of_the_vertices_and_their_labels():
    """§3: with damping's spread 0 the product runs over (gain, stiffness) only, tau and delay nested inside, in the
    spec's order (here unsorted: tau 0.15 before 0.05, delay 1 before 0), and the labels omit damping."""
    from plant.rig import load_rig
    from plant.uncertainty import Robustness, scenarios

    rig_path = REPO / "plant" / "rigs" / "paper.toml"
    rob = {"models": ["identified", "first-principles"], "gain": 0.1, "damping": 0.0, "stiffness": 0.3, "pole": 0.2,
           "actuator_tau": [0.15, 0.05], "delay": [1, 0], "nominal": True}  # fmt: skip
    mine = _labels(tomllib.loads(rig_path.read_text()), {"robustness": rob}, "pitch")
    theirs = [c.label for c in scenarios(load_rig(rig_path), "pitch", Robustness(
        tuple(rob["models"]), rob["gain"], rob["damping"], rob["stiffness"], rob["pole"], tuple(rob["actuator_tau"]),
        tuple(rob["delay"]), rob["nominal"]))]  # fmt: skip
    assert len(mine) == 1 + 1 + 2 * 4 * 2 * 2
    assert mine[1] == "identified gain-10% stiffness-30% tau=0.15s delay=1"
    assert mine == theirs


def _interior_labels(rig, spec, axis):
    """§12's 1000 plant labels, in draw order, from the doc's words."""
    rob = spec["robustness"]
    models = _models(rig, axis)
    nominal = next(iter(models))
    names = [m for m in [nominal] + [m for m in rob["models"] if m != nominal] if m in models]
    coeffs = ["gain", "pole"] if axis == "yaw" else ["gain", "damping", "stiffness"]
    taus, delays = rob["actuator_tau"], sorted(set(rob["delay"]))
    rng = np.random.default_rng(np.random.SeedSequence(20261221))
    model = rng.integers(0, len(names), 1000)
    delay = np.asarray(delays)[rng.integers(0, len(delays), 1000)]
    x = rng.random((1000, len(coeffs) + 1))
    out = []
    for i in range(1000):
        f = [1 + rob[c] * (2 * x[i, j] - 1) for j, c in enumerate(coeffs)]
        tau = min(taus) + x[i, -1] * (max(taus) - min(taus))
        text = " ".join(f"{c} x{v:.3f}" for c, v in zip(coeffs, f, strict=True))
        out.append(f"{names[model[i]]} {text} tau={tau:.4f}s delay={delay[i]}")
    return out


@pytest.mark.parametrize("name", ["pitch-2dof.json", "pitch-mpc.json", "pitch-robust-ff.json"])
def test_the_interior_plants_drawn_from_the_reference_include_the_claimed_binding_plant(name):
    """§12: the box, draw order, columns and label format written in the doc give the 1000 plants; the file's
    `interior.binding.plant` is one of them (a wrong order of draws or columns gives other labels)."""
    rig = tomllib.loads((REPO / "plant" / "rigs" / "paper.toml").read_text())
    gf = json.loads((REPO / "tests" / "data" / name).read_text())
    labels = _interior_labels(rig, {"robustness": gf["spec"]["robustness"]}, gf["axis"])
    assert len(set(labels)) == 1000
    assert gf["predicted"]["interior"]["binding"]["plant"] in labels


@pytest.mark.parametrize("name", ["pitch-2dof.json", "pitch-mpc.json", "pitch-robust-ff.json"])
def test_the_digest_written_out_in_the_reference_is_the_files(name):
    """§15: the seven-key object with the literal key "rig.sha256", every number a float (inside lists too), sorted
    keys, no spaces, UTF-8, sha256: the file's `digest.sha256`."""
    import hashlib

    gf = json.loads((REPO / "tests" / "data" / name).read_text())

    def norm(v):
        if isinstance(v, bool) or v is None or isinstance(v, str):
            return v
        if isinstance(v, int | float):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, dict):
            return {str(k): norm(x) for k, x in v.items()}
        return [norm(x) for x in v]

    obj = {k: gf[k] for k in ("axis", "controller", "sample_time", "u_max", "gains", "spec")}
    obj["rig.sha256"] = gf["rig"]["sha256"]
    text = json.dumps(norm(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    assert hashlib.sha256(text.encode("utf-8")).hexdigest() == gf["digest"]["sha256"]
    assert gf["digest"]["covers"] == ["axis", "controller", "sample_time", "u_max", "gains", "spec", "rig.sha256"]


def test_no_code_span_in_a_table_of_the_reference_holds_a_pipe():
    """A `|` inside backticks in a Markdown table row splits the cell (GitHub renders it broken)."""
    import re

    for n, line in enumerate((REPO / "docs" / "reference.md").read_text().splitlines(), 1):
        if line.startswith("|"):
            assert not [c for c in re.findall(r"`[^`]*`", line) if "|" in c], f"docs/reference.md:{n}"


def test_yaw_command_noise_written_from_the_reference_is_the_judges():
    """§11 on yaw (no filter state, the law on (y + n_g, ydot): the accelerometer reaches nothing) for the paper's PI on
    all 17 scenarios: the doc's loop, solved by scipy's Lyapunov solver, against the judge's (doubling) to 1e-9 PWM."""
    from plant.rig import load_rig
    from plant.uncertainty import scenarios
    from tuner.gainfile import load_gain_file
    from tuner.judge.command_noise import command_noise as judged
    from tuner.judge.spec import load_spec

    path, rig_path = REPO / "tuner" / "examples" / "paper-pi-yaw.json", REPO / "plant" / "rigs" / "paper.toml"
    spec_path = REPO / "tuner" / "specs" / "paper.toml"
    mine = command_noise(path, rig_path, spec_path)
    rig = load_rig(rig_path)
    cases = scenarios(rig, "yaw", load_spec(spec_path).robustness)
    theirs = judged(load_gain_file(path).servo(), [c.discrete(rig.sample_time) for c in cases], False)
    assert mine.shape == (17,) and np.all(np.isfinite(mine)) and np.all(mine > 0)
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9)


def test_a_nominal_floor_is_a_column_on_scenario_0_and_enters_nominal_pass():
    """§8: `nominal_phase_margin_deg` is judged on scenario 0 only, as `(PM_0 - f) / f`, and `nominal_pass` includes
    it. With a floor of 170 deg on the 2-DOF file (its nominal PM, rebuilt from §9 above, is far below), the margin is
    that column's, the binding names it and scenario 0, and nominal_pass is false."""
    import dataclasses

    from plant.rig import load_rig
    from plant.uncertainty import scenarios
    from tuner.gainfile import load_gain_file
    from tuner.judge.assess import assess_on
    from tuner.judge.spec import load_spec

    path, rig_path = REPO / "tests" / "data" / "pitch-2dof.json", REPO / "plant" / "rigs" / "paper.toml"
    spec_path = REPO / "tuner" / "specs" / "paper.toml"
    rows, _ = loop_margins(path, rig_path, spec_path, points=4000)
    pm0 = rows[0, 2]
    rig, spec = load_rig(rig_path), load_spec(spec_path)
    cases = scenarios(rig, "pitch", spec.robustness)
    req = spec.requirements("pitch")
    servo = load_gain_file(path).servo()
    plain = assess_on(servo, cases, req, rig.sample_time, rig=rig)
    floored = assess_on(servo, cases, dataclasses.replace(req, nominal_phase_margin_deg=170.0), rig.sample_time, rig=rig)
    assert (pm0 - 170.0) / 170.0 < plain.margin  # the floor's column is then the smallest
    assert floored.margin == pytest.approx((pm0 - 170.0) / 170.0, abs=1e-6)
    assert (floored.binding, floored.binding_scenario) == ("nominal_phase_margin_deg", cases[0].label)
    assert floored.nominal_pass is False and floored.passed is False
    assert plain.binding != "nominal_phase_margin_deg"


def test_binding_is_the_first_smallest_entry_scenario_major():
    """§8's tie-break: two scenarios, the 2-DOF file's nominal and a made-up one with 6x its gain (which never settles),
    and a recovery band of 1e-9 deg (no push recovers: recovery inf on both). Row 0's only -inf is column 13
    (disturbance_recovery), row 1's first is column 2 (settling_time): scenario-major gives (disturbance_recovery,
    scenario 0); a column-major scan would give (settling_time, scenario 1)."""
    import dataclasses

    from plant.rig import load_rig
    from plant.uncertainty import scenarios
    from tuner.gainfile import load_gain_file
    from tuner.judge.assess import assess_on
    from tuner.judge.spec import load_spec

    rig, spec = load_rig(REPO / "plant" / "rigs" / "paper.toml"), load_spec(REPO / "tuner" / "specs" / "paper.toml")
    nominal = scenarios(rig, "pitch", spec.robustness)[0]
    bad = dataclasses.replace(nominal, plant=nominal.plant.scaled(gain=6.0), label="made-up gain x6")
    req = dataclasses.replace(spec.requirements("pitch"), disturbance_band_deg=1e-9)
    a = assess_on(load_gain_file(REPO / "tests" / "data" / "pitch-2dof.json").servo(), [nominal, bad], req, rig.sample_time,
                  rig=rig)  # fmt: skip
    metrics = a.evaluation.metrics[0]
    assert math.isfinite(metrics[0, 1]) and math.isinf(metrics[1, 1])  # settles on row 0 only
    assert a.disturbance is not None and np.all(np.isinf(a.disturbance.recovery))
    assert a.margin == -math.inf
    assert (a.binding, a.binding_scenario) == ("disturbance_recovery", nominal.label)
