"""Fit effect coefficients of a model to trajectory logs.

Free parameters are named ``EFFECT`` (its default parameter) or ``EFFECT.PARAM``; an effect
the model lacks is added with its default values first. Two estimators:

Linear, weak form (``linear_drag`` d | d_pos, d_neg; ``quadratic_drag`` c;
``coupled_drag`` C; ``net_buoyancy`` delta_B; ``added_mass`` m_a): the model's equations of
motion (shared/spec/effects.md) are linear in these coefficients. Over short windows
[t_a, t_b] of each trial (``window`` seconds, hop ``window / 2``) they are multiplied by a
test function phi(t) = (1 - s^2)^2, s = (2 t - t_a - t_b) / (t_b - t_a), which vanishes with
its derivative at both ends, and integrated; integrating by parts moves the time derivative
onto phi (shared/notes/diagnosis.md, method step 1):

    -int phi' M nu dt + int phi (C_RB(nu) nu + C_A(nu_r) nu_r) dt = int phi tau dt

so no acceleration is differenced, and the added mass (in M and C_A) enters through
-int phi' nu dt. Thrust is integrated with zero-order hold over each row interval
(Gauss-Legendre on the interval; the lag in closed form), state-dependent terms and velocities
as linear interpolants of the rows, integrated exactly against phi and phi' (so sparse or
irregular rows do not under-resolve the test function). The wrench of the non-free effects (and the weight) is
evaluated at the measured states through the Simulator. The stacked equations of all
windows and axes are solved by weighted least squares, each axis weighted by the inverse
of its residual standard deviation (two passes).

Nonlinear, multiple shooting (``current`` v_c; ``cob_offset`` delta_r; ``thruster_lag``
tau_lag; ``thruster_asymmetry`` k_rev): windows of ``horizon`` seconds start from the
measured states (:mod:`corl_warp.sysid.replay`) and the predicted-minus-measured body
velocities, each axis divided by its noise level (estimated from the second differences of
the measured velocities), are minimised with ``scipy.optimize.least_squares``. The Jacobian
is by forward differences, all perturbed parameter sets running as parallel worlds of one
Simulator with the base set. When linear parameters are free too, the weak form gives
their starting values and the nonlinear fit refines all parameters jointly.

Uncertainty: standard errors from a cluster-robust (sandwich) covariance, clusters being
blocks of consecutive windows (weak form) or windows (multiple shooting), so correlated
errors within a cluster (overlapping windows, the noisy start state of a window) are
accounted for; 95% intervals are +/- 1.96 standard errors.

Collinearity (diagnosis.md failure mode 4): the condition number of the column-scaled
design (Jacobian) is reported. Above ``cond_limit`` the parameters that load on the
near-null singular directions are flagged *not identifiable*: they keep their input
values, are not reported as estimates, and the others are refitted without them.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..errors import InputError
from ..rotations import quat_to_matrix
from ..thrust import thrust_curve
from .replay import (AXES, Trial, WindowRunner, clone_model, default_grid, lag_thrust_states,
                     load_trials, make_windows, model_wrench_at)

__all__ = [
    "LINEAR_EFFECTS",
    "NONLINEAR_EFFECTS",
    "COND_LIMIT",
    "FittedParam",
    "FitResult",
    "parse_free",
    "noise_levels",
    "weak_form_system",
    "fit_model",
    "save_fit",
]

LINEAR_EFFECTS = {"linear_drag": ("d", "d_pos", "d_neg"), "quadratic_drag": ("c",), "coupled_drag": ("C",),
                  "net_buoyancy": ("delta_B",), "added_mass": ("m_a",)}
NONLINEAR_EFFECTS = {"current": ("v_c",), "cob_offset": ("delta_r",), "thruster_lag": ("tau_lag",),
                     "thruster_asymmetry": ("k_rev",)}
# parameter scales: finite-difference steps, starting values off a bound, x_scale
TYPICAL = {"linear_drag": 1.0, "quadratic_drag": 1.0, "coupled_drag": 1.0, "net_buoyancy": 1.0, "added_mass": 0.1,
           "current": 0.05, "cob_offset": 0.005, "thruster_lag": 0.05, "thruster_asymmetry": 0.5}
COND_LIMIT = 1.0e3  # condition number of the column-scaled design above which parameters are flagged
FORCING_MIN = 0.05  # known forcing / inertia term below which an axis' added mass is not identifiable
NULL_LOADING = 0.2  # a parameter loading above this on a near-null direction is not identifiable
FD_STEP = 2e-3  # forward-difference step, relative to max(|x|, typical)
Z95 = 1.959963984540054
LAG_START = 0.1  # [s] starting value of thruster_lag.tau_lag when the model's is (near) 0
CLUSTER_WINDOWS = 8  # weak-form windows per cluster (block) for the robust covariance
_GL = np.polynomial.legendre.leggauss(5)


# --------------------------------------------------------------------------- free parameters

def _label(effect: str, param: str, idx: tuple, shape: tuple) -> str:
    if not shape:
        return f"{effect}.{param}"
    if shape == (6,):
        return f"{effect}.{param}[{AXES[idx[0]]}]"
    if shape == (3,):
        return f"{effect}.{param}[{'xyz'[idx[0]]}]"
    return f"{effect}.{param}[{','.join(map(str, idx))}]"


def parse_free(specs: Iterable[str]) -> list[tuple[str, str]]:
    """``["linear_drag", "current.v_c"]`` -> ``[("linear_drag", "d"), ("current", "v_c")]``.

    Raises :class:`InputError` for an effect or parameter that cannot be fitted."""
    known = {**LINEAR_EFFECTS, **NONLINEAR_EFFECTS}
    out: list[tuple[str, str]] = []
    for spec in specs:
        for item in str(spec).replace(",", " ").split():
            eff, _, par = item.partition(".")
            if eff not in known:
                raise InputError(f"--free {item}: effect '{eff}' cannot be fitted (fittable: {', '.join(known)})")
            par = par or known[eff][0]
            if par not in known[eff]:
                raise InputError(f"--free {item}: effect '{eff}' has no fittable parameter '{par}' "
                                 f"(parameters: {', '.join(known[eff])})")
            if (eff, par) not in out:
                out.append((eff, par))
    if not out:
        raise InputError("no free parameters given")
    if ("linear_drag", "d") in out and {("linear_drag", "d_pos"), ("linear_drag", "d_neg")} & set(out):
        raise InputError("--free linear_drag.d and linear_drag.d_pos/d_neg exclude each other")
    return out


@dataclass
class FittedParam:
    """One scalar coefficient: ``name`` like ``linear_drag.d[u]``; ``value`` the estimate (the
    input value when not identifiable); ``se`` standard error; ``ci`` the 95% interval."""

    effect: str
    param: str
    index: tuple
    name: str
    unit: str
    initial: float
    value: float
    se: float = float("nan")
    ci_low: float = float("nan")
    ci_high: float = float("nan")
    identifiable: bool = True

    def to_json(self) -> dict:
        f = (lambda x: None if not np.isfinite(x) else float(x))
        return {"name": self.name, "effect": self.effect, "param": self.param, "index": list(self.index),
                "unit": self.unit, "initial": f(self.initial), "value": f(self.value), "se": f(self.se),
                "ci95": [f(self.ci_low), f(self.ci_high)], "identifiable": self.identifiable}


@dataclass
class FitResult:
    """A fitted model and its coefficients (see the module docstring)."""

    model: object
    params: list[FittedParam]
    method: str
    condition_number: float  # of the column-scaled design of the identifiable parameters
    collinear: list[list[str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_windows: int = 0
    n_equations: int = 0
    rms: float = float("nan")  # weighted residual RMS (about 1 when the weights match the noise)
    noise: dict = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    condition_number_all: float = float("nan")  # of all free parameters' design, before any was set aside

    def param(self, name: str) -> FittedParam:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def values(self, effect: str, param: str) -> np.ndarray:
        """Fitted values of one parameter in its shape."""
        e = self.model.effect(effect)
        return np.asarray(e.values[param if param != "d" else "d_pos"])[0]

    def table(self) -> str:
        head = f"{'parameter':<28} {'initial':>11} {'estimate':>11} {'se':>10} {'95% CI':>25}  unit"
        lines = [f"method: {self.method}; {self.n_windows} windows, {self.n_equations} equations; "
                 f"condition number {self.condition_number:.3g} ({self.condition_number_all:.3g} with every free "
                 f"parameter); weighted residual RMS {self.rms:.3g}", head,
                 "-" * len(head)]
        for p in self.params:
            if p.identifiable:
                ci = f"[{p.ci_low:.5g}, {p.ci_high:.5g}]"
                lines.append(f"{p.name:<28} {p.initial:>11.5g} {p.value:>11.5g} {p.se:>10.3g} {ci:>25}  {p.unit}")
            else:
                lines.append(f"{p.name:<28} {p.initial:>11.5g} {'--':>11} {'--':>10} {'not identifiable':>25}  "
                             f"{p.unit} (kept)")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"method": self.method, "condition_number": float(self.condition_number),
                "condition_number_all": float(self.condition_number_all),
                "collinear": self.collinear, "warnings": self.warnings, "windows": self.n_windows,
                "equations": self.n_equations, "weighted_rms": float(self.rms), "noise": self.noise,
                "logs": self.sources, "settings": self.settings, "params": [p.to_json() for p in self.params]}


# --------------------------------------------------------------------------- helpers

def noise_levels(trials: Sequence[Trial], floor: float = 1e-6) -> np.ndarray:
    """(6,) per-axis velocity noise [m/s, rad/s]: robust std of second differences / sqrt(6)."""
    d2 = np.concatenate([np.diff(tr.nu, n=2, axis=0) for tr in trials if len(tr.t) > 2])
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return np.maximum(1.4826 * mad / math.sqrt(6.0), floor)


def _prepare(model, free: list[tuple[str, str]]):
    """A copy of ``model`` with every free effect present, and the scalar parameter list."""
    model = clone_model(model)
    for eff, _ in free:
        if not model.has(eff):
            model = model.with_effect(eff)
    entries = []
    for eff, par in free:
        e = model.effect(eff)
        p = type(e).param(par)
        values = np.asarray(e.values[par if par != "d" else "d_pos"], dtype=np.float64)[0]
        for idx in np.ndindex(*p.shape) if p.shape else [()]:
            entries.append((eff, par, idx, _label(eff, par, idx, p.shape), p.unit, float(values[idx]), p.lo, p.hi))
    return model, entries


def _set_values(model, entries, x: np.ndarray, mask=None) -> None:
    """Write scalar values ``x`` (for entries where ``mask``) into ``model``'s effects."""
    grouped: dict[tuple[str, str], list] = {}
    for k, (eff, par, idx, *_rest) in enumerate(entries):
        if mask is None or mask[k]:
            grouped.setdefault((eff, par), []).append((idx, x[k]))
    for (eff, par), items in grouped.items():
        e = model.effect(eff)
        cur = np.array(np.asarray(e.values[par if par != "d" else "d_pos"], dtype=np.float64)[0])
        for idx, v in items:
            cur[idx] = v
        e.set(par, cur)


def _param_arrays(model, entries, X: np.ndarray) -> list[dict]:
    """Full parameter arrays for WindowRunner.set_params, one dict per row of X (scalars per entry)."""
    base = {}
    for eff, par, *_r in entries:
        if (eff, par) not in base:
            e = model.effect(eff)
            base[(eff, par)] = np.array(np.asarray(e.values[par if par != "d" else "d_pos"], dtype=np.float64)[0])
    out = []
    for row in X:
        d = {k: v.copy() for k, v in base.items()}
        for k, (eff, par, idx, *_r) in enumerate(entries):
            d[(eff, par)][idx] = row[k]
        out.append(d)
    return out


def _robust_cov(X: np.ndarray, r: np.ndarray, clusters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cluster-robust covariance, classical s^2 (X^T X)^-1) for the linearised problem X dx = r."""
    XtX_inv = np.linalg.pinv(X.T @ X)
    dof = max(len(r) - X.shape[1], 1)
    classical = XtX_inv * float(r @ r) / dof
    ids, inv = np.unique(clusters, return_inverse=True)
    G = len(ids)
    scores = np.zeros((G, X.shape[1]))
    np.add.at(scores, inv, X * r[:, None])
    S = scores.T @ scores
    corr = G / max(G - 1, 1) * (len(r) - 1) / dof
    robust = XtX_inv @ S @ XtX_inv * corr
    return robust, classical


def _collinear(X: np.ndarray, limit: float) -> tuple[float, list[list[int]]]:
    """Condition number of column-scaled X and the index groups loading on near-null directions."""
    norms = np.linalg.norm(X, axis=0)
    zero = norms <= 1e-12 * max(norms.max(), 1e-300)
    Xs = X / np.where(zero, 1.0, norms)
    Xs[:, zero] = 0.0
    _, s, vt = np.linalg.svd(Xs, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    groups = []
    for k in range(len(s)):
        if s[k] <= s[0] / limit:
            g = [int(j) for j in np.flatnonzero(np.abs(vt[k]) >= NULL_LOADING)]
            if g:
                groups.append(g)
    for j in np.flatnonzero(zero):
        if not any(j in g for g in groups):
            groups.append([int(j)])
    return cond, groups


# --------------------------------------------------------------------------- weak form

def _phi(t: np.ndarray, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray]:
    """Test function (1 - s^2)^2 and its time derivative on [ta, tb]."""
    s = (2 * t - ta - tb) / (tb - ta)
    inside = np.abs(s) <= 1
    phi = np.where(inside, (1 - s * s) ** 2, 0.0)
    dphi = np.where(inside, -4 * s * (1 - s * s) * 2 / (tb - ta), 0.0)
    return phi, dphi


def _product_weights(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature weights (n,) of int phi f dt and int phi' f dt over the window t[0]..t[-1] for f
    sampled at ``t`` and interpolated linearly between samples: exact products of the test function
    with the hat functions (Gauss-Legendre, 5 nodes per interval), so sparse or irregular rows do not
    under-resolve phi."""
    x, wg = _GL
    h = np.diff(t)
    s = 0.5 * (x[None] + 1)  # (1, 5) position in each interval
    tn = t[:-1, None] + h[:, None] * s
    phi, dphi = _phi(tn, t[0], t[-1])
    out = []
    for f in (phi, dphi):
        g = f * wg * 0.5 * h[:, None]
        w = np.zeros(len(t))
        w[:-1] += (g * (1 - s)).sum(1)
        w[1:] += (g * s).sum(1)
        out.append(w)
    return out[0], out[1]


def _weak_windows(tr: Trial, window: float) -> list[tuple[int, int]]:
    out = []
    n = len(tr.t)
    starts = np.arange(tr.t[0], tr.t[-1] - window * 0.999, 0.5 * window)
    for ta in starts:
        a = int(np.searchsorted(tr.t, ta - 1e-9))
        b = int(np.searchsorted(tr.t, tr.t[a] + window + 1e-9, side="right")) - 1
        if b - a >= 4 and b < n:
            out.append((a, b))
    return out


def _wrench_regressors(effect: str, param: str, nu_r: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(n, P, 6) body wrench per unit of each scalar coefficient of a linear wrench effect."""
    n = len(nu_r)
    if effect == "linear_drag":
        out = np.zeros((n, 6, 6))
        sel = {"d": np.ones_like(nu_r), "d_pos": nu_r > 0, "d_neg": nu_r <= 0}[param]
        out[:, np.arange(6), np.arange(6)] = -nu_r * sel
        return out
    if effect == "quadratic_drag":
        out = np.zeros((n, 6, 6))
        out[:, np.arange(6), np.arange(6)] = -np.abs(nu_r) * nu_r
        return out
    if effect == "coupled_drag":
        from ..effects.coupled_drag import COUPLED_PAIRS

        phi = np.stack([nu_r[:, i] * nu_r[:, j] for i, j in COUPLED_PAIRS], axis=1)  # (n, 21)
        out = np.zeros((n, 6, 21, 6))
        for k in range(6):
            out[:, k, :, k] = -phi
        return out.reshape(n, 126, 6)
    if effect == "net_buoyancy":
        out = np.zeros((n, 1, 6))
        out[:, 0, :3] = R[:, 2, :]
        return out
    raise InputError(f"effect '{effect}' has no linear wrench form")


def _added_mass_regressors(nu: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
    """(n, 6, 6) C_A(e_m) nu_r for a unit added mass on each axis m."""
    n = len(nu)
    vr, w = nu_r[:, :3], nu[:, 3:]
    out = np.zeros((n, 6, 6))
    for m in range(3):
        a = np.zeros((n, 3))
        a[:, m] = vr[:, m]
        out[:, m, :3] = np.cross(w, a)
        out[:, m, 3:] = np.cross(vr, a)
        b = np.zeros((n, 3))
        b[:, m] = w[:, m]
        out[:, m + 3, 3:] = np.cross(w, b)
    return out


def _relative(model, states: np.ndarray, R: np.ndarray) -> np.ndarray:
    nu_r = states[:, 7:13].copy()
    e = model.effect("current")
    if e is not None:
        v_c = np.asarray(e.values["v_c"], dtype=np.float64)[0]
        nu_r[:, :3] -= np.einsum("nji,j->ni", R, v_c)
    return nu_r


def weak_form_system(model, trials: Sequence[Trial], entries, window: float = 1.0, device=None, batch: int = 512):
    """The stacked weak-form equations A x = b (one row per window and axis) for the linear
    entries: (A (6 Nw, P), b (6 Nw,), cluster ids (6 Nw,), Nw, forcing (6,)), ``forcing`` the
    per-axis ratio of the known forcing (thrust, known wrench, Coriolis) to the inertia term
    ``-int phi' M nu`` in ``b``: near 0, the data are unforced on that axis and its mass scale
    (the added mass) is confounded with the drag (only drag / mass is observable)."""
    from ..simulator import Simulator

    vehicle = model.vehicle
    free_effects = sorted({e[0] for e in entries})
    known = clone_model(model)
    for name in free_effects:
        if name != "added_mass":
            known = known.without(name)
    states = np.concatenate([tr.states for tr in trials])
    sim = Simulator(known, num_worlds=max(1, min(len(states), batch)), device=device, check_every=0)
    tau_state = model_wrench_at(sim, states, None)  # known effects + weight, body frame
    R_all = quat_to_matrix(states[:, 3:7])
    nu_r_all = _relative(model, states, R_all)

    col = {}
    for k, (eff, par, idx, *_r) in enumerate(entries):
        col[(eff, par, idx)] = k
    P = len(entries)
    # regressors of every parameter of each involved linear wrench effect; fixed ones are known
    reg_free = np.zeros((len(states), P, 6))
    for name in free_effects:
        if name == "added_mass":
            continue
        e = model.effect(name)
        if name == "linear_drag":
            params = ("d",) if ("linear_drag", "d", (0,)) in col else ("d_pos", "d_neg")
        else:
            params = LINEAR_EFFECTS[name]
        for par in params:
            reg = _wrench_regressors(name, par, nu_r_all, R_all)  # (n, Q, 6)
            vals = np.asarray(e.values[par if par != "d" else "d_pos"], dtype=np.float64)[0].reshape(-1)
            shape = type(e).param(par).shape
            for q, idx in enumerate(np.ndindex(*shape) if shape else [()]):
                k = col.get((name, par, idx))
                if k is None:
                    tau_state += vals[q] * reg[:, q]
                else:
                    reg_free[:, k] += reg[:, q]
    am_free = any(e[0] == "added_mass" for e in entries)
    m_a_known = np.zeros(6)
    if model.has("added_mass") and not am_free:
        m_a_known = np.asarray(model.effect("added_mass").values["m_a"], dtype=np.float64)[0]
    am_reg = _added_mass_regressors(states[:, 7:13], nu_r_all)  # (n, 6, 6)
    nu = states[:, 7:13]
    crb = np.concatenate([vehicle.mass * np.cross(nu[:, 3:], nu[:, :3]),
                          np.cross(nu[:, 3:], nu[:, 3:] @ vehicle.inertia.T)], axis=1)
    ca_known = np.einsum("m,nmj->nj", m_a_known, am_reg)
    M_known = np.zeros((6, 6))
    M_known[:3, :3] = vehicle.mass * np.eye(3)
    M_known[3:, 3:] = vehicle.inertia
    M_known += np.diag(m_a_known)
    A_dir = vehicle.allocation_matrix()
    tau_lag = _value(model, "thruster_lag", "tau_lag", 0.0)
    k_rev = _value(model, "thruster_asymmetry", "k_rev", 1.0)

    A_rows, b_rows, clusters, force_rows, inertia_rows = [], [], [], [], []
    offset, n_win, cluster_id = 0, 0, 0
    for tr in trials:
        n = len(tr.t)
        sl = slice(offset, offset + n)
        offset += n
        target = thrust_curve(vehicle, tr.cmd, k_rev)
        T0 = lag_thrust_states(tr.t, tr.cmd, vehicle, tau_lag, k_rev) if tau_lag > 0 else None
        for w, (a, b) in enumerate(_weak_windows(tr, window)):
            t = tr.t[a:b + 1]
            pw, dpw = _product_weights(t)
            g = slice(sl.start + a, sl.start + b + 1)
            # thrust, zero-order hold per interval, Gauss-Legendre nodes
            h = np.diff(t)
            x, wg = _GL
            tn = t[:-1, None] + 0.5 * h[:, None] * (x[None] + 1)  # (m, 5)
            pn, _ = _phi(tn, t[0], t[-1])
            if T0 is None:
                thr = np.einsum("m,mj->j", (pn * wg).sum(1) * 0.5 * h, target[a:b])
            else:
                tg = target[a:b][:, None, :]
                dec = np.exp(-(tn - t[:-1, None]) / tau_lag)[..., None]
                Tt = tg + (T0[a:b][:, None, :] - tg) * dec  # (m, 5, T)
                thr = np.einsum("mk,mkj->j", pn * wg * 0.5 * h[:, None], Tt)
            int_thrust = A_dir @ thr
            int_state = pw @ tau_state[g]
            int_c = pw @ (crb[g] + ca_known[g])
            int_dphi_nu = dpw @ nu[g]
            rhs = int_thrust + int_state + M_known @ int_dphi_nu - int_c
            force_rows.append(int_thrust + int_state - int_c)  # the known forcing, inertia excluded
            inertia_rows.append(M_known @ int_dphi_nu)
            A = np.zeros((6, P))
            A -= np.einsum("n,npj->jp", pw, reg_free[g])
            if am_free:
                for k, (eff, par, idx, *_r) in enumerate(entries):
                    if eff == "added_mass":
                        m = idx[0]
                        A[m, k] += -dpw @ nu[g][:, m]
                        A[:, k] += pw @ am_reg[g][:, m, :]
            A_rows.append(A)
            b_rows.append(rhs)
            clusters.append(np.full(6, cluster_id + w // CLUSTER_WINDOWS))
            n_win += 1
        cluster_id += 10 ** 6
    if not A_rows:
        raise InputError(f"no weak-form windows: every trial is shorter than window = {window} s")
    F, I = np.array(force_rows), np.array(inertia_rows)
    forcing = np.linalg.norm(F, axis=0) / np.maximum(np.linalg.norm(I, axis=0), 1e-300)
    return np.concatenate(A_rows), np.concatenate(b_rows), np.concatenate(clusters), n_win, forcing


def _value(model, effect, param, default):
    e = model.effect(effect)
    if e is None or param not in e.values:
        return default
    return float(np.asarray(e.values[param]).reshape(-1)[0])


def _solve_weak(A, b, clusters, cond_limit, keep):
    """Weighted LS with per-axis weights (two passes) over the ``keep`` columns.
    Returns (x, robust cov, cond, groups (indices into keep), rms, weights)."""
    axis = np.tile(np.arange(6), len(b) // 6)
    sig = np.array([np.std(b[axis == i]) or 1.0 for i in range(6)])
    cols = np.flatnonzero(keep)
    x = np.zeros(A.shape[1])
    for _ in range(3):
        wt = 1.0 / sig[axis]
        Aw, bw = A[:, cols] * wt[:, None], b * wt
        cond, groups = _collinear(Aw, cond_limit)
        if groups:
            return None, None, cond, [[int(cols[j]) for j in g] for g in groups], float("nan"), sig
        sol, *_ = np.linalg.lstsq(Aw, bw, rcond=None)
        r = b - A[:, cols] @ sol
        sig = np.array([max(np.sqrt(np.mean(r[axis == i] ** 2)), 1e-12) for i in range(6)])
    wt = 1.0 / sig[axis]
    Aw, rw = A[:, cols] * wt[:, None], (b - A[:, cols] @ sol) * wt
    robust, _ = _robust_cov(Aw, rw, clusters)
    x[cols] = sol
    cov = np.zeros((A.shape[1], A.shape[1]))
    cov[np.ix_(cols, cols)] = robust
    return x, cov, cond, [], float(np.sqrt(np.mean(rw ** 2))), sig


# --------------------------------------------------------------------------- nonlinear

def _fit_nonlinear(model, trials, entries, x0, keep, horizon, dt, substeps, sigma, device, max_nfev):
    from scipy.optimize import least_squares

    idx = np.flatnonzero(keep)
    P = len(idx)
    lo = np.array([entries[k][6] for k in idx], dtype=np.float64)
    hi = np.array([entries[k][7] for k in idx], dtype=np.float64)
    typ = np.array([max(abs(x0[k]), TYPICAL[entries[k][0]]) for k in idx])
    start = x0[idx].copy()
    for j, k in enumerate(idx):  # a lag near 0 has no gradient (shorter than a substep): start at LAG_START
        if entries[k][0] == "thruster_lag" and start[j] < LAG_START:
            start[j] = LAG_START
    start = np.clip(start, lo + 1e-3 * typ, hi - 1e-3 * typ)
    windows = make_windows(trials, horizon)
    runner = WindowRunner(model, trials, windows, dt, substeps, n_sets=1 + P, device=device)
    meas = np.concatenate([tr.nu for tr in trials])[runner.pred_rows]
    base_sets = x0.copy()
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(z):
        key = z.tobytes()
        if key in cache:
            return cache[key]
        h = FD_STEP * np.maximum(np.abs(z), typ)
        h = np.where(z + h > hi, -h, h)
        Z = np.tile(z, (1 + P, 1))
        Z[np.arange(1, P + 1), np.arange(P)] += h
        X = np.tile(base_sets, (1 + P, 1))
        X[:, idx] = Z
        runner.set_params(_param_arrays(model, entries, X))
        pred = runner.run()[:, runner.pred_rows]  # (1 + P, n, 6)
        res = (pred - meas[None]) / sigma
        res = np.where(np.isfinite(res), res, 1e3)
        r0 = res[0].reshape(-1)
        J = ((res[1:] - res[0][None]).reshape(P, -1) / h[:, None]).T
        cache.clear()
        cache[key] = (r0, J)
        return r0, J

    sol = least_squares(lambda z: evaluate(z)[0], start, jac=lambda z: evaluate(z)[1], bounds=(lo, hi),
                        x_scale=typ, method="trf", max_nfev=max_nfev, xtol=1e-8, ftol=1e-10, gtol=1e-8)
    r, J = evaluate(sol.x)
    clusters = np.repeat(runner.pred_window, 6)
    x = x0.copy()
    x[idx] = sol.x
    return x, r, J, clusters, len(windows), sol


# --------------------------------------------------------------------------- driver

def fit_model(model, logs: Iterable, free: Sequence[str] | Sequence[tuple[str, str]], *, window: float = 1.0,
              horizon: float | None = 2.0, dt: float | None = None, substeps: int | None = None,
              cond_limit: float = COND_LIMIT, device=None, max_gap: float = 1.0, max_nfev: int = 60,
              trials: Sequence[Trial] | None = None) -> FitResult:
    """Fit the ``free`` parameters of ``model`` (HydroModel or model file) to ``logs``.

    ``window`` [s]: weak-form window; ``horizon`` [s]: multiple-shooting window of the
    nonlinear fit; ``dt``/``substeps``: its simulator grid (see
    :func:`corl_warp.sysid.replay.default_grid`). Returns a :class:`FitResult` whose
    ``model`` holds the estimates (input values where not identifiable).
    """
    from ..model import HydroModel, load_model

    if not isinstance(model, HydroModel):
        model = load_model(model)
    pairs = [tuple(f) for f in free] if free and not isinstance(free[0], str) else parse_free(free)
    if not (window > 0):
        raise InputError(f"window must be > 0 seconds, got {window}")
    if trials is None:
        trials = load_trials(logs, model.vehicle.num_thrusters, max_gap,
                             vehicle_name=f"vehicle {model.vehicle.path.name}")
    work, entries = _prepare(model, pairs)
    names = [e[3] for e in entries]
    x0 = np.array([e[5] for e in entries])
    linear = np.array([e[0] in LINEAR_EFFECTS for e in entries])
    keep = np.ones(len(entries), dtype=bool)
    warnings: list[str] = []
    collinear: list[list[str]] = []
    x, cov = x0.copy(), np.full((len(entries), len(entries)), np.nan)
    cond, rms, n_windows, n_eq = float("nan"), float("nan"), 0, 0
    cond_all = float("nan")
    sigma = noise_levels(trials)
    method = []

    if linear.any():
        method.append("weak-form linear least squares")
        lin_entries = [e for e, l in zip(entries, linear) if l]
        A, b, clusters, n_windows, forcing = weak_form_system(work, trials, lin_entries, window, device)
        lkeep = np.ones(len(lin_entries), dtype=bool)
        lin_names = [e[3] for e in lin_entries]
        axis = np.tile(np.arange(6), len(b) // 6)
        sig0 = np.array([np.std(b[axis == i]) or 1.0 for i in range(6)])
        cond_all, _ = _collinear(A / sig0[axis][:, None], cond_limit)
        unforced = [j for j, e in enumerate(lin_entries) if e[0] == "added_mass" and forcing[e[2][0]] < FORCING_MIN]
        if unforced:
            lkeep[unforced] = False
            collinear.append([lin_names[j] for j in unforced])
            warnings.append("no known force excites " + ", ".join(
                f"{AXES[lin_entries[j][2][0]]} (forcing/inertia {forcing[lin_entries[j][2][0]]:.2g})" for j in unforced)
                + f": {', '.join(lin_names[j] for j in unforced)} confounded with the drag (only drag/mass is "
                  "observable, e.g. coast-down data); kept at their input values")
        while True:
            xl, covl, cond, groups, rms, _ = _solve_weak(A, b, clusters, cond_limit, lkeep)
            if not groups:
                break
            for g in groups:
                collinear.append([lin_names[j] for j in g])
                lkeep[g] = False
            warnings.append(f"collinear parameters (condition number {cond:.3g} > {cond_limit:g}): "
                            f"{', '.join(lin_names[j] for g in groups for j in g)}; kept at their input values")
            if not lkeep.any():
                xl, covl = np.zeros(len(lin_entries)), np.full((len(lin_entries),) * 2, np.nan)
                break
        li = np.flatnonzero(linear)
        x[li[lkeep]] = xl[lkeep]
        keep[li[~lkeep]] = False
        cov[np.ix_(li, li)] = covl
        n_eq = len(b)
        # values a bound forbids (e.g. a negative drag from noise) are clipped, and said so
        for k in li[lkeep]:
            lo, hi = entries[k][6], entries[k][7]
            if not lo <= x[k] <= hi:
                warnings.append(f"{names[k]} = {x[k]:.4g} outside [{lo}, {hi}]; clipped")
                x[k] = min(max(x[k], lo), hi)
        _set_values(work, entries, x, keep & linear)

    if (~linear).any():
        method.append("multiple-shooting nonlinear least squares")
        dt_, sub_ = default_grid(trials, dt, substeps)
        active = keep.copy()
        first = True
        while True:
            xn, r, J, clusters, n_windows_nl, sol = _fit_nonlinear(work, trials, entries, x, active, horizon, dt_,
                                                                   sub_, sigma, device, max_nfev)
            act = np.flatnonzero(active)
            c, groups = _collinear(J, cond_limit)
            cond = c
            if first:
                cond_all = c if not np.isfinite(cond_all) else max(c, cond_all)
                first = False
            if not groups:
                break
            for g in groups:
                collinear.append([names[act[j]] for j in g])
                active[act[g]] = False
            warnings.append(f"collinear parameters (condition number {c:.3g} > {cond_limit:g}): "
                            f"{', '.join(names[act[j]] for g in groups for j in g)}; kept at their input values")
            x[~active] = x0[~active]
            if not active.any():
                break
        if active.any():
            x = xn
            robust, _ = _robust_cov(J, r, clusters)
            cov = np.full((len(entries), len(entries)), np.nan)
            act = np.flatnonzero(active)
            cov[np.ix_(act, act)] = robust
            rms = float(np.sqrt(np.mean(r ** 2)))
            n_eq = len(r)
            n_windows = n_windows_nl
            if not sol.success:
                warnings.append(f"nonlinear fit did not converge: {sol.message}")
        keep = active
        _set_values(work, entries, np.where(keep, x, x0))

    params = []
    for k, (eff, par, idx, name, unit, init, lo, hi) in enumerate(entries):
        if keep[k]:
            se = float(np.sqrt(max(cov[k, k], 0.0))) if np.isfinite(cov[k, k]) else float("nan")
            params.append(FittedParam(eff, par, idx, name, unit, init, float(x[k]), se, float(x[k] - Z95 * se),
                                      float(x[k] + Z95 * se)))
        else:
            params.append(FittedParam(eff, par, idx, name, unit, init, init, identifiable=False))
    return FitResult(work, params, " + ".join(method), cond, collinear, warnings, n_windows, n_eq, rms,
                     noise={a: float(s) for a, s in zip(AXES, sigma)},
                     sources=list(dict.fromkeys(tr.source for tr in trials)),
                     settings={"window": window, "horizon": horizon, "cond_limit": cond_limit,
                               "free": [f"{e}.{p}" for e, p in pairs]},
                     condition_number_all=cond_all)


def sidecar_path(path: str | os.PathLike) -> Path:
    """``FITTED.toml`` -> ``FITTED.fit.json``."""
    path = Path(path)
    return path.with_name(path.stem + ".fit.json")


def save_fit(result: FitResult, path: str | os.PathLike) -> tuple[Path, Path]:
    """Write the fitted model (HydroModel.save, atomic) and the sidecar JSON of estimates,
    standard errors and 95% intervals next to it (atomic). Both texts are made first."""
    from ..io.atomic import atomic_write_text

    path = Path(path)
    side = sidecar_path(path)
    model = result.model
    fitted = ", ".join(dict.fromkeys(f"{p.effect}.{p.param}" for p in result.params if p.identifiable)) or "nothing"
    model.description = (f"fitted by corl-warp fit ({result.method}): {fitted}; "
                         f"standard errors and 95% intervals in {side.name}")
    body = dict(result.to_json(), model=path.name)
    text = json.dumps(body, indent=2) + "\n"
    model.to_toml(relative_to=path.resolve().parent)  # fail before writing anything
    atomic_write_text(side, text)
    model.save(path)
    return path, side
