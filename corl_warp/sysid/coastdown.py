"""System identification of a linear diagonal drag model from coast-down trials.

The CORL-AUV paper's protocol (its "System ID, linear diagonal" model): drive the
vehicle to a speed along one body axis, cut the thrusters, let it drift to rest. On the
coasting segment of a trial the excited axis i obeys, per direction (+/-),

    m_eff,i dnu_i/dt = -d_i nu_i + g_i(t)

with d_i = d_pos,i while nu_i is positive and d_neg,i otherwise, nu = (u, v, w [m/s],
p, q, r [rad/s]) the body velocity of the COM, m_eff = the diagonal of M_RB (mass x3, the
inertia diagonal about the COM) plus the added mass when given [kg, kg m^2], and g_i the
i-th row of the known forcing [N or N m]

    g = tau_hs(R) - C_RB(nu) nu - C_A(nu) nu + b R^T e_z (heave trials only)

- ``hydrostatics`` (default on): the vehicle's buoyancy B = rho g V (volume, water and
  gravity of the USD) at its COB r_b and its weight W = m g at the COM: force
  (B - W) R^T e_z, moment r_b x B R^T e_z, R the world-from-body rotation. With the COB
  above the COM a roll or pitch coast-down is a damped oscillation, not an exponential;
  fitted without these terms (``hydrostatics=False``, the paper's literal 1-DOF model
  ``I w' = -k w``) its drag comes out far too large.
- the COB height ``z_b`` (default ``fit_cob``): roll and pitch trials refine the USD's
  height of the COB above the COM (the metacentric height, rarely known well), each axis
  its own estimate with a standard error; ``fit_cob=False`` takes the USD's as exact.
- ``coupling`` (default on): Fossen's Coriolis terms C_RB(nu) nu = (m w x v, w x I w) and,
  with ``added_mass``, C_A(nu) nu (docs/spec/effects.md). For a diagonal mass matrix row i
  of them does not contain nu_i, so they are evaluated on the logged velocities.
- ``b`` [N]: a net buoyancy along world +z beyond the vehicle's own B - W, estimated on the
  heave trials (``fit_bias``; with ``hydrostatics=False`` it is the whole net buoyancy).

The attitude and the other velocity components come from the log (linear between samples),
so each axis stays a scalar ODE driven by a known forcing. It is integrated with classical
RK4 from the first coasting sample over the logged sample times; its initial velocity is
estimated with the coefficients, started at the observed value (``fit_v0``; that sample is
as noisy as any other, and taking it as exact biases the coefficients and hides that noise
from their standard errors; ``fit_v0=False`` takes it as exact). The coefficients minimise
the predicted-vs-observed velocity error over all trials of an axis with
``scipy.optimize.least_squares``, started from the linear least-squares solution of the
integrated equation. Standard errors come from the Jacobian at the optimum,
``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance; they assume independent
noise, so they are optimistic for filtered (EKF) states, whose errors are correlated.
Coast-down trials identify d / m_eff only: an added mass left out scales the drag by
m_eff / (m_eff + m_a) without spoiling the fit, so give it when it is known.

Fit quality
-----------
Each trial's sensor noise is estimated from the third differences of its excited velocity
(:func:`~corl_warp.sysid.stats.white_noise_std`). An axis and direction whose RMSE is more
than :data:`FLAG_RATIO` times that noise (and more than :data:`FLAG_FLOOR` of the trials'
start speed) is *flagged*, in the table and in the model file, with its likely cause: an
oscillation the model does not explain (a restoring moment left out, or a COB other than the
USD's), a misfit growing with the speed (drag not linear in it), a vehicle that does not come
to rest where the model says (a current, a net buoyancy), or else an effect outside the model
or a log problem.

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
from ..rotations import quat_to_matrix

__all__ = [
    "AXES",
    "AXIS_NAMES",
    "HEAVE",
    "FLAG_RATIO",
    "FLAG_FLOOR",
    "CoastSegment",
    "TrialFit",
    "FitFlag",
    "CoastdownResult",
    "detect_coast",
    "rk4_coast",
    "fit_coastdown",
    "fitted_cob",
    "model_toml",
    "write_model_toml",
]

AXES = ("u", "v", "w", "p", "q", "r")  # body velocity columns, in effect order
AXIS_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
HEAVE = 2  # index of the axis that carries the buoyancy bias
ROLL, PITCH = 3, 4  # the axes whose trials refine the COB height
FLAG_RATIO = 3.0  # a fit is flagged when its RMSE exceeds this many times the trials' noise ...
FLAG_FLOOR = 0.01  # ... and this fraction of their start speed (noise-free logs)
_UNITS = ("N s/m",) * 3 + ("N m s/rad",) * 3
_VEL_UNITS = ("m/s",) * 3 + ("rad/s",) * 3


@dataclass(frozen=True)
class CoastSegment:
    """The coasting part of one trial.

    ``t`` (n,) [s] time since the first coasting sample; ``nu`` (n, 6) body velocities
    (u, v, w [m/s], p, q, r [rad/s]); ``up`` (n, 3) the world's up direction in the body
    frame, R^T e_z (its z component ``cz`` is the z-z element of the world-from-body
    rotation, 1 when level); ``start_row`` the 1-based row of the first coasting sample in
    ``source``.
    """

    source: str
    trial: str
    start_row: int
    t: np.ndarray
    nu: np.ndarray
    up: np.ndarray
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

    @property
    def cz(self) -> np.ndarray:
        """(n,) the z-z element of the world-from-body rotation."""
        return self.up[:, 2]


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
    noise: float = float("nan")  # [m/s or rad/s] the excited velocity's sensor noise (third differences)


@dataclass(frozen=True)
class FitFlag:
    """An axis and direction fitted far worse than its noise: ``rmse`` and ``noise`` [m/s or
    rad/s] over its trials, ``ratio`` = rmse / noise, and the likely ``cause``."""

    axis: int
    direction: int
    rmse: float
    noise: float
    ratio: float
    cause: str

    @property
    def label(self) -> str:
        return f"{AXES[self.axis]}{'+' if self.direction > 0 else '-'} ({AXIS_NAMES[self.axis]})"

    def message(self) -> str:
        unit = _VEL_UNITS[self.axis]
        return (f"{self.label}: rmse {self.rmse:.3g} {unit} is {self.ratio:.0f}x the noise ({self.noise:.3g} {unit}); "
                f"likely cause: {self.cause}")


@dataclass
class CoastdownResult:
    """Fitted linear diagonal drag, body frame, in effect order (u, v, w, p, q, r).

    ``d_pos``/``d_neg`` (6,) [N s/m for u v w, N m s/rad for p q r] act while the velocity
    is positive/negative; ``*_se`` their standard errors (NaN where filled);
    ``filled_pos``/``filled_neg`` (6,) mark coefficients taken from ``fill``;
    ``buoyancy_bias`` [N] net buoyancy along world +z found on the heave axis (removed
    from the drag, not part of it; beyond the vehicle's own B - W when ``hydrostatics``)
    with ``buoyancy_bias_se``; ``m_eff`` (6,) [kg, kg m^2] the masses used; ``trials`` one
    :class:`TrialFit` per trial used; ``hydrostatics``/``coupling`` the terms the ODE had;
    ``net_buoyancy_vehicle`` [N] the USD's B - W; ``cob_vehicle`` (3,) [m] the USD's COB
    from the COM; ``cob_z`` {axis: (z_b [m], se)} the COB heights fitted on the roll (3)
    and pitch (4) trials; ``flags`` the :class:`FitFlag` of each axis and direction fitted
    far worse than its noise.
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
    hydrostatics: bool = False
    coupling: bool = False
    net_buoyancy_vehicle: float = 0.0
    cob_vehicle: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cob_z: dict[int, tuple[float, float]] = field(default_factory=dict)
    flags: list[FitFlag] = field(default_factory=list)

    def trial_rmse(self) -> dict[tuple[str, str], float]:
        """Per-trial RMSE [m/s or rad/s], keyed by (source, trial)."""
        return {(f.source, f.trial): f.rmse for f in self.trials}

    def flag(self, axis: int, direction: int) -> FitFlag | None:
        return next((f for f in self.flags if f.axis == axis and f.direction == direction), None)

    def cob_fitted(self) -> tuple[float, float] | None:
        """The COB height [m] above the COM that the roll and pitch trials give together
        (inverse-variance mean) and its standard error, or None without such trials."""
        est = [(z, se) for z, se in self.cob_z.values() if np.isfinite(z) and np.isfinite(se) and se > 0]
        if not est:
            return None
        w = np.array([1.0 / se ** 2 for _, se in est])
        z = float(np.sum(w * np.array([z for z, _ in est])) / w.sum())
        return z, float(1.0 / math.sqrt(w.sum()))

    @property
    def delta_B(self) -> float:
        """[N] the net buoyancy beyond the vehicle's own B - W (a ``net_buoyancy`` effect's delta_B)."""
        return self.buoyancy_bias if self.hydrostatics else self.buoyancy_bias - self.net_buoyancy_vehicle

    def table(self) -> str:
        """A plain-text table of the coefficients, their standard errors and fit quality."""
        head = f"{'axis':<6} {'dir':<3} {'trials':>6} {'d':>10} {'se':>9} {'se %':>6} {'rmse':>9} {'noise':>9}  unit"
        lines = [head, "-" * len(head)]
        for i in range(6):
            for sign, d, se, filled in ((+1, self.d_pos, self.d_pos_se, self.filled_pos),
                                        (-1, self.d_neg, self.d_neg_se, self.filled_neg)):
                fits = [f for f in self.trials if f.axis == i and f.direction == sign]
                rmse = math.sqrt(np.mean([f.rmse ** 2 for f in fits])) if fits else float("nan")
                noise = math.sqrt(np.nanmean([f.noise ** 2 for f in fits])) if fits else float("nan")
                rel = 100.0 * se[i] / d[i] if d[i] > 0 and np.isfinite(se[i]) else float("nan")
                note = "  (filled)" if filled[i] else ""
                flag = self.flag(i, sign)
                if flag is not None:
                    note += f"  FLAGGED: rmse {flag.ratio:.0f}x noise"
                lines.append(f"{AXES[i]:<6} {'+' if sign > 0 else '-':<3} {len(fits):>6} {d[i]:>10.4g} "
                             f"{se[i]:>9.3g} {rel:>6.2f} {rmse:>9.3g} {noise:>9.3g}  {_UNITS[i]}, rmse "
                             f"{_VEL_UNITS[i]}{note}")
        terms = [t for t, on in (("hydrostatics", self.hydrostatics), ("rigid-body coupling", self.coupling)) if on]
        lines.append(f"model: m_eff dnu/dt = -d nu{''.join(' + ' + t for t in terms)}"
                     + ("" if terms else " (the paper's 1-DOF model, no hydrostatics)"))
        beyond = ", beyond the vehicle's B - W" if self.hydrostatics else ""
        lines.append(f"buoyancy bias (net, world +z{beyond}): {self.buoyancy_bias:.4g} N +/- {self.buoyancy_bias_se:.3g} N")
        for axis, (z, se) in sorted(self.cob_z.items()):
            lines.append(f"COB height above the COM from {AXIS_NAMES[axis]} trials: {z:.4g} m +/- {se:.2g} m "
                         f"(vehicle: {self.cob_vehicle[2]:.4g} m)")
        for f in self.flags:
            lines.append("flagged " + f.message())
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
    # drag slows a coasting vehicle: the last fifth moves slower than the first. The largest |speed| of
    # each fifth, not its mean: a roll or pitch decay with a restoring moment oscillates about zero
    k = max(1, len(nu) // 5)
    first, last = np.abs(nu[:k, axis]).max(), np.abs(nu[-k:, axis]).max()
    # not checked: heave (it may rise towards the terminal speed of a net buoyancy), roll and pitch
    # (a restoring moment may speed a tilted vehicle up before the decay)
    if axis not in (HEAVE, ROLL, PITCH) and last >= first:
        raise InputError(f"{where}: row {row}: the speed in column '{AXES[axis]}' does not decay while coasting "
                         f"({first:.3g} at the start, {last:.3g} at the end); not a coast-down trial")
    up = quat_to_matrix(seg[["qx", "qy", "qz", "qw"]].to_numpy(dtype=np.float64))[:, 2, :]  # R^T e_z
    t = seg["t"].to_numpy(dtype=np.float64)
    return CoastSegment(source=source, trial=tid, start_row=row, t=t - t[0], nu=nu, up=up,
                        axis=axis, direction=1 if v0 > 0 else -1)


# --------------------------------------------------------------------------- ODE

def rk4_coast(t: np.ndarray, v0: np.ndarray, d_pos, d_neg, m: float, bias=0.0, cz: np.ndarray | None = None,
              max_step: float = 0.02, force: np.ndarray | None = None) -> np.ndarray:
    """Integrate ``m dv/dt = -d(v) v + bias * cz(t) + force(t)`` with classical RK4 on the sample times.

    ``t`` (S, N) [s] sample times of S trials (rows padded with NaN after their end),
    ``v0`` (S,) or (B, S) initial velocities [m/s or rad/s]; ``d_pos``/``d_neg``/``bias``
    [N s/m or N m s/rad; N or N m] scalars or (B, 1) arrays for B parameter sets;
    ``m`` [kg or kg m^2]; ``cz`` (S, N) (default 1) and ``force`` [N or N m] (S, N) or
    (B, S, N) (default 0) at the sample times, linear in time between samples. Each interval
    is split into equal steps of at most ``max_step`` [s]. Returns (B, S, N) predicted
    velocities (NaN where ``t`` is NaN).
    """
    t = np.atleast_2d(np.asarray(t, dtype=np.float64))
    S, N = t.shape
    d_pos = np.reshape(np.asarray(d_pos, dtype=np.float64), (-1, 1))
    d_neg = np.reshape(np.asarray(d_neg, dtype=np.float64), (-1, 1))
    bias = np.reshape(np.asarray(bias, dtype=np.float64), (-1, 1, 1))
    cz = np.ones((S, N)) if cz is None else np.asarray(cz, dtype=np.float64)
    F = bias * np.nan_to_num(cz, nan=1.0)[None]  # (B, S, N)
    if force is not None:
        F = F + np.nan_to_num(np.asarray(force, dtype=np.float64), nan=0.0)
    B = max(d_pos.shape[0], d_neg.shape[0], F.shape[0], np.shape(v0)[0] if np.ndim(v0) == 2 else 1)
    F = np.broadcast_to(F, (B, S, N))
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
        f0, df = F[:, :, k], (F[:, :, k + 1] - F[:, :, k]) / n_sub  # the force at the substep fractions
        for j in range(n_sub):
            fa, fm, fb = f0 + j * df, f0 + (j + 0.5) * df, f0 + (j + 1) * df
            k1 = f(v, fa)
            k2 = f(v + 0.5 * h * k1, fm)
            k3 = f(v + 0.5 * h * k2, fm)
            k4 = f(v + h * k3, fb)
            v = v + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[:, :, k + 1] = v
    out[:, np.isnan(t)] = np.nan
    return out


# --------------------------------------------------------------------------- forcing

@dataclass(frozen=True)
class _Terms:
    """The known terms of the ODE: the vehicle's hydrostatics and its mass matrix."""

    vehicle: object
    m_a: np.ndarray | None  # (6,) added mass for C_A, or None
    hydrostatics: bool
    coupling: bool

    @property
    def buoyancy(self) -> float:
        v = self.vehicle
        return float(v.water_density * v.gravity * v.volume)

    @property
    def weight(self) -> float:
        return float(self.vehicle.mass * self.vehicle.gravity)

    def forcing(self, seg: CoastSegment, fit_cob: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """(f (n,), g_z (n,) or None): the known forcing [N or N m] on the excited axis, and its
        derivative with respect to the COB height z_b when z_b is fitted (then f leaves z_b out)."""
        from .replay import coriolis_terms

        i = seg.axis
        f = np.zeros(len(seg.t))
        g_z = None
        if self.hydrostatics:
            B, up = self.buoyancy, seg.up
            r_b = np.array(self.vehicle.cob_from_com, dtype=np.float64)
            if fit_cob and i in (ROLL, PITCH):
                g_z = B * (-up[:, 1] if i == ROLL else up[:, 0])  # d(r_b x B up)_i / d z_b
                r_b[2] = 0.0
            wrench = np.concatenate([(B - self.weight) * up, np.cross(r_b, B * up)], axis=1)
            f += wrench[:, i]
        if self.coupling:
            f -= coriolis_terms(self.vehicle, seg.nu, None, self.m_a)[:, i]
        return f, g_z


# --------------------------------------------------------------------------- fit

def _pad(segs: list[CoastSegment], rows: list[np.ndarray | None] = ()) -> tuple[np.ndarray, ...]:
    """(t, v, valid, *rows) as (S, N) arrays padded past each trial's end (t, v NaN; rows 0)."""
    n = max(len(s.t) for s in segs)
    t = np.full((len(segs), n), np.nan)
    v = np.full((len(segs), n), np.nan)
    extra = [np.zeros((len(segs), n)) for _ in rows]
    for i, s in enumerate(segs):
        t[i, :len(s.t)], v[i, :len(s.t)] = s.t, s.v
        for e, r in zip(extra, rows):
            e[i, :len(s.t)] = r[i]
    return (t, v, ~np.isnan(t), *extra)


def _cumtrapz(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))]


def _initial_guess(segs: list[CoastSegment], m: float, names: list[tuple[str, int]], d_fixed: dict[int, float],
                   f: list[np.ndarray], g: dict[str, list[np.ndarray]]) -> np.ndarray:
    """Start values of the global parameters ``names``: the linear least-squares solution of the
    integrated ODE, m (v(t) - v(0)) - int f = -d_pos int v+ - d_neg int v- + sum_j x_j int g_j."""
    rows, rhs = [], []
    for k, s in enumerate(segs):
        pos, neg = np.clip(s.v, 0.0, None), np.clip(s.v, None, 0.0)
        y = m * (s.v - s.v[0]) - _cumtrapz(s.t, f[k])
        y += d_fixed.get(+1, 0.0) * _cumtrapz(s.t, pos) + d_fixed.get(-1, 0.0) * _cumtrapz(s.t, neg)
        cols = []
        for key, sign in names:
            if key == "d":
                cols.append(-_cumtrapz(s.t, pos if sign > 0 else neg))
            else:
                cols.append(_cumtrapz(s.t, g[key][k]))
        rows.append(np.stack(cols, axis=1))
        rhs.append(y)
    A, y = np.concatenate(rows), np.concatenate(rhs)
    x = np.linalg.lstsq(A, y, rcond=None)[0]
    rate = m * 1e-3  # a decay time of 1000 s: a floor for a start value at or below zero
    return np.array([max(v, rate) if k == "d" else v for v, (k, _) in zip(x, names)])


def _fit_axis(segs: list[CoastSegment], m: float, d_fixed: dict[int, float], fit_bias: bool, fit_v0: bool,
              max_step: float, f: list[np.ndarray], g_z: list[np.ndarray] | None, z0: float = 0.0):
    """Least squares on one axis. Returns ({+1: d, -1: d}, {+1: se, -1: se}, {"b": (b, se), "z": (z, se)},
    predictions).

    Parameters: d for each direction not in ``d_fixed``, then the bias (heave), then the COB
    height (``g_z`` given: roll or pitch), then, with ``fit_v0``, each trial's initial velocity
    (a nuisance parameter, started at the observed first coasting sample). ``f`` the known
    forcing of each trial, ``g_z`` its derivative with respect to the COB height.
    """
    from scipy.optimize import least_squares

    g = {}
    if fit_bias:
        g["b"] = [s.cz for s in segs]
    if g_z is not None:
        g["z"] = g_z
    dirs = [s for s in (+1, -1) if s not in d_fixed]
    names = [("d", s) for s in dirs] + [(k, 0) for k in g]
    padded = _pad(segs, [f] + list(g.values()))
    t, vobs, valid, F0 = padded[:4]
    G_rows = dict(zip(g, padded[4:]))
    S = len(segs)
    G = len(names)  # global parameters
    x_init = _initial_guess(segs, m, names, d_fixed, f, g)
    d_init = float(np.mean([x for x, (k, _) in zip(x_init, names) if k == "d"] or [m]))
    vmax = float(np.nanmax(np.abs(vobs)))
    x0 = np.r_[x_init, vobs[:, 0] if fit_v0 else []]
    lo = np.r_[[0.0 if k == "d" else -np.inf for k, _ in names], np.full(S if fit_v0 else 0, -np.inf)]
    typical = {"d": max(d_init, 1e-6), "b": max(0.05 * d_init * vmax, 1e-6), "z": 0.01}
    scale = np.r_[[max(abs(x), typical[k]) if k == "d" else typical[k] for x, (k, _) in zip(x_init, names)],
                  np.full(S if fit_v0 else 0, max(0.01 * vmax, 1e-6))]

    def predict(X):  # X (B, G [+ S]) -> (B, S, N)
        X = np.atleast_2d(X)
        col = {key: X[:, j:j + 1] for j, key in enumerate(names)}
        ones = np.ones((X.shape[0], 1))
        dp = col.get(("d", +1), ones * d_fixed.get(+1, 0.0))
        dn = col.get(("d", -1), ones * d_fixed.get(-1, 0.0))
        force = F0[None] + sum(col[(k, 0)][:, :, None] * G_rows[k][None] for k in g)
        v0 = X[:, G:] if fit_v0 else vobs[:, 0]
        return rk4_coast(t, v0, dp, dn, m, force=force, max_step=max_step)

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

    if g_z is not None and not abs(x0[names.index(("z", 0))]) < 1.0:  # no sensible start from the integral form
        x0[names.index(("z", 0))] = z0
    sol = least_squares(residuals, x0, jac=jac, bounds=(lo, np.full_like(lo, np.inf)), x_scale=scale,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10)
    J = jac(sol.x)
    dof = max(int(valid.sum()) - len(sol.x), 1)
    s2 = 2.0 * sol.cost / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    d = dict(d_fixed)
    d_se = {s: float("nan") for s in d_fixed}
    extra = {}
    for j, (k, s) in enumerate(names):
        if k == "d":
            d[s], d_se[s] = float(sol.x[j]), float(se[j])
        else:
            extra[k] = (float(sol.x[j]), float(se[j]))
    pred = predict(sol.x)[0]
    return d, d_se, extra, [pred[i, valid[i]] for i in range(S)]


# --------------------------------------------------------------------------- fit quality

def _trial_rate(s: CoastSegment, m: float, f: np.ndarray) -> float:
    """One trial's own linear drag coefficient: least squares of its integrated ODE
    m (v(t) - v(0)) - int f = -d int v."""
    x = _cumtrapz(s.t, s.v)
    y = m * (s.v - s.v[0]) - _cumtrapz(s.t, f)
    return float(-(x @ y) / max(x @ x, 1e-300))


def _likely_cause(axis: int, segs: list[CoastSegment], preds: list[np.ndarray], noise: float, m: float,
                  forcing: list[np.ndarray], hydrostatics: bool) -> str:
    """The most likely reason why an axis is fitted far worse than its noise (see the module docstring)."""
    rot = axis in (ROLL, PITCH)
    for s, p in zip(segs, preds):
        sign = np.sign(s.v0)
        rebound_obs, rebound_pred = max(0.0, float(np.max(-sign * s.v))), max(0.0, float(np.max(-sign * p)))
        if abs(rebound_obs - rebound_pred) > max(5.0 * noise, 0.02 * abs(s.v0)):  # swings back past zero
            if rot and not hydrostatics:
                return ("the decay oscillates (the rate swings back past zero): a restoring moment (COB above the "
                        "COM) that this fit leaves out; fit with the vehicle's hydrostatics (hydrostatics=True, the "
                        "default: drop --no-hydrostatics)")
            if rot:
                return ("the decay oscillates otherwise than the vehicle's restoring moment says: check the volume "
                        "and the COB in the vehicle's USD (or let the fit refine the COB height)")
            return ("the velocity swings back past zero otherwise than the model says: a force pulling the vehicle "
                    "back (a tether?) that the model lacks")
    if len(segs) >= 3:
        by_speed = sorted(zip(segs, forcing), key=lambda sf: abs(sf[0].v0))
        third = max(1, len(by_speed) // 3)
        slow = float(np.median([_trial_rate(s, m, f) for s, f in by_speed[:third]]))
        fast = float(np.median([_trial_rate(s, m, f) for s, f in by_speed[-third:]]))
        if slow > 0 and fast > 0 and max(fast / slow, slow / fast) > 1.3:
            return (f"the drag depends on the speed (the slowest trials decay as d = {slow:.3g}, the fastest as "
                    f"d = {fast:.3g}): not linear in it ({'quadratic drag?' if fast > slow else 'a stiction?'}); "
                    "fit quadratic_drag with corl-warp fit, or keep to the speeds where a linear model holds")
    tails = [p[-max(3, len(p) // 4):] - s.v[-max(3, len(p) // 4):] for s, p in zip(segs, preds)]
    offset = float(np.mean([np.mean(r) for r in tails]))
    if abs(offset) > 3.0 * noise:
        return ("the vehicle does not come to rest where the model says: a current, or a net buoyancy beyond the "
                "model's" + ("" if axis == HEAVE else " (a force along this axis at rest)"))
    return ("an effect outside the linear diagonal model (coupled drag, a thruster still running) or a log problem "
            "(filtered states, a clock offset)")


def _flags(fits: list[TrialFit], segs: list[CoastSegment], preds: list[np.ndarray], forcing: list[np.ndarray],
           m_eff: np.ndarray, hydrostatics: bool) -> list[FitFlag]:
    out = []
    for i in range(6):
        for sign in (+1, -1):
            idx = [k for k, f in enumerate(fits) if f.axis == i and f.direction == sign]
            if not idx:
                continue
            rmse = math.sqrt(np.mean([fits[k].rmse ** 2 for k in idx]))
            noise = math.sqrt(np.nanmean([fits[k].noise ** 2 for k in idx]))
            speed = float(np.mean([abs(fits[k].v0) for k in idx]))
            if rmse > FLAG_RATIO * noise and rmse > FLAG_FLOOR * speed:
                cause = _likely_cause(i, [segs[k] for k in idx], [preds[k] for k in idx], noise, float(m_eff[i]),
                                      [forcing[k] for k in idx], hydrostatics)
                out.append(FitFlag(axis=i, direction=sign, rmse=rmse, noise=noise, ratio=rmse / noise, cause=cause))
    return out


def _as_vehicle(vehicle):
    from ..assets import resolve_asset
    from ..vehicle import Vehicle, load_vehicle

    if vehicle is None or isinstance(vehicle, Vehicle):
        return vehicle
    return load_vehicle(resolve_asset(vehicle))


def fit_coastdown(logs: Iterable[str | os.PathLike | pd.DataFrame], vehicle="assets/usd/reference_auv.usda", *,
                  added_mass: Sequence[float] | None = None, dead_band: float | Sequence[float] | None = None,
                  fill: float | None = None, fit_bias: bool = True, fit_v0: bool = True,
                  hydrostatics: bool = True, coupling: bool = True, fit_cob: bool = True,
                  max_gap: float = DEFAULT_MAX_GAP, min_samples: int = 10,
                  min_speed: float = 0.02, max_step: float = 0.02) -> CoastdownResult:
    """Fit the linear diagonal drag model to coast-down logs (see the module docstring).

    ``logs``: paths of trajectory logs (docs/spec/data-formats.md) or DataFrames, any
    number of trials each; ``vehicle``: USD path (or a loaded
    :class:`~corl_warp.vehicle.Vehicle`) giving the mass [kg], the inertia [kg m^2], the
    hydrostatics (volume, COB, water, gravity) and the dead bands; ``added_mass`` (6,)
    [kg, kg m^2] added to the diagonal (and to C_A); ``dead_band`` overrides the vehicle's;
    ``fill`` [N s/m or N m s/rad] the coefficient used for an axis/direction without trials
    (default: that is an error); ``fit_bias`` estimates the heave buoyancy bias (else it is
    held at 0); ``fit_v0`` also estimates each trial's initial velocity instead of taking the
    (noisy) first coasting sample as exact, which removes that sample's noise from the
    coefficients and makes their standard errors account for it; ``hydrostatics``,
    ``coupling`` and ``fit_cob`` the terms of the module docstring (all off: the paper's
    literal 1-DOF model); ``max_gap`` [s] the log reader's gap limit; ``max_step`` [s] the
    largest RK4 step.
    """
    from ..io.logs import command_columns, read_log, split_trials, validate_log
    from .stats import white_noise_std

    veh = _as_vehicle(vehicle)
    if veh is None:
        raise InputError("fit_coastdown needs a vehicle (mass and inertia)")
    m_eff = np.r_[np.full(3, veh.mass), np.diag(veh.inertia)].astype(np.float64)
    am = None
    if added_mass is not None:
        am = np.asarray(added_mass, dtype=np.float64).reshape(-1)
        if am.shape != (6,) or not np.all(np.isfinite(am)) or np.any(m_eff + am <= 0):
            raise InputError(f"added_mass must be 6 finite numbers [kg x3, kg m^2 x3] leaving positive masses, "
                             f"got {list(am)}")
        m_eff = m_eff + am
    if fill is not None and not (np.isfinite(fill) and fill >= 0):
        raise InputError(f"fill must be a non-negative drag coefficient, got {fill}")
    terms = _Terms(veh, am, bool(hydrostatics), bool(coupling))
    fit_cob = bool(fit_cob and hydrostatics)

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
    cob_z: dict[int, tuple[float, float]] = {}
    fits: list[TrialFit] = []
    used: list[CoastSegment] = []
    all_preds: list[np.ndarray] = []
    all_forcing: list[np.ndarray] = []
    missing = [f"{AXES[i]}{'+' if s > 0 else '-'} ({AXIS_NAMES[i]})" for i in range(6) for s in (+1, -1)
               if not any(g.axis == i and g.direction == s for g in segs)]
    if missing and fill is None:
        raise InputError(f"no coast-down trials for {', '.join(missing)}; record them or give a fill value")
    z_vehicle = float(veh.cob_from_com[2])
    for i in range(6):
        axis_segs = [g for g in segs if g.axis == i]
        fixed = {s: float(fill) for s in (+1, -1) if not any(g.direction == s for g in axis_segs)}
        for s in fixed:
            d[s][i], filled[s][i] = fixed[s], True
        if not axis_segs:
            continue
        forcing = [terms.forcing(g, fit_cob) for g in axis_segs]
        g_z = [fz for _, fz in forcing] if fit_cob and i in (ROLL, PITCH) else None
        di, dse, extra, preds = _fit_axis(axis_segs, float(m_eff[i]), fixed, fit_bias and i == HEAVE, fit_v0,
                                          max_step, [f for f, _ in forcing], g_z, z_vehicle)
        for s in (+1, -1):
            d[s][i], se[s][i] = di[s], dse[s]
        if "b" in extra:
            bias, bias_se = extra["b"]
        if "z" in extra:
            cob_z[i] = extra["z"]
        for g, p in zip(axis_segs, preds):
            fits.append(TrialFit(source=g.source, trial=g.trial, start_row=g.start_row, axis=i,
                                 direction=g.direction, v0=g.v0, duration=float(g.t[-1]), samples=len(g.t),
                                 rmse=float(np.sqrt(np.mean((p - g.v) ** 2))), noise=white_noise_std(g.v)))
        used += axis_segs
        all_preds += preds
        all_forcing += [f + (bias * g.cz if i == HEAVE else 0.0) + (cob_z[i][0] * fz if i in cob_z else 0.0)
                        for (f, fz), g in zip(forcing, axis_segs)]
    return CoastdownResult(d_pos=d[+1], d_neg=d[-1], d_pos_se=se[+1], d_neg_se=se[-1], filled_pos=filled[+1],
                           filled_neg=filled[-1], buoyancy_bias=bias, buoyancy_bias_se=bias_se, m_eff=m_eff,
                           vehicle=veh.path, trials=fits, hydrostatics=terms.hydrostatics, coupling=terms.coupling,
                           net_buoyancy_vehicle=terms.buoyancy - terms.weight,
                           cob_vehicle=np.array(veh.cob_from_com, dtype=np.float64), cob_z=cob_z,
                           flags=_flags(fits, used, all_preds, all_forcing, m_eff, terms.hydrostatics))


# --------------------------------------------------------------------------- model file

def _vehicle_ref(vehicle: Path, out: Path) -> str:
    """How the model file names the vehicle: package-relative for the package's assets, else
    relative to the model file's folder (resolve_asset looks there first)."""
    from ..assets import asset_name

    vehicle = Path(vehicle).resolve()
    return asset_name(vehicle) or Path(os.path.relpath(vehicle, out.resolve().parent)).as_posix()


def _num(x: float) -> str:
    return repr(float(f"{float(x):.7g}"))


COB_TOL = 1e-3  # [m] a fitted COB height further than this (and 3 standard errors) from the USD's is written


def fitted_cob(result: CoastdownResult) -> np.ndarray | None:
    """(3,) [m] the COB from the COM to write in the model: the USD's, with the height the roll and
    pitch trials give where it differs from the USD's by more than :data:`COB_TOL` and 3 standard
    errors; None when the USD's stands."""
    z = result.cob_fitted()
    if z is None or abs(z[0] - result.cob_vehicle[2]) <= max(COB_TOL, 3.0 * z[1]):
        return None
    return np.r_[result.cob_vehicle[:2], z[0]]


def model_toml(result: CoastdownResult, vehicle: str, *, net_buoyancy: bool = False) -> str:
    """The model file text (docs/spec/effects.md): vehicle, buoyancy, linear_drag.

    With ``net_buoyancy`` the fitted bias is kept as a ``net_buoyancy`` effect; by default
    it is only recorded in a comment (the paper removes it). Where the roll and pitch trials
    put the COB elsewhere than the USD (:func:`fitted_cob`), the buoyancy effect gets that
    ``cob``. Flagged fits are recorded in comments with their likely cause.
    """
    def arr(a):
        return "[" + ", ".join(_num(x) for x in a) + "]"

    se_p = ", ".join("filled" if f else f"{s:.3g}" for s, f in zip(result.d_pos_se, result.filled_pos))
    se_n = ", ".join("filled" if f else f"{s:.3g}" for s, f in zip(result.d_neg_se, result.filled_neg))
    ode = ("with the vehicle's hydrostatics" if result.hydrostatics else "without hydrostatics (1-DOF per axis)") + \
        (" and rigid-body coupling" if result.coupling else "")
    beyond = ", beyond the vehicle's B - W" if result.hydrostatics else ""
    lines = [
        "# Linear diagonal drag identified from coast-down trials (corl-warp sysid coastdown).",
        f"# {len(result.trials)} trials, fitted {ode}; m_eff = {arr(result.m_eff)} [kg x3, kg m^2 x3].",
        f"# standard errors d_pos: [{se_p}]",
        f"# standard errors d_neg: [{se_n}]",
        f"# buoyancy bias (net, world +z{beyond}) = {result.buoyancy_bias:.6g} N +/- {result.buoyancy_bias_se:.3g} N"
        + ("" if net_buoyancy else " (removed, not modelled)"),
    ]
    for axis, (z, se) in sorted(result.cob_z.items()):
        lines.append(f"# COB height above the COM from {AXIS_NAMES[axis]} trials: {z:.5g} m +/- {se:.2g} m "
                     f"(vehicle: {result.cob_vehicle[2]:.5g} m)")
    for f in result.flags:
        lines.append("# FLAGGED " + f.message())
    cob = fitted_cob(result)
    lines += [f'vehicle = "{vehicle}"', "", "[[effect]]", 'name = "buoyancy"']
    if cob is not None:
        lines += ["# the COB the roll and pitch trials give [m], body frame from the COM", f"cob = {arr(cob)}"]
    lines += [
        "",
        "[[effect]]",
        'name = "linear_drag"',
        "# [N s/m] for u v w, [N m s/rad] for p q r; d_pos while the velocity is positive",
        f"d_pos = {arr(result.d_pos)}",
        f"d_neg = {arr(result.d_neg)}",
    ]
    if net_buoyancy:
        lines += ["", "[[effect]]", 'name = "net_buoyancy"', f"delta_B = {_num(result.delta_B)}"]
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
