"""The integral (weak-form) residual of a model on trajectory logs, window by window.

Each trial is covered by windows [t_a, t_b] of ``window`` seconds (hop ``window / 2``, as
:func:`corl_warp.sysid.fit.fit_model`), each with the test function phi = (1 - s^2)^2 that
vanishes with its derivative at both ends. Integrating the equations of motion
(shared/spec/effects.md) against phi and moving the time derivative onto phi gives, per
window and body axis,

    y = -int phi' M nu dt + int phi (C_RB(nu) nu + C_A(nu_r) nu_r) dt - int phi tau_model dt
      = int phi tau_missing dt                                         [N s, N m s]

the phi-weighted integral of the wrench the model lacks: no acceleration is differenced
(shared/notes/diagnosis.md, method step 1). Divided by int phi dt it is the phi-weighted
mean residual wrench over the window [N, N m].

Quadrature (the documented choice): thrust is integrated with zero-order hold, the command
of a row held to the next (Gauss-Legendre nodes on every row interval; a thruster lag in
closed form within the interval), because trapezoid-integrating step commands invents a
thruster lag (diagnosis.md, failure mode 1). State-dependent terms and velocities are linear
interpolants of the rows, integrated exactly against phi and phi'
(:func:`corl_warp.sysid.fit._product_weights`). The state-dependent model wrench (every
hydrostatic and hydrodynamic effect, and the weight) is evaluated at the measured states
through the :class:`~corl_warp.simulator.Simulator`.

All integrals are sparse linear operators of the row values, built once per set of trials:
``phi`` (windows x rows), ``dphi`` (windows x rows), ``nodes`` (windows x 5 rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..sysid.fit import _GL, _phi, _product_weights, _weak_windows
from ..rotations import quat_mul, quat_to_matrix
from ..sysid.replay import Trial, coriolis_terms, mass_matrix, model_wrench_at
from ..thrust import thrust_curve

__all__ = ["WINDOW", "WeakForm", "fast_lag_states", "param_value", "param_array", "attitude_noise",
           "velocity_noise", "perturb_states"]

WINDOW = 1.0  # [s] weak-form window (hop WINDOW / 2)
WRENCH_BATCH = 8192  # worlds of the Simulator that evaluates the model wrench at measured rows


def param_value(model, effect: str, param: str, default: float) -> float:
    e = model.effect(effect)
    if e is None or param not in e.values:
        return default
    return float(np.asarray(e.values[param]).reshape(-1)[0])


def param_array(model, effect: str, param: str, default) -> np.ndarray:
    e = model.effect(effect)
    if e is None or param not in e.values:
        return np.asarray(default, dtype=np.float64)
    return np.asarray(e.values[param], dtype=np.float64)[0]


def fast_lag_states(t: np.ndarray, target: np.ndarray, tau: float) -> np.ndarray:
    """(n, T) lag state at each row: T' = (target - T) / tau with the row targets held (zero-order
    hold), exactly, from T = 0 at the first row (as :func:`corl_warp.sysid.replay.lag_thrust_states`)."""
    from scipy.signal import lfilter

    out = np.zeros_like(target)
    if len(t) < 2:
        return out
    h = np.diff(t)
    if tau <= 0:
        out[1:] = target[:-1]
        return out
    med = float(np.median(h))
    if np.all(np.abs(h - med) <= 1e-6 * med + 1e-12):
        a = math.exp(-med / tau)
        out[1:] = lfilter([1.0 - a], [1.0, -a], target[:-1], axis=0)
        return out
    decay = np.exp(-h / tau)
    for k in range(1, len(t)):
        out[k] = target[k - 1] + (out[k - 1] - target[k - 1]) * decay[k - 1]
    return out


def velocity_noise(trials: Sequence[Trial]) -> np.ndarray:
    """(6,) per-axis velocity noise [m/s, rad/s] from second differences (robust)."""
    from ..sysid.fit import noise_levels

    return noise_levels(trials)


def attitude_noise(trials: Sequence[Trial]) -> float:
    """Attitude noise [rad] per component: robust std of the second difference of the body-frame
    rotation increments between rows, / sqrt(6) (white noise on the attitude)."""
    parts = []
    for tr in trials:
        q = tr.quat / np.linalg.norm(tr.quat, axis=1, keepdims=True)
        if len(q) < 4:
            continue
        conj = q[:-1] * np.array([-1.0, -1.0, -1.0, 1.0])
        dq = quat_mul(conj, q[1:])
        dq *= np.sign(dq[:, 3:4] + 1e-300)
        inc = 2.0 * dq[:, :3]
        parts.append(np.diff(inc, axis=0))
    if not parts:
        return 0.0
    d = np.concatenate(parts)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return float(np.median(1.4826 * mad / math.sqrt(6.0)))


def perturb_states(states: np.ndarray, rng: np.random.Generator, sigma_nu: np.ndarray, sigma_att: float
                   ) -> np.ndarray:
    """States (n, 13) plus white noise: body velocities ``sigma_nu`` (6,), attitude ``sigma_att`` [rad]."""
    out = np.array(states, dtype=np.float64, copy=True)
    out[:, 7:13] += rng.normal(0.0, 1.0, (len(out), 6)) * sigma_nu
    if sigma_att > 0:
        half = 0.5 * rng.normal(0.0, sigma_att, (len(out), 3))
        ang = np.linalg.norm(half, axis=-1, keepdims=True)
        dq = np.concatenate([half * np.sinc(ang / np.pi), np.cos(ang)], axis=-1)
        q = quat_mul(out[:, 3:7], dq)
        out[:, 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


@dataclass
class Windows:
    """Window metadata: ``trial`` (Nw,) index into the trials, rows ``a``..``b`` (global row
    indices, inclusive), ``t0``/``t1``/``tc`` [s] start, end and centre, ``k`` the window's
    position within its trial (0, 1, ...)."""

    trial: np.ndarray
    a: np.ndarray
    b: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    tc: np.ndarray
    k: np.ndarray

    def __len__(self) -> int:
        return len(self.trial)


class WeakForm:
    """Weak-form operators of ``trials`` (see the module docstring) and the residual of models.

    ``phi``, ``dphi`` (Nw, n) sparse: int phi f dt and int phi' f dt of row values f (linear
    interpolation); ``nodes`` (Nw, 5 n) sparse: int phi g dt of values g at the 5 Gauss-Legendre
    nodes of every row interval (interval k from row k to row k + 1; a trial's last row has none);
    ``node_dt`` (n, 5) [s] the nodes' offsets from their interval's start; ``phi_int`` (Nw,) int phi dt.
    """

    def __init__(self, trials: Sequence[Trial], window: float = WINDOW):
        if not (window > 0):
            raise InputError(f"window must be > 0 seconds, got {window}")
        self.trials = list(trials)
        self.window = float(window)
        self.offsets = np.cumsum([0] + [len(tr.t) for tr in self.trials])
        n = self.n = int(self.offsets[-1])
        self.t = np.concatenate([tr.t for tr in self.trials])
        self.states = np.concatenate([tr.states for tr in self.trials])
        self.cmd = np.concatenate([tr.cmd for tr in self.trials])
        x, wg = _GL
        s = 0.5 * (x + 1.0)
        h = np.zeros(n)
        for i, tr in enumerate(self.trials):
            h[self.offsets[i]:self.offsets[i + 1] - 1] = np.diff(tr.t)
        self.h = h
        self.node_dt = h[:, None] * s[None, :]
        rows_p, cols_p, vals_p, vals_d = [], [], [], []
        rows_n, cols_n, vals_n = [], [], []
        meta = {k: [] for k in ("trial", "a", "b", "t0", "t1", "k")}
        w = 0
        for i, tr in enumerate(self.trials):
            off = int(self.offsets[i])
            for k, (a, b) in enumerate(_weak_windows(tr, self.window)):
                tt = tr.t[a:b + 1]
                pw, dpw = _product_weights(tt)
                idx = np.arange(off + a, off + b + 1)
                rows_p.append(np.full(len(idx), w))
                cols_p.append(idx)
                vals_p.append(pw)
                vals_d.append(dpw)
                hh = np.diff(tt)
                tn = tt[:-1, None] + hh[:, None] * s[None, :]
                pn, _ = _phi(tn, tt[0], tt[-1])
                g = pn * wg[None, :] * 0.5 * hh[:, None]  # (m, 5)
                rows_n.append(np.full(g.size, w))
                cols_n.append((idx[:-1, None] * 5 + np.arange(5)[None, :]).reshape(-1))
                vals_n.append(g.reshape(-1))
                for key, v in (("trial", i), ("a", off + a), ("b", off + b), ("t0", tt[0]), ("t1", tt[-1]), ("k", k)):
                    meta[key].append(v)
                w += 1
        if w == 0:
            raise InputError(f"no weak-form windows: every trial is shorter than the window ({self.window} s)")
        self.num_windows = w
        rp, cp = np.concatenate(rows_p), np.concatenate(cols_p)
        self.phi = sp.csr_matrix((np.concatenate(vals_p), (rp, cp)), shape=(w, n))
        self.dphi = sp.csr_matrix((np.concatenate(vals_d), (rp, cp)), shape=(w, n))
        self.nodes = sp.csr_matrix((np.concatenate(vals_n), (np.concatenate(rows_n), np.concatenate(cols_n))),
                                   shape=(w, 5 * n))
        self.phi_int = np.asarray(self.phi.sum(axis=1)).reshape(-1)
        self.win = Windows(np.array(meta["trial"]), np.array(meta["a"]), np.array(meta["b"]), np.array(meta["t0"]),
                           np.array(meta["t1"]), 0.5 * (np.array(meta["t0"]) + np.array(meta["t1"])),
                           np.array(meta["k"]))
        self.R = quat_to_matrix(self.states[:, 3:7])
        self._sim = None
        self._sim_model = None

    # -- integrals ---------------------------------------------------------------------------
    def integrate(self, f: np.ndarray) -> np.ndarray:
        """int phi f dt per window: (Nw, ...) for row values f (n, ...)."""
        return np.asarray(self.phi @ f.reshape(self.n, -1)).reshape((self.num_windows,) + f.shape[1:])

    def integrate_d(self, f: np.ndarray) -> np.ndarray:
        """int phi' f dt per window."""
        return np.asarray(self.dphi @ f.reshape(self.n, -1)).reshape((self.num_windows,) + f.shape[1:])

    def mean(self, f: np.ndarray) -> np.ndarray:
        """phi-weighted window mean of row values f (n, k) -> (Nw, k)."""
        return self.integrate(f) / self.phi_int.reshape((-1,) + (1,) * (f.ndim - 1))

    def thrust_nodes(self, vehicle, tau_lag: float, k_rev: float, part: str = "all") -> np.ndarray:
        """(n, 5, T) thrust [N] at the quadrature nodes: the command of each row held over its
        interval (zero-order hold), through the lag T' = (T_cmd - T) / tau_lag when tau_lag > 0
        (exactly, from 0 at each trial's start). ``part``: ``all``, ``fwd`` (commands > 0 only) or
        ``rev`` (commands < 0 only, at unit reverse factor times ``k_rev``)."""
        target = thrust_curve(vehicle, self.cmd, k_rev)
        if part == "fwd":
            target = np.where(self.cmd > 0, target, 0.0)
        elif part == "rev":
            target = np.where(self.cmd < 0, target, 0.0)
        if tau_lag <= 0:
            return np.broadcast_to(target[:, None, :], (self.n, 5, target.shape[1]))
        T0 = np.zeros_like(target)
        for i, tr in enumerate(self.trials):
            sl = slice(self.offsets[i], self.offsets[i + 1])
            T0[sl] = fast_lag_states(tr.t, target[sl], tau_lag)
        decay = np.exp(-self.node_dt / tau_lag)[..., None]
        return target[:, None, :] + (T0 - target)[:, None, :] * decay

    def integrate_thrust(self, vehicle, nodes: np.ndarray) -> np.ndarray:
        """(Nw, 6) int phi A T dt: the body wrench of node thrusts (n, 5, T) through the allocation matrix."""
        wrench = np.asarray(nodes) @ vehicle.allocation_matrix().T  # (n, 5, 6)
        return np.asarray(self.nodes @ wrench.reshape(5 * self.n, 6))

    # -- the model wrench at measured states ----------------------------------------------------
    def simulator(self, model, device=None):
        """A Simulator of ``model`` wide enough to evaluate the wrench at every row in few chunks."""
        from ..simulator import Simulator

        if self._sim is None or self._sim_model is not model:
            self._sim = Simulator(model, num_worlds=max(1, min(self.n, WRENCH_BATCH)), device=device, check_every=0)
            self._sim_model = model
        return self._sim

    def state_wrench(self, model, states: np.ndarray | None = None, device=None, roles=None) -> np.ndarray:
        """(n, 6) body wrench of the model's hydrostatic + hydrodynamic effects and the weight at
        ``states`` (default: the measured ones); ``roles=("hydrodynamic",)`` for drag alone (no weight)."""
        sim = self.simulator(model, device)
        states = self.states if states is None else states
        if roles is None:
            return model_wrench_at(sim, states, None)
        return _wrench_roles(sim, states, roles)

    def residual(self, model, states: np.ndarray | None = None, device=None) -> np.ndarray:
        """(Nw, 6) y = int phi tau_missing dt [N s, N m s] of ``model`` (see the module docstring)."""
        states = self.states if states is None else states
        vehicle = model.vehicle
        m_a = param_array(model, "added_mass", "m_a", np.zeros(6)) if model.has("added_mass") else None
        v_c = param_array(model, "current", "v_c", np.zeros(3)) if model.has("current") else None
        R = self.R if states is self.states else quat_to_matrix(states[:, 3:7])
        nu = states[:, 7:13]
        M = mass_matrix(vehicle, m_a)
        coriolis = coriolis_terms(vehicle, nu, R, m_a, v_c)
        tau_state = self.state_wrench(model, states, device)
        tau_lag = param_value(model, "thruster_lag", "tau_lag", 0.0)
        k_rev = param_value(model, "thruster_asymmetry", "k_rev", 1.0)
        thrust = self.integrate_thrust(vehicle, self.thrust_nodes(vehicle, tau_lag, k_rev))
        return -self.integrate_d(nu @ M.T) + self.integrate(coriolis - tau_state) - thrust

    def window_velocity(self, states: np.ndarray | None = None) -> np.ndarray:
        """(Nw, 6) phi-weighted mean body velocity per window."""
        states = self.states if states is None else states
        return self.mean(states[:, 7:13])


def _wrench_roles(sim, states: np.ndarray, roles) -> np.ndarray:
    """(n, 6) body wrench of the effects with ``roles`` at ``states`` through ``sim`` (no weight, no thrust)."""
    from ..simulator import identity_states

    n, W = len(states), sim.num_worlds
    R = quat_to_matrix(states[:, 3:7])
    out = np.empty((n, 6))
    for a in range(0, n, W):
        b = min(a + W, n)
        chunk = identity_states(W)
        chunk[: b - a] = states[a:b]
        sim.set_states(chunk)
        w = sim.wrench(roles=roles, thrusters=False).astype(np.float64)[: b - a]
        out[a:b, :3] = np.einsum("nji,nj->ni", R[a:b], w[:, :3])
        out[a:b, 3:] = np.einsum("nji,nj->ni", R[a:b], w[:, 3:])
    return out

