"""An independent plant for the diagnosis' cases: Fossen's 6-DOF equations in numpy, integrated by RK4.

Not the project's simulator (Newton, semi-implicit steps): logs made here test that a diagnosis
calibrated on the simulator holds on data from elsewhere (another integrator, a finer step), and
carry forces no vocabulary effect names (:class:`Tether`, :class:`CubicDrag`). Written from the
equations (docs/spec/effects.md; T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion
Control, 2011): body frame at the COM, world z up, quaternion xyzw world-from-body,

    p' = R v,   q' = q * (0, w) / 2,
    (M_RB + M_A) nu' = tau_thrust + g(q) - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) + tau_extra

with C_RB(nu) nu = (m w x v, w x I w), C_A(nu_r) nu_r = (w x A11 v_r, v_r x A11 v_r + w x A22 w),
nu_r = (v - R^T v_c, w), D the linear (d_pos / d_neg by the sign) and quadratic drag on nu_r,
g(q) the weight at the COM and the buoyancy rho g V at the COB (plus delta_B), and the thrust of
the logged commands (zero-order hold, the thrust curve with the model's reverse factor and gains,
no lag). Classical RK4 at ``step`` (default 5 ms), the quaternion renormalised after each step, the
states sampled at the log rate, realistic sensor noise added (:func:`~corl_warp.sysid.trials.add_sensor_noise`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from ..rotations import quat_to_matrix
from ..thrust import thrust_curve

__all__ = ["PLANT_EFFECTS", "Tether", "CubicDrag", "plant_rhs", "rk4_logs"]

#: the effects the plant integrates (a model with others is refused)
PLANT_EFFECTS = ("buoyancy", "linear_drag", "quadratic_drag", "added_mass", "net_buoyancy", "current",
                 "thruster_asymmetry", "thruster_gain")
STEP = 0.005  # [s] RK4 step: half the simulator's usual physics step (0.01 s)


@dataclass(frozen=True)
class Tether:
    """A tether pulling the COM towards ``anchor`` (3,) [m] (world frame, relative to each trial's start)
    with stiffness ``k`` [N/m]: f = -k (p - p0 - anchor), a force no vocabulary effect has."""

    k: float = 8.0
    anchor: tuple = (0.0, 0.0, 0.0)

    def __call__(self, p, R, nu_r, p0):
        f_world = -self.k * (p - p0 - np.asarray(self.anchor)[None, :])
        f = np.einsum("nji,nj->ni", R, f_world)
        return np.concatenate([f, np.zeros_like(f)], axis=1)


@dataclass(frozen=True)
class CubicDrag:
    """Drag growing with the cube of the speed on every axis: tau_i = -k_i nu_r,i^3."""

    k: tuple = (60.0, 100.0, 200.0, 2.0, 4.0, 4.0)

    def __call__(self, p, R, nu_r, p0):
        return -np.asarray(self.k)[None, :] * nu_r ** 3


def _cross(a, b):
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _values(model, name, key, default):
    e = model.effect(name)
    if e is None or key not in e.values:
        return np.asarray(default, dtype=np.float64)
    return np.asarray(e.values[key], dtype=np.float64)[0]


def plant_rhs(model, extra: Sequence[Callable] = ()) -> Callable:
    """f(x (N, 13), thrust wrench (N, 6), p0 (N, 3)) -> dx/dt of ``model`` (its :data:`PLANT_EFFECTS`) with
    the ``extra`` body wrenches ``extra(p, R, nu_r, p0) -> (N, 6)``."""
    bad = [e.name for e in model.effects if e.name not in PLANT_EFFECTS]
    if bad:
        raise InputError(f"the RK4 plant integrates {', '.join(PLANT_EFFECTS)}; the model also has {', '.join(bad)}")
    v = model.vehicle
    m, I = float(v.mass), np.asarray(v.inertia, dtype=np.float64)
    rho_g = v.water_density * v.gravity
    has_b = model.has("buoyancy")
    vol = float(_values(model, "buoyancy", "volume", v.volume)) if has_b else 0.0
    cob = _values(model, "buoyancy", "cob", v.cob - v.com) if has_b else np.zeros(3)
    d_pos = _values(model, "linear_drag", "d_pos", np.zeros(6))
    d_neg = _values(model, "linear_drag", "d_neg", np.zeros(6))
    c = _values(model, "quadratic_drag", "c", np.zeros(6))
    m_a = _values(model, "added_mass", "m_a", np.zeros(6))
    dB = float(_values(model, "net_buoyancy", "delta_B", 0.0))
    v_c = _values(model, "current", "v_c", np.zeros(3))
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[3:, 3:] = I
    M_inv = np.linalg.inv(M + np.diag(m_a))
    a11, a22 = m_a[:3], m_a[3:]

    def rhs(x, tau, p0):
        q, nu = x[:, 3:7], x[:, 7:13]
        vb, w = nu[:, :3], nu[:, 3:]
        R = quat_to_matrix(q)
        up = R[:, 2, :]  # R^T e_z
        vr = vb - R.transpose(0, 2, 1) @ v_c
        nu_r = np.concatenate([vr, w], axis=1)
        B = rho_g * vol
        f = (B - m * v.gravity + dB) * up
        mom = _cross(np.broadcast_to(cob, up.shape), B * up)
        cor_f = m * _cross(w, vb) + _cross(w, a11 * vr)
        cor_m = _cross(w, w @ I.T) + _cross(vr, a11 * vr) + _cross(w, a22 * w)
        damp = np.where(nu_r > 0, d_pos, d_neg) * nu_r + c * np.abs(nu_r) * nu_r
        total = tau + np.concatenate([f - cor_f, mom - cor_m], axis=1) - damp
        for fn in extra:
            total = total + fn(x[:, :3], R, nu_r, p0)
        dnu = total @ M_inv.T
        dp = np.einsum("nij,nj->ni", R, vb)
        qx, qy, qz, qw = q.T
        wx, wy, wz = w.T
        dq = 0.5 * np.stack([qw * wx + qy * wz - qz * wy, qw * wy + qz * wx - qx * wz,
                             qw * wz + qx * wy - qy * wx, -qx * wx - qy * wy - qz * wz], axis=1)
        return np.concatenate([dp, dq, dnu], axis=1)

    return rhs


def rk4_logs(model, commands: pd.DataFrame, extra: Sequence[Callable] = (), step: float = STEP, noise="realistic",
             seed: int = 0) -> pd.DataFrame:
    """A trajectory log of ``model`` (plus ``extra`` wrenches) flown by RK4 under the commands of the log
    ``commands`` (every trial, its times and command columns; each row's command held to the next row),
    from rest at each trial's first logged pose, sampled at the log's rows, with sensor noise ``noise``
    (:func:`~corl_warp.sysid.trials.noise_scale`)."""
    from ..io.logs import command_columns
    from ..rollout import log_frame
    from ..sysid.trials import add_sensor_noise, noise_scale

    rng = np.random.default_rng(seed)
    rhs = plant_rhs(model, extra)
    v = model.vehicle
    k_rev = float(_values(model, "thruster_asymmetry", "k_rev", 1.0))
    gain = _values(model, "thruster_gain", "gain", np.ones(v.num_thrusters))
    A = v.allocation_matrix()
    cols = command_columns(commands)
    trials = list(dict.fromkeys(commands["trial"]))
    per = [commands[commands["trial"] == tr] for tr in trials]
    t = [d["t"].to_numpy(dtype=np.float64) for d in per]
    if any(len(tt) != len(t[0]) or not np.allclose(tt - tt[0], t[0] - t[0][0]) for tt in t):
        raise InputError("rk4_logs: every trial of the command log needs the same row times")
    t0 = t[0] - t[0][0]
    cmd = np.stack([d[cols].to_numpy(dtype=np.float64) for d in per], axis=1)  # (K, N, T)
    wrench = thrust_curve(v, cmd, k_rev, gain) @ A.T  # (K, N, 6)
    x = np.stack([d[["x", "y", "z", "qx", "qy", "qz", "qw"]].to_numpy(dtype=np.float64)[0] for d in per])
    x = np.concatenate([x, np.zeros((len(per), 6))], axis=1)
    p0 = x[:, :3].copy()
    out = np.empty((len(t0), len(per), 13))
    out[0] = x
    for k in range(len(t0) - 1):
        h_total = t0[k + 1] - t0[k]
        n = max(1, int(round(h_total / step)))
        h = h_total / n
        u = wrench[k]
        for _ in range(n):
            k1 = rhs(x, u, p0)
            k2 = rhs(x + 0.5 * h * k1, u, p0)
            k3 = rhs(x + 0.5 * h * k2, u, p0)
            k4 = rhs(x + h * k3, u, p0)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
        out[k + 1] = x
    if not np.all(np.isfinite(out)):
        raise InputError("rk4_logs: the plant diverged under these commands")
    noisy = add_sensor_noise(out, rng, noise_scale(noise))
    frames = [log_frame(t[i], noisy[:, i], cmd[:, i], trial=tr) for i, tr in enumerate(trials)]
    return pd.concat(frames, ignore_index=True)
