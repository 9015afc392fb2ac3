"""System identification of a linear diagonal drag model from coast-down trials.

The CORL-AUV paper's protocol (its "System ID, linear diagonal" model): drive the
vehicle to a speed along one body axis, cut the thrusters, let it drift to rest. On the
coasting segment of a trial the axis obeys, per direction (+/-),

    m_eff,i dv_i/dt = -d_i v_i            (surge u, sway v)            [N]
    m_eff,z dw/dt   = -d_z w + b cz(t)    (heave w, b shared by all heave trials)
    I_j dw_j/dt     = -k_j w_j            (roll p, pitch q, yaw r)     [N m]

with d = d_pos while the velocity is positive and d_neg otherwise, v the body-frame
velocity of the COM [m/s], w_j the body angular rate [rad/s], m_eff = mass (+ added mass
when given) [kg], I the diagonal of the inertia about the COM [kg m^2], b [N] the net
buoyancy (buoyancy - weight, + along world +z, i.e. up) and cz = 1 - 2 (qx^2 + qy^2) the
z-z element of the world-from-body rotation (the body-z share of a world-z force; 1 when
level). The ODE is integrated with classical RK4 from the first coasting sample over the
logged sample times; its initial velocity is estimated with the coefficients, started at
the observed value (``fit_v0``; that sample is as noisy as any other, and taking it as
exact biases the coefficients and hides that noise from their standard errors;
``fit_v0=False`` takes it as exact). The coefficients minimise the
predicted-vs-observed velocity error over all trials of an axis with
``scipy.optimize.least_squares``. Standard errors come from the Jacobian at the optimum,
``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance; they assume independent
noise, so they are optimistic for filtered (EKF) states, whose errors are correlated.

Coasting and the excited axis
-----------------------------
A row is *coasting* when every command is inside its thruster's dead band,
``|cmd_k| <= dead_band_k`` (default: the dead bands of the vehicle USD, 0.08 for the
reference vehicle; pass ``dead_band=0`` to require exactly zero commands). Commands are
held until the next row, so from a coasting row on no thrust acts. The coasting segment
of a trial is its *last* run of at least ``min_samples`` consecutive coasting rows. The
excited axis is the body velocity component with the largest absolute value at the first
coasting sample (m/s and rad/s compared as numbers: trials excite one axis, the others
stay near zero); the direction is its sign.

Axes or directions without trials raise :class:`~corl_warp.errors.InputError` unless a
``fill`` coefficient is given, which is then used (and reported as filled).
"""

from __future__ import annotations

import re

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.logs import DEFAULT_MAX_GAP

__all__ = [
    "AXES",
    "AXIS_NAMES",
    "HEAVE",
    "CoastSegment",
    "TrialFit",
    "CoastdownResult",
    "detect_coast",
    "rk4_coast",
    "fit_coastdown",
    "model_toml",
    "write_model_toml",
]

AXES = ("u", "v", "w", "p", "q", "r")  # body velocity columns, in effect order
AXIS_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
HEAVE = 2  # index of the axis that carries the buoyancy bias
_UNITS = ("N s/m",) * 3 + ("N m s/rad",) * 3
_VEL_UNITS = ("m/s",) * 3 + ("rad/s",) * 3


@dataclass(frozen=True)
class CoastSegment:
    """The coasting part of one trial.

    ``t`` (n,) [s] time since the first coasting sample; ``nu`` (n, 6) body velocities
    (u, v, w [m/s], p, q, r [rad/s]); ``cz`` (n,) the z-z element of the world-from-body
    rotation; ``start_row`` the 1-based row of the first coasting sample in ``source``.
    """

    source: str
    trial: str
    start_row: int
    t: np.ndarray
    nu: np.ndarray
    cz: np.ndarray
    axis: int
    direction: int  # +1 or -1

    @property
    def v(self) -> np.ndarray:
        """(n,) the excited velocity component [m/s or rad/s]."""
        return self.nu[:, self.axis]

    @property
    def v0(self) -> float:
        """Excited velocity at the first coasting sample [m/s or rad/s]."""
        return float(self.nu[0, self.axis])


@dataclass(frozen=True)
class TrialFit:
    """How the fitted model reproduces one trial's coasting segment."""

    source: str
    trial: str
    start_row: int  # 1-based row of the first coasting sample
    axis: int  # 0..5, see AXES
    direction: int  # +1 or -1
    v0: float  # [m/s or rad/s] excited velocity at the start of coasting
    duration: float  # [s] of coasting used
    samples: int
    rmse: float  # [m/s or rad/s] predicted-vs-observed velocity of the excited axis


@dataclass
class CoastdownResult:
    """Fitted linear diagonal drag, body frame, in effect order (u, v, w, p, q, r).

    ``d_pos``/``d_neg`` (6,) [N s/m for u v w, N m s/rad for p q r] act while the velocity
    is positive/negative; ``*_se`` their standard errors (NaN where filled);
    ``filled_pos``/``filled_neg`` (6,) mark coefficients taken from ``fill``;
    ``buoyancy_bias`` [N] net buoyancy along world +z found on the heave axis (removed
    from the drag, not part of it) with ``buoyancy_bias_se``; ``m_eff`` (6,) [kg, kg m^2]
    the masses used; ``trials`` one :class:`TrialFit` per trial used.
    """

    d_pos: np.ndarray
    d_neg: np.ndarray
    d_pos_se: np.ndarray
    d_neg_se: np.ndarray
    filled_pos: np.ndarray
    filled_neg: np.ndarray
    buoyancy_bias: float
    buoyancy_bias_se: float
    m_eff: np.ndarray
    vehicle: Path | None
    trials: list[TrialFit] = field(default_factory=list)

    def trial_rmse(self) -> dict[tuple[str, str], float]:
        """Per-trial RMSE [m/s or rad/s], keyed by (source, trial)."""
        return {(f.source, f.trial): f.rmse for f in self.trials}

    def table(self) -> str:
        """A plain-text table of the coefficients, their standard errors and fit quality."""
        head = f"{'axis':<6} {'dir':<3} {'trials':>6} {'d':>10} {'se':>9} {'se %':>6} {'rmse':>9}  unit"
        lines = [head, "-" * len(head)]
        for i in range(6):
            for sign, d, se, filled in ((+1, self.d_pos, self.d_pos_se, self.filled_pos),
                                        (-1, self.d_neg, self.d_neg_se, self.filled_neg)):
                fits = [f for f in self.trials if f.axis == i and f.direction == sign]
                rmse = math.sqrt(np.mean([f.rmse ** 2 for f in fits])) if fits else float("nan")
                rel = 100.0 * se[i] / d[i] if d[i] > 0 and np.isfinite(se[i]) else float("nan")
                note = "  (filled)" if filled[i] else ""
                lines.append(f"{AXES[i]:<6} {'+' if sign > 0 else '-':<3} {len(fits):>6} {d[i]:>10.4g} "
                             f"{se[i]:>9.3g} {rel:>6.2f} {rmse:>9.3g}  {_UNITS[i]}, rmse {_VEL_UNITS[i]}{note}")
        lines.append(f"buoyancy bias (net, world +z): {self.buoyancy_bias:.4g} N +/- {self.buoyancy_bias_se:.3g} N")
        return "\n".join(lines)


# --------------------------------------------------------------------------- segments

def _dead_band(dead_band, n_cmd: int, vehicle, source: str) -> np.ndarray:
    if dead_band is None:
        if vehicle is None:
            return np.zeros(n_cmd)
        db = np.asarray(vehicle.thruster_dead_band, dtype=np.float64)
        if db.shape != (n_cmd,):
            raise InputError(f"{source}: the log has {n_cmd} command columns but the vehicle "
                             f"{vehicle.path} has {db.size} thrusters; pass dead_band explicitly")
        return db
    db = np.broadcast_to(np.asarray(dead_band, dtype=np.float64), (n_cmd,)).copy()
    if np.any(~np.isfinite(db)) or np.any(db < 0) or np.any(db >= 1):
        raise InputError(f"dead_band must be in [0, 1), got {dead_band}")
    return db


def detect_coast(trial: pd.DataFrame, dead_band: float | Sequence[float] = 0.0, *, source: str = "<log>",
                 min_samples: int = 10, min_speed: float = 0.02) -> CoastSegment:
    """Find the coasting segment, excited axis and direction of one validated trial.

    ``trial`` is one trial of :func:`corl_warp.io.logs.read_log` (index = row - 1);
    ``dead_band`` a command magnitude (or one per command column) at or below which a
    thruster gives no thrust; ``min_samples`` the shortest coasting run accepted;
    ``min_speed`` [m/s or rad/s] the least excited speed at the start of coasting.

    The excited axis is the one the trial id names when it starts with an axis and a sign
    (``"v+0"``, ``"r-3"``, as ``corl-warp trials coastdown`` writes them); otherwise the
    velocity component of largest magnitude at the start of coasting (m/s and rad/s compared
    as plain numbers, which can pick a roll rate induced by a sway drive: name your trials).
    """
    from ..io.logs import command_columns

    tid = str(trial["trial"].iloc[0]) if "trial" in trial.columns else "0"
    where = f"{source}: trial '{tid}'"
    cmds = command_columns(trial)
    db = np.broadcast_to(np.asarray(dead_band, dtype=np.float64), (len(cmds),))
    a = trial[cmds].to_numpy(dtype=np.float64)
    coasting = np.all(np.abs(a) <= db, axis=1)
    # runs of coasting rows: [start, stop)
    edges = np.diff(np.r_[0, coasting.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs = [(s, e) for s, e in zip(starts, stops) if e - s >= min_samples]
    if not runs:
        longest = int(max((e - s for s, e in zip(starts, stops)), default=0))
        raise InputError(f"{where}: no coasting segment (all commands within the dead band {db.max():g}) of at "
                         f"least {min_samples} rows; the longest has {longest}")
    s, e = runs[-1]
    seg = trial.iloc[s:e]
    nu = seg[list(AXES)].to_numpy(dtype=np.float64)
    named = re.match(r"^([uvwpqr])[+-]", tid)
    axis = AXES.index(named.group(1)) if named else int(np.argmax(np.abs(nu[0])))
    v0 = nu[0, axis]
    row = int(seg.index[0]) + 1 if pd.api.types.is_integer_dtype(seg.index) else s + 1
    if abs(v0) < min_speed:
        raise InputError(f"{where}: row {row}: coasting starts at rest (largest |velocity| {abs(v0):.3g} in column "
                         f"'{AXES[axis]}' < min_speed {min_speed:g}); not a coast-down trial")
    k = max(1, len(nu) // 5)  # drag slows a coasting vehicle: the last fifth is slower than the first
    first, last = np.sign(v0) * nu[:k, axis].mean(), np.sign(v0) * nu[-k:, axis].mean()
    if axis != HEAVE and last >= first:  # (heave may rise towards the terminal speed of a net buoyancy)
        raise InputError(f"{where}: row {row}: the speed in column '{AXES[axis]}' does not decay while coasting "
                         f"({first:.3g} at the start, {last:.3g} at the end); not a coast-down trial")
    q = seg[["qx", "qy"]].to_numpy(dtype=np.float64)
    cz = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    t = seg["t"].to_numpy(dtype=np.float64)
    return CoastSegment(source=source, trial=tid, start_row=row, t=t - t[0], nu=nu, cz=cz,
                        axis=axis, direction=1 if v0 > 0 else -1)


# --------------------------------------------------------------------------- ODE

def rk4_coast(t: np.ndarray, v0: np.ndarray, d_pos, d_neg, m: float, bias=0.0, cz: np.ndarray | None = None,
              max_step: float = 0.02) -> np.ndarray:
    """Integrate ``m dv/dt = -d(v) v + bias * cz`` with classical RK4 on the sample times.

    ``t`` (S, N) [s] sample times of S trials (rows padded with NaN after their end),
    ``v0`` (S,) or (B, S) initial velocities [m/s or rad/s]; ``d_pos``/``d_neg``/``bias``
    [N s/m or N m s/rad; N or N m] scalars or (B, 1) arrays for B parameter sets;
    ``m`` [kg or kg m^2]; ``cz`` (S, N) held over each interval
    (default 1). Each interval is split into equal steps of at most ``max_step`` [s].
    Returns (B, S, N) predicted velocities (NaN where ``t`` is NaN).
    """
    t = np.atleast_2d(np.asarray(t, dtype=np.float64))
    S, N = t.shape
    d_pos = np.reshape(np.asarray(d_pos, dtype=np.float64), (-1, 1))
    d_neg = np.reshape(np.asarray(d_neg, dtype=np.float64), (-1, 1))
    bias = np.reshape(np.asarray(bias, dtype=np.float64), (-1, 1))
    B = max(d_pos.shape[0], d_neg.shape[0], bias.shape[0])
    cz = np.ones((S, N)) if cz is None else np.asarray(cz, dtype=np.float64)
    dt = np.nan_to_num(np.diff(t, axis=1), nan=0.0)  # (S, N-1); 0 past a trial's end
    out = np.empty((B, S, N))
    v = np.broadcast_to(np.asarray(v0, dtype=np.float64), (B, S)).copy()
    out[:, :, 0] = v
    inv_m = 1.0 / m

    def f(x, force):
        return (force - np.where(x > 0.0, d_pos, d_neg) * x) * inv_m

    for k in range(N - 1):
        n_sub = max(1, int(math.ceil(dt[:, k].max() / max_step - 1e-9)))
        h = dt[:, k] / n_sub  # (S,)
        force = bias * cz[:, k]  # (B, S)
        for _ in range(n_sub):
            k1 = f(v, force)
            k2 = f(v + 0.5 * h * k1, force)
            k3 = f(v + 0.5 * h * k2, force)
            k4 = f(v + h * k3, force)
            v = v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[:, :, k + 1] = v
    out[:, np.isnan(t)] = np.nan
    return out


# --------------------------------------------------------------------------- fit

def _pad(segs: list[CoastSegment]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = max(len(s.t) for s in segs)
    t = np.full((len(segs), n), np.nan)
    v = np.full((len(segs), n), np.nan)
    cz = np.ones((len(segs), n))
    for i, s in enumerate(segs):
        t[i, :len(s.t)], v[i, :len(s.t)], cz[i, :len(s.t)] = s.t, s.v, s.cz
    return t, v, cz, ~np.isnan(t)


def _initial_rate(segs: list[CoastSegment]) -> float:
    """Decay rate d/m [1/s] from a log-linear fit of |v| while it is above a third of |v0|."""
    rates = []
    for s in segs:
        a = np.abs(s.v)
        keep = a > max(abs(s.v0) / 3.0, 1e-9)
        keep &= np.cumprod(keep).astype(bool)  # the initial run only
        if keep.sum() >= 3 and s.t[keep][-1] > 0:
            slope = np.polyfit(s.t[keep], np.log(a[keep]), 1)[0]
            if slope < 0:
                rates.append(-slope)
    return float(np.median(rates)) if rates else 1.0


def _fit_axis(segs: list[CoastSegment], m: float, d_fixed: dict[int, float], fit_bias: bool, fit_v0: bool,
              max_step: float):
    """Least squares on one axis. Returns ({+1: d, -1: d}, {+1: se, -1: se}, b, b_se, predictions).

    Parameters: d for each direction not in ``d_fixed``, then the bias (heave), then, with
    ``fit_v0``, each trial's initial velocity (a nuisance parameter, started at the
    observed first coasting sample).
    """
    from scipy.optimize import least_squares

    t, vobs, cz, valid = _pad(segs)
    S = len(segs)
    dirs = [s for s in (+1, -1) if s not in d_fixed]
    d_init = m * _initial_rate(segs)
    names = [("d", s) for s in dirs] + ([("b", 0)] if fit_bias else [])
    G = len(names)  # global parameters
    vmax = float(np.nanmax(np.abs(vobs)))
    x0 = np.r_[[d_init if k == "d" else 0.0 for k, _ in names], vobs[:, 0] if fit_v0 else []]
    lo = np.r_[[0.0 if k == "d" else -np.inf for k, _ in names], np.full(S if fit_v0 else 0, -np.inf)]
    scale = np.r_[[max(d_init, 1e-6) if k == "d" else max(0.05 * d_init * vmax, 1e-6) for k, _ in names],
                  np.full(S if fit_v0 else 0, max(0.01 * vmax, 1e-6))]

    def predict(X):  # X (B, G [+ S]) -> (B, S, N)
        X = np.atleast_2d(X)
        col = {key: X[:, j:j + 1] for j, key in enumerate(names)}
        ones = np.ones((X.shape[0], 1))
        dp = col.get(("d", +1), ones * d_fixed.get(+1, 0.0))
        dn = col.get(("d", -1), ones * d_fixed.get(-1, 0.0))
        b = col.get(("b", 0), ones * 0.0)
        v0 = X[:, G:] if fit_v0 else vobs[:, 0]
        return rk4_coast(t, v0, dp, dn, m, bias=b, cz=cz, max_step=max_step)

    def residuals(x):
        return (predict(x)[0] - vobs)[valid]

    def jac(x):
        # one batched integration: the base point, each global parameter moved, and all initial
        # velocities moved at once (trial i depends only on its own v0_i)
        h = 1e-6 * np.maximum(np.abs(x), scale)
        step = np.zeros((G + 1 + int(fit_v0), len(x)))
        step[np.arange(1, G + 1), np.arange(G)] = h[:G]
        if fit_v0:
            step[G + 1, G:] = h[G:]
        X = x + step
        p = predict(X)
        J = np.zeros((int(valid.sum()), len(x)))
        J[:, :G] = ((p[1:G + 1] - p[0]) / h[:G, None, None])[:, valid].T
        if fit_v0:
            dv = (p[G + 1] - p[0]) / h[G:, None]  # (S, N)
            rows = np.broadcast_to(np.arange(S)[:, None], valid.shape)[valid]
            J[np.arange(len(rows)), G + rows] = dv[valid]
        return J

    sol = least_squares(residuals, x0, jac=jac, bounds=(lo, np.full_like(lo, np.inf)), x_scale=scale,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10)
    J = jac(sol.x)
    dof = max(int(valid.sum()) - len(sol.x), 1)
    s2 = 2.0 * sol.cost / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    d = dict(d_fixed)
    d_se = {s: float("nan") for s in d_fixed}
    b, b_se = 0.0, float("nan")
    for j, (k, s) in enumerate(names):
        if k == "d":
            d[s], d_se[s] = float(sol.x[j]), float(se[j])
        else:
            b, b_se = float(sol.x[j]), float(se[j])
    pred = predict(sol.x)[0]
    return d, d_se, b, b_se, [pred[i, valid[i]] for i in range(S)]


def _as_vehicle(vehicle):
    from ..assets import resolve_asset
    from ..vehicle import Vehicle, load_vehicle

    if vehicle is None or isinstance(vehicle, Vehicle):
        return vehicle
    return load_vehicle(resolve_asset(vehicle))


def fit_coastdown(logs: Iterable[str | os.PathLike | pd.DataFrame], vehicle="assets/usd/reference_auv.usda", *,
                  added_mass: Sequence[float] | None = None, dead_band: float | Sequence[float] | None = None,
                  fill: float | None = None, fit_bias: bool = True, fit_v0: bool = True,
                  max_gap: float = DEFAULT_MAX_GAP, min_samples: int = 10,
                  min_speed: float = 0.02, max_step: float = 0.02) -> CoastdownResult:
    """Fit the linear diagonal drag model to coast-down logs (see the module docstring).

    ``logs``: paths of trajectory logs (docs/spec/data-formats.md) or DataFrames, any
    number of trials each; ``vehicle``: USD path (or a loaded
    :class:`~corl_warp.vehicle.Vehicle`) giving the mass [kg], the inertia diagonal
    [kg m^2] and the dead bands; ``added_mass`` (6,) [kg, kg m^2] added to the diagonal;
    ``dead_band`` overrides the vehicle's; ``fill`` [N s/m or N m s/rad] the coefficient
    used for an axis/direction without trials (default: that is an error); ``fit_bias``
    estimates the heave buoyancy bias (else it is held at 0); ``fit_v0`` also estimates each
    trial's initial velocity instead of taking the (noisy) first coasting sample as exact,
    which removes that sample's noise from the coefficients and makes their standard errors
    account for it; ``max_gap`` [s] the log
    reader's gap limit; ``max_step`` [s] the largest RK4 step.
    """
    from ..io.logs import command_columns, read_log, split_trials, validate_log

    veh = _as_vehicle(vehicle)
    if veh is None:
        raise InputError("fit_coastdown needs a vehicle (mass and inertia)")
    m_eff = np.r_[np.full(3, veh.mass), np.diag(veh.inertia)].astype(np.float64)
    if added_mass is not None:
        am = np.asarray(added_mass, dtype=np.float64).reshape(-1)
        if am.shape != (6,) or not np.all(np.isfinite(am)) or np.any(m_eff + am <= 0):
            raise InputError(f"added_mass must be 6 finite numbers [kg x3, kg m^2 x3] leaving positive masses, "
                             f"got {list(am)}")
        m_eff = m_eff + am
    if fill is not None and not (np.isfinite(fill) and fill >= 0):
        raise InputError(f"fill must be a non-negative drag coefficient, got {fill}")

    from ..io.validate import distinct_files

    logs = list(logs)
    distinct_files(logs, "log")  # the same data twice would count as twice the trials
    segs: list[CoastSegment] = []
    for k, log in enumerate(logs):
        if isinstance(log, pd.DataFrame):
            source = f"<DataFrame {k}>"
            df = validate_log(log, source=source, max_gap=max_gap)
        else:
            source = str(log)
            df = read_log(log, max_gap=max_gap)
        db = _dead_band(dead_band, len(command_columns(df)), veh, source)
        for tr in split_trials(df):
            segs.append(detect_coast(tr, db, source=source, min_samples=min_samples, min_speed=min_speed))
    if not segs:
        raise InputError("no coast-down trials given")

    d = {+1: np.zeros(6), -1: np.zeros(6)}
    se = {+1: np.full(6, np.nan), -1: np.full(6, np.nan)}
    filled = {+1: np.zeros(6, bool), -1: np.zeros(6, bool)}
    bias, bias_se = 0.0, float("nan")
    fits: list[TrialFit] = []
    missing = [f"{AXES[i]}{'+' if s > 0 else '-'} ({AXIS_NAMES[i]})" for i in range(6) for s in (+1, -1)
               if not any(g.axis == i and g.direction == s for g in segs)]
    if missing and fill is None:
        raise InputError(f"no coast-down trials for {', '.join(missing)}; record them or give a fill value")
    for i in range(6):
        axis_segs = [g for g in segs if g.axis == i]
        fixed = {s: float(fill) for s in (+1, -1) if not any(g.direction == s for g in axis_segs)}
        for s in fixed:
            d[s][i], filled[s][i] = fixed[s], True
        if not axis_segs:
            continue
        di, dse, b, bse, preds = _fit_axis(axis_segs, float(m_eff[i]), fixed, fit_bias and i == HEAVE, fit_v0,
                                                 max_step)
        for s in (+1, -1):
            d[s][i], se[s][i] = di[s], dse[s]
        if i == HEAVE and fit_bias:
            bias, bias_se = b, bse
        for g, p in zip(axis_segs, preds):
            fits.append(TrialFit(source=g.source, trial=g.trial, start_row=g.start_row, axis=i,
                                 direction=g.direction, v0=g.v0, duration=float(g.t[-1]), samples=len(g.t),
                                 rmse=float(np.sqrt(np.mean((p - g.v) ** 2)))))
    return CoastdownResult(d_pos=d[+1], d_neg=d[-1], d_pos_se=se[+1], d_neg_se=se[-1], filled_pos=filled[+1],
                           filled_neg=filled[-1], buoyancy_bias=bias, buoyancy_bias_se=bias_se, m_eff=m_eff,
                           vehicle=veh.path, trials=fits)


# --------------------------------------------------------------------------- model file

def _vehicle_ref(vehicle: Path, out: Path) -> str:
    """How the model file names the vehicle: package-relative for the package's assets, else
    relative to the model file's folder (resolve_asset looks there first)."""
    from ..assets import asset_name

    vehicle = Path(vehicle).resolve()
    return asset_name(vehicle) or Path(os.path.relpath(vehicle, out.resolve().parent)).as_posix()


def _num(x: float) -> str:
    return repr(float(f"{float(x):.7g}"))


def model_toml(result: CoastdownResult, vehicle: str, *, net_buoyancy: bool = False) -> str:
    """The model file text (docs/spec/effects.md): vehicle, buoyancy, linear_drag.

    With ``net_buoyancy`` the fitted bias is kept as a ``net_buoyancy`` effect; by default
    it is only recorded in a comment (the paper removes it).
    """
    def arr(a):
        return "[" + ", ".join(_num(x) for x in a) + "]"

    se_p = ", ".join("filled" if f else f"{s:.3g}" for s, f in zip(result.d_pos_se, result.filled_pos))
    se_n = ", ".join("filled" if f else f"{s:.3g}" for s, f in zip(result.d_neg_se, result.filled_neg))
    lines = [
        "# Linear diagonal drag identified from coast-down trials (corl-warp sysid coastdown).",
        f"# {len(result.trials)} trials; m_eff = {arr(result.m_eff)} [kg x3, kg m^2 x3].",
        f"# standard errors d_pos: [{se_p}]",
        f"# standard errors d_neg: [{se_n}]",
        f"# buoyancy bias (net, world +z) = {result.buoyancy_bias:.6g} N +/- {result.buoyancy_bias_se:.3g} N"
        + ("" if net_buoyancy else " (removed, not modelled)"),
        f'vehicle = "{vehicle}"',
        "",
        "[[effect]]",
        'name = "buoyancy"',
        "",
        "[[effect]]",
        'name = "linear_drag"',
        "# [N s/m] for u v w, [N m s/rad] for p q r; d_pos while the velocity is positive",
        f"d_pos = {arr(result.d_pos)}",
        f"d_neg = {arr(result.d_neg)}",
    ]
    if net_buoyancy:
        lines += ["", "[[effect]]", 'name = "net_buoyancy"', f"delta_B = {_num(result.buoyancy_bias)}"]
    return "\n".join(lines) + "\n"


def write_model_toml(result: CoastdownResult, path: str | os.PathLike, *, vehicle: str | os.PathLike | None = None,
                     net_buoyancy: bool = False) -> Path:
    """Write the fitted model file atomically. ``vehicle`` (default: the fitted one) is
    written package-relative for the package's assets, else relative to ``path``."""
    from ..io.atomic import atomic_write_text

    path = Path(path)
    veh = vehicle if vehicle is not None else result.vehicle
    if veh is None:
        raise InputError("write_model_toml needs the vehicle path")
    atomic_write_text(path, model_toml(result, _vehicle_ref(Path(veh), path), net_buoyancy=net_buoyancy))
    return path
