"""Fit effect coefficients of a model to trajectory logs.

Free parameters are named ``EFFECT`` (its default parameter) or ``EFFECT.PARAM``; an effect
the model lacks is added with its default values first. Two estimators:

Linear, weak form (the effects whose equations of motion are linear in their coefficients,
:data:`~corl_warp.sysid.regressors.LINEAR_EFFECTS`: ``linear_drag`` d | d_pos, d_neg;
``quadratic_drag`` c; ``coupled_drag`` C; ``net_buoyancy`` delta_B; ``added_mass`` m_a;
``cob_offset`` delta_r; ``thruster_asymmetry`` k_rev): the equations of motion
(docs/spec/effects.md) are multiplied by a test function over short windows of each trial
(``window`` seconds, hop ``window / 2``) and integrated by parts, so that no acceleration is
differenced (:mod:`corl_warp.sysid.weakform`). With the free coefficients at zero the
integral residual y0 of the model remains; each coefficient contributes a column
(:mod:`corl_warp.sysid.regressors`), and y0 = A theta at the true coefficients. The wrench of
the non-free effects (and the weight) is evaluated at the measured states through the
Simulator. The stacked equations of all windows and axes are solved by weighted least squares,
each axis weighted by the inverse of its residual standard deviation (two passes).

Nonlinear, multiple shooting (``current`` v_c; ``thruster_lag`` tau_lag): windows of
``horizon`` seconds start from the measured states (:mod:`corl_warp.sysid.replay`) and the
predicted-minus-measured body velocities, each axis divided by its noise level
(:func:`~corl_warp.sysid.stats.noise_levels`), are minimised with
``scipy.optimize.least_squares``. The Jacobian is by forward differences, all perturbed
parameter sets running as parallel worlds of one Simulator with the base set. When linear
parameters are free too, the weak form gives their starting values and the nonlinear fit
refines all parameters jointly.

Uncertainty: standard errors from a cluster-robust (sandwich) covariance, clusters being
blocks of consecutive windows (weak form) or windows (multiple shooting), so correlated
errors within a cluster (overlapping windows, the noisy start state of a window) are
accounted for; 95% intervals are +/- 1.96 standard errors.

Collinearity (e.g. added mass and drag from coast-down data alone, where only drag / mass is
observable): the condition number of the column-scaled design (Jacobian) is reported. Above
``cond_limit`` (:data:`~corl_warp.sysid.defaults.ESTIMATE_COND_LIMIT`) the parameters that load on the
near-null singular directions are flagged *not identifiable*: they keep their input
values, are not reported as estimates, and the others are refitted without them.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..errors import InputError
from ..io.logs import DEFAULT_MAX_GAP
from .defaults import ESTIMATE_COND_LIMIT, HORIZON, MAX_NFEV, WINDOW
from .regressors import FIT_SPECS, param_array, param_label
from .replay import AXES, Trial, WindowRunner, clone_model, default_grid, load_trials, make_windows, mass_matrix
from .stats import noise_levels, robust_cov
from .weakform import WeakForm

__all__ = [
    "FORCING_MIN",
    "FittedParam",
    "FitResult",
    "parse_free",
    "weak_form_system",
    "fit_model",
    "save_fit",
]

FORCING_MIN = 0.05  # known forcing / inertia term below which an axis' added mass is not identifiable
NULL_LOADING = 0.2  # a parameter loading above this on a near-null direction is not identifiable
FD_STEP = 2e-3  # forward-difference step, relative to max(|x|, typical)
Z95 = 1.959963984540054
LAG_START = 0.1  # [s] starting value of thruster_lag.tau_lag when the model's is (near) 0
CLUSTER_WINDOWS = 8  # weak-form windows per cluster (block) for the robust covariance


# --------------------------------------------------------------------------- free parameters

def parse_free(specs: Iterable[str]) -> list[tuple[str, str]]:
    """``["linear_drag", "current.v_c"]`` -> ``[("linear_drag", "d"), ("current", "v_c")]``.

    Raises :class:`InputError` for an effect or parameter that cannot be fitted."""
    known = {name: spec.params for name, spec in FIT_SPECS.items()}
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
        return param_array(self.model, effect, param)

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
        shape = p.shape_for(model.vehicle)
        values = param_array(model, eff, par)
        spec = FIT_SPECS.get(eff)
        active = spec.active(e, par) if spec is not None and spec.active is not None else None
        if active is not None and not active.any():
            raise InputError(f"'{eff}.{par}': no coefficient is selected for fitting (its mask is all 0)")
        for idx in np.ndindex(*shape) if shape else [()]:
            if active is not None and not active[idx]:
                continue
            entries.append((eff, par, idx, param_label(eff, par, idx, shape), p.unit, float(values[idx]), p.lo,
                            p.hi))
    return model, entries


def _set_values(model, entries, x: np.ndarray, mask=None) -> None:
    """Write scalar values ``x`` (for entries where ``mask``) into ``model``'s effects."""
    grouped: dict[tuple[str, str], list] = {}
    for k, (eff, par, idx, *_rest) in enumerate(entries):
        if mask is None or mask[k]:
            grouped.setdefault((eff, par), []).append((idx, x[k]))
    for (eff, par), items in grouped.items():
        cur = np.array(param_array(model, eff, par))
        for idx, v in items:
            cur[idx] = v
        model.effect(eff).set(par, cur)


def _param_arrays(model, entries, X: np.ndarray) -> list[dict]:
    """Full parameter arrays for WindowRunner.set_params, one dict per row of X (scalars per entry)."""
    base = {}
    for eff, par, *_r in entries:
        if (eff, par) not in base:
            base[(eff, par)] = np.array(param_array(model, eff, par))
    out = []
    for row in X:
        d = {k: v.copy() for k, v in base.items()}
        for k, (eff, par, idx, *_r) in enumerate(entries):
            d[(eff, par)][idx] = row[k]
        out.append(d)
    return out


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

def weak_form_system(model, trials: Sequence[Trial], entries, window: float = WINDOW, device=None):
    """The stacked weak-form equations A x = b (one row per window and axis) for the linear
    entries: (A (6 Nw, P), b (6 Nw,), cluster ids (6 Nw,), Nw, forcing (6,)).

    ``b`` is the weak-form residual (:meth:`~corl_warp.sysid.weakform.WeakForm.residual`) of
    ``model`` with the free coefficients at zero and ``A`` their columns
    (:meth:`~corl_warp.sysid.weakform.WeakForm.linear_columns`), so that A x = b at the true
    coefficients x. ``forcing`` is the per-axis ratio of the known forcing (thrust, the known
    wrench and weight, Coriolis) to the inertia term ``int phi' M nu``: near 0, the data are
    unforced on that axis and its mass scale (the added mass) is confounded with the drag (only
    drag / mass is observable)."""
    wf = WeakForm(trials, window)
    zero = clone_model(model)
    for eff, par in dict.fromkeys((e[0], e[1]) for e in entries):  # the free coefficients at zero (only those)
        cur = np.array(param_array(zero, eff, par))
        for e_eff, e_par, idx, *_r in entries:
            if (e_eff, e_par) == (eff, par):
                cur[idx] = 0.0
        zero.effect(eff).set(par, cur)
    y0 = wf.residual(zero, device=device)  # (Nw, 6)
    motion = wf.motion(zero)
    X = np.zeros((wf.num_windows, 6, len(entries)))
    columns: dict[tuple[str, str], np.ndarray] = {}
    for k, (eff, par, idx, *_r) in enumerate(entries):
        if (eff, par) not in columns:
            columns[(eff, par)] = wf.linear_columns(zero, eff, par, motion)
        shape = type(zero.effect(eff)).param(par).shape_for(zero.vehicle)
        X[:, :, k] = columns[(eff, par)][:, :, np.ravel_multi_index(idx, shape) if shape else 0]
    inertia = wf.integrate_d(wf.states[:, 7:13] @ mass_matrix(model.vehicle, param_array(zero, "added_mass")).T)
    known = -(y0 + inertia)  # thrust + known wrench - Coriolis terms
    forcing = np.linalg.norm(known, axis=0) / np.maximum(np.linalg.norm(inertia, axis=0), 1e-300)
    clusters = np.repeat(wf.win.trial * 10 ** 6 + wf.win.k // CLUSTER_WINDOWS, 6)
    return X.reshape(-1, len(entries)), y0.reshape(-1), clusters, wf.num_windows, forcing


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
    robust, _ = robust_cov(Aw, rw, clusters)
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
    typ = np.array([max(abs(x0[k]), FIT_SPECS[entries[k][0]].scale) for k in idx])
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

def fit_model(model, logs: Iterable, free: Sequence[str] | Sequence[tuple[str, str]], *, window: float = WINDOW,
              horizon: float | None = HORIZON, dt: float | None = None, substeps: int | None = None,
              cond_limit: float = ESTIMATE_COND_LIMIT, device=None, max_gap: float = DEFAULT_MAX_GAP,
              max_nfev: int = MAX_NFEV, trials: Sequence[Trial] | None = None) -> FitResult:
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
    linear = np.array([FIT_SPECS[e[0]].linear for e in entries])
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
            robust, _ = robust_cov(J, r, clusters)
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
