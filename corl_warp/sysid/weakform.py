"""The weak (integral) form of the equations of motion on trajectory logs, window by window.

Each trial is covered by windows [t_a, t_b] of ``window`` seconds, hop ``window / 2``
(:func:`weak_windows`), each with the test function phi(t) = (1 - s^2)^2,
s = (2 t - t_a - t_b) / (t_b - t_a) (:func:`window_function`), which vanishes with its derivative
at both ends. Multiplying the equations of motion (docs/spec/effects.md, body frame, about the
COM) by phi, integrating over the window and moving the time derivative onto phi by parts
gives, per window and body axis,

    y = -int phi' M nu dt + int phi (C_RB(nu) nu + C_A(nu_r) nu_r) dt - int phi tau_model dt
      = int phi tau_missing dt                                         [N s, N m s]

(:meth:`WeakForm.residual`): the phi-weighted integral of the wrench a model lacks, with no
acceleration differenced; the added mass enters through -int phi' M nu dt and C_A. Divided by
int phi dt it is the phi-weighted mean residual wrench over the window [N, N m]. The fit
(:mod:`corl_warp.sysid.fit`) solves y = X theta for the coefficients of linear effects
(:meth:`WeakForm.linear_columns`, from :mod:`corl_warp.sysid.regressors`); the diagnosis
(:mod:`corl_warp.diagnose`) asks which effect's columns explain y.

Quadrature (the documented choice; docs/diagnosis.md, "How it decides"): thrust is integrated
with zero-order hold, the command of a row held to the next as the log format says
(docs/spec/data-formats.md), by Gauss-Legendre on every row interval (:data:`GL_POINTS` nodes,
exact for polynomials up to degree 2 GL_POINTS - 1), a thruster lag in closed form within the
interval (:mod:`corl_warp.sysid.lag`); trapezoid-integrating step commands would invent a
thruster lag. State-dependent terms and velocities are linear interpolants of the rows,
integrated exactly against phi and phi' (:func:`product_weights`: phi times each hat function,
by the same rule), so sparse or irregular rows do not under-resolve the test function. The
model's state-dependent wrench (every hydrostatic and hydrodynamic effect, and the weight) is
evaluated at the measured states through the :class:`~corl_warp.simulator.Simulator`.

All integrals are sparse linear operators of the row values, built once per set of trials:
``phi`` (windows x rows), ``dphi`` (windows x rows), ``nodes`` (windows x GL_POINTS rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.sparse as sp

from ..effects.fitting import Motion
from ..errors import InputError
from ..rotations import quat_to_matrix
from ..thrust import thrust_curve
from .defaults import WINDOW
from .lag import lag_states, lag_within
from .regressors import FIT_SPECS, motion_at, param_array, thruster_gains
from .replay import Trial, coriolis_terms, mass_matrix, model_wrench_at

__all__ = ["GL_POINTS", "GL_NODES", "GL_WEIGHTS", "WRENCH_BATCH", "window_function", "weak_windows", "node_weights",
           "product_weights", "Windows", "WeakForm"]

GL_POINTS = 5  # Gauss-Legendre nodes per row interval
GL_NODES, GL_WEIGHTS = np.polynomial.legendre.leggauss(GL_POINTS)  # (GL_POINTS,) nodes and weights on [-1, 1]
WRENCH_BATCH = 8192  # worlds of the Simulator that evaluates the model wrench at the measured rows


def window_function(t: np.ndarray, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray]:
    """phi = (1 - s^2)^2 [-] and its time derivative phi' [1/s] at times ``t`` [s] for the window
    [ta, tb] (zero outside it)."""
    s = (2 * t - ta - tb) / (tb - ta)
    inside = np.abs(s) <= 1
    phi = np.where(inside, (1 - s * s) ** 2, 0.0)
    dphi = np.where(inside, -4 * s * (1 - s * s) * 2 / (tb - ta), 0.0)
    return phi, dphi



def weak_windows(t: np.ndarray, window: float = WINDOW) -> list[tuple[int, int]]:
    """Windows of one trial with row times ``t`` (n,) [s]: (first row, last row) index pairs,
    starting every ``window / 2`` from the first row and covering ``window`` seconds; a window
    needs at least 5 rows."""
    out = []
    n = len(t)
    starts = np.arange(t[0], t[-1] - window * 0.999, 0.5 * window)
    for ta in starts:
        a = int(np.searchsorted(t, ta - 1e-9))
        b = int(np.searchsorted(t, t[a] + window + 1e-9, side="right")) - 1
        if b - a >= 4 and b < n:
            out.append((a, b))
    return out


def node_weights(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature of one window with rows at ``t`` (m + 1,) [s] (t[0] and t[-1] its ends):
    (g (m, GL_POINTS), g' (m, GL_POINTS), offsets (m, GL_POINTS) [s]): sum(g * f) is int phi f dt
    and sum(g' * f) int phi' f dt for f sampled at the Gauss-Legendre nodes of every row interval,
    the nodes lying ``offsets`` after the interval's first row."""
    h = np.diff(t)
    offsets = h[:, None] * 0.5 * (GL_NODES[None] + 1)
    phi, dphi = window_function(t[:-1, None] + offsets, t[0], t[-1])
    w = GL_WEIGHTS * 0.5 * h[:, None]
    return phi * w, dphi * w, offsets


def product_weights(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weights (n,) of int phi f dt and int phi' f dt over the window t[0]..t[-1] for f sampled at
    ``t`` (n,) and interpolated linearly between samples: the products of the test function with
    the hat functions, by Gauss-Legendre on every interval (exact for phi, a polynomial of degree 4
    in t, times a hat of degree 1)."""
    g_phi, g_dphi, offsets = node_weights(t)
    s = offsets / np.diff(t)[:, None]  # position of each node in its interval, 0..1
    out = []
    for g in (g_phi, g_dphi):
        w = np.zeros(len(t))
        w[:-1] += (g * (1 - s)).sum(1)
        w[1:] += (g * s).sum(1)
        out.append(w)
    return out[0], out[1]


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
    interpolation); ``nodes`` (Nw, GL_POINTS n) sparse: int phi g dt of values g at the nodes of
    every row interval (interval k from row k to row k + 1; a trial's last row has none);
    ``node_dt`` (n, GL_POINTS) [s] the nodes' offsets from their interval's start; ``phi_int``
    (Nw,) int phi dt [s]; ``win`` the :class:`Windows`; ``t`` (n,), ``states`` (n, 13), ``cmd``
    (n, T), ``R`` (n, 3, 3) the rows of all trials, concatenated.
    """

    def __init__(self, trials: Sequence[Trial], window: float = WINDOW):
        if not (window > 0):
            raise InputError(f"window must be > 0 seconds, got {window}")
        self.trials = list(trials)
        self.window = float(window)
        self.offsets = np.cumsum([0] + [len(tr.t) for tr in self.trials])
        n = self.n = int(self.offsets[-1])
        K = GL_POINTS
        self.t = np.concatenate([tr.t for tr in self.trials])
        self.states = np.concatenate([tr.states for tr in self.trials])
        self.cmd = np.concatenate([tr.cmd for tr in self.trials])
        h = np.zeros(n)
        for i, tr in enumerate(self.trials):
            h[self.offsets[i]:self.offsets[i + 1] - 1] = np.diff(tr.t)
        self.h = h
        self.node_dt = h[:, None] * 0.5 * (GL_NODES[None, :] + 1.0)
        rows_p, cols_p, vals_p, vals_d = [], [], [], []
        rows_n, cols_n, vals_n = [], [], []
        meta = {k: [] for k in ("trial", "a", "b", "t0", "t1", "k")}
        w = 0
        for i, tr in enumerate(self.trials):
            off = int(self.offsets[i])
            for k, (a, b) in enumerate(weak_windows(tr.t, self.window)):
                tt = tr.t[a:b + 1]
                pw, dpw = product_weights(tt)
                idx = np.arange(off + a, off + b + 1)
                rows_p.append(np.full(len(idx), w))
                cols_p.append(idx)
                vals_p.append(pw)
                vals_d.append(dpw)
                g, _, _ = node_weights(tt)  # (m, K)
                rows_n.append(np.full(g.size, w))
                cols_n.append((idx[:-1, None] * K + np.arange(K)[None, :]).reshape(-1))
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
                                   shape=(w, K * n))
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
        """int phi' f dt per window: (Nw, ...) for row values f (n, ...)."""
        return np.asarray(self.dphi @ f.reshape(self.n, -1)).reshape((self.num_windows,) + f.shape[1:])

    def mean(self, f: np.ndarray) -> np.ndarray:
        """phi-weighted window mean of row values f (n, k) -> (Nw, k)."""
        return self.integrate(f) / self.phi_int.reshape((-1,) + (1,) * (f.ndim - 1))

    def held_nodes(self, target: np.ndarray, tau_lag: float) -> np.ndarray:
        """(n, GL_POINTS, T) thrust [N] at the quadrature nodes for row targets ``target`` (n, T) [N],
        each held over its row's interval (zero-order hold), through the lag T' = (T_cmd - T) / tau_lag
        when tau_lag > 0 (exactly, from 0 at each trial's start)."""
        if tau_lag <= 0:
            return lag_within(target, target, self.node_dt, 0.0)
        start = np.zeros_like(target, dtype=np.float64)
        for i, tr in enumerate(self.trials):
            sl = slice(self.offsets[i], self.offsets[i + 1])
            start[sl] = lag_states(tr.t, target[sl], tau_lag)
        return lag_within(target, start, self.node_dt, tau_lag)

    def thrust_nodes(self, vehicle, tau_lag: float, k_rev: float, gain=None) -> np.ndarray:
        """(n, GL_POINTS, T) thrust [N] at the quadrature nodes for the logged commands: the thrust
        curve with reverse factor ``k_rev`` and thruster gains ``gain`` (T,) (None: 1) (:meth:`held_nodes`)."""
        return self.held_nodes(thrust_curve(vehicle, self.cmd, k_rev, gain), tau_lag)

    def integrate_thrust(self, vehicle, nodes: np.ndarray) -> np.ndarray:
        """(Nw, 6) int phi A T dt [N s, N m s]: the body wrench of node thrusts (n, GL_POINTS, T)
        through the allocation matrix A."""
        wrench = np.asarray(nodes) @ vehicle.allocation_matrix().T  # (n, K, 6)
        return np.asarray(self.nodes @ wrench.reshape(GL_POINTS * self.n, 6))

    def model_thrust(self, model) -> np.ndarray:
        """(Nw, 6) int phi A T dt of ``model``'s thrust (its thruster lag, reverse factor and gains)."""
        tau_lag = float(param_array(model, "thruster_lag", "tau_lag"))
        k_rev = float(param_array(model, "thruster_asymmetry", "k_rev"))
        return self.integrate_thrust(model.vehicle, self.thrust_nodes(model.vehicle, tau_lag, k_rev,
                                                                      thruster_gains(model)))

    # -- the model wrench at measured states ----------------------------------------------------
    def simulator(self, model, device=None):
        """A Simulator of ``model`` wide enough to evaluate the wrench at every row in few chunks."""
        from ..simulator import Simulator

        if self._sim is None or self._sim_model is not model:
            self._sim = Simulator(model, num_worlds=max(1, min(self.n, WRENCH_BATCH)), device=device, check_every=0)
            self._sim_model = model
        return self._sim

    def state_wrench(self, model, states: np.ndarray | None = None, device=None,
                     roles=("hydrostatic", "hydrodynamic"), weight: bool = True) -> np.ndarray:
        """(n, 6) body wrench [N, N m] of the model's effects of ``roles`` (and the weight, with ``weight``)
        at ``states`` (default: the measured ones), through the Simulator
        (:func:`~corl_warp.sysid.replay.model_wrench_at`)."""
        sim = self.simulator(model, device)
        states = self.states if states is None else states
        return model_wrench_at(sim, states, None, weight=weight, roles=roles)

    def motion(self, model, states: np.ndarray | None = None) -> Motion:
        """The regressors' :class:`~corl_warp.effects.fitting.Motion` at ``states`` (default: the
        measured ones) under ``model``'s current, with the logged commands."""
        states = self.states if states is None else states
        return motion_at(model, states, self.cmd, self.R if states is self.states else None)

    def residual(self, model, states: np.ndarray | None = None, device=None) -> np.ndarray:
        """(Nw, 6) y = int phi tau_missing dt [N s, N m s] of ``model`` (see the module docstring)."""
        states = self.states if states is None else states
        vehicle = model.vehicle
        m_a = param_array(model, "added_mass", "m_a")
        v_c = param_array(model, "current", "v_c")
        R = self.R if states is self.states else quat_to_matrix(states[:, 3:7])
        nu = states[:, 7:13]
        M = mass_matrix(vehicle, m_a)
        coriolis = coriolis_terms(vehicle, nu, R, m_a, v_c)
        tau_state = self.state_wrench(model, states, device)
        return -self.integrate_d(nu @ M.T) + self.integrate(coriolis - tau_state) - self.model_thrust(model)

    def linear_columns(self, model, effect: str, param: str, motion: Motion | None = None) -> np.ndarray:
        """(Nw, 6, P) columns of the coefficients of a linear effect's parameter (P scalars in
        ``numpy.ndindex`` order): the residual of ``model`` with them raised by delta (P,) is
        ``residual(model) - columns @ delta``. ``motion``: where (default: the measured states)."""
        spec = FIT_SPECS[effect]
        if spec.regressor is None:
            raise InputError(f"effect '{effect}' is not linear in its parameters")
        m = self.motion(model) if motion is None else motion
        reg = spec.regressor(param, m)  # (n, P, k)
        if spec.enters == "thrust":
            tau_lag = float(param_array(model, "thruster_lag", "tau_lag"))
            cols = [self.integrate_thrust(model.vehicle, self.held_nodes(reg[:, p], tau_lag))
                    for p in range(reg.shape[1])]
            return np.stack(cols, axis=2)
        X = self.integrate(np.ascontiguousarray(reg.transpose(0, 2, 1)))
        if spec.enters == "inertia":  # -C_A(e_m) nu_r, and -int phi' e_m nu_m from the mass matrix
            X = self.integrate_d(np.einsum("nm,mk->nkm", m.nu, np.eye(6))) - X
        return X

    def window_velocity(self, states: np.ndarray | None = None) -> np.ndarray:
        """(Nw, 6) phi-weighted mean body velocity per window [m/s, rad/s]."""
        states = self.states if states is None else states
        return self.mean(states[:, 7:13])
