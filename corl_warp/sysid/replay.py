"""Replay trajectory logs through a model: multiple-shooting predictions and the residual wrench.

Predictions (multiple shooting)
-------------------------------
Each trial of each log is cut into consecutive windows of ``horizon`` seconds (one row:
``horizon=0``; the whole trial: ``horizon=None``). A window starts from the *measured*
state at its first row and is simulated open loop under the logged commands to its last
row; the next window starts at that row. Every row but a trial's first is predicted exactly
once. All windows of all logs run as parallel worlds of ONE
:class:`~corl_warp.simulator.Simulator` (and ``n_sets`` parameter sets side by side, for
finite-difference Jacobians in :mod:`corl_warp.sysid.fit`).

Time grid (the documented choice): the simulator steps on a grid of ``dt`` from each
window's first row. By default ``dt`` is the log step when every trial is uniformly sampled
at one common step; the grid then coincides with the log rows and nothing is interpolated.
Otherwise (irregular or mixed rates) ``dt`` defaults to :data:`IRREGULAR_DT`; commands are
resampled onto the grid by zero-order hold (the command of the last row at or before each
grid time, as the log format says: held until the next row), and predicted velocities are
interpolated linearly back to the log times. ``substeps`` defaults to the Simulator's 2, or
more where needed to keep the physics substep at or below 0.01 s.
With a ``thruster_lag`` the thrust state at a window's start is the lag filter run exactly
(in closed form, zero-order hold) over the trial's commands from zero at its first row.

Residual wrench
---------------
Against the model's full equations of motion (docs/spec/effects.md), body frame, at the COM:

    tau_res = (M_RB + M_A) nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r - tau_model(x, nu, cmd)

``tau_model`` is the sum of the model's hydrostatic and hydrodynamic effects, the thrust and
the weight, evaluated at the *measured* states through the Simulator
(``sim.set_states(measured)``, ``sim.wrench(roles=("hydrostatic", "hydrodynamic"),
thrusters=True)`` rotated to the body frame, plus ``R^T (0, 0, -m g)``). ``nu_dot`` is the
derivative of a Savitzky-Golay filter of the measured velocities
(``scipy.signal.savgol_filter(nu, sg_window, sg_order, deriv=1, delta=step)``, ``mode="interp"``,
window in samples, odd); irregular trials are first interpolated linearly onto a uniform
grid at their median step, filtered there, and the derivative is interpolated back.
A perfect model leaves only noise (and the filter's bias) in ``tau_res`` [N, N m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError, SimulationDiverged
from ..io.logs import DEFAULT_MAX_GAP
from ..rotations import quat_to_matrix
from ..thrust import thrust_curve

__all__ = [
    "AXES",
    "WRENCH_AXES",
    "SG_WINDOW",
    "SG_ORDER",
    "IRREGULAR_DT",
    "Trial",
    "ReplayResult",
    "WindowRunner",
    "load_trials",
    "make_windows",
    "parse_horizon",
    "default_grid",
    "lag_thrust_states",
    "coriolis_terms",
    "mass_matrix",
    "model_wrench_at",
    "savgol_derivative",
    "replay",
    "clone_model",
]

AXES = ("u", "v", "w", "p", "q", "r")  # body velocities [m/s, rad/s]
WRENCH_AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")  # body wrench [N, N m], about the COM
SG_WINDOW = 15  # [samples] Savitzky-Golay window (0.3 s at 50 Hz)
SG_ORDER = 3  # Savitzky-Golay polynomial order
IRREGULAR_DT = 0.01  # [s] simulator step for irregularly sampled logs
MAX_SUBSTEP = 0.01  # [s]
_STATE = ("x", "y", "z", "qx", "qy", "qz", "qw", *AXES)


# --------------------------------------------------------------------------- logs

@dataclass
class Trial:
    """One trial of a validated log: ``t`` (n,) [s], ``states`` (n, 13) (x y z, qx qy qz qw,
    u v w p q r), ``cmd`` (n, T) commands held from their row to the next, ``rows`` (n,)
    the 1-based data rows in ``source``."""

    source: str
    trial: str
    t: np.ndarray
    states: np.ndarray
    cmd: np.ndarray
    rows: np.ndarray

    @property
    def nu(self) -> np.ndarray:
        return self.states[:, 7:13]

    @property
    def quat(self) -> np.ndarray:
        return self.states[:, 3:7]

    def uniform_step(self, rtol: float = 1e-6) -> float | None:
        """The sample step [s] if the trial is uniformly sampled, else None."""
        h = np.diff(self.t)
        med = float(np.median(h))
        return med if np.all(np.abs(h - med) <= rtol * med + 1e-12) else None


def load_trials(logs: Iterable, num_thrusters: int | None = None, max_gap: float = DEFAULT_MAX_GAP,
                vehicle_name: str = "the vehicle") -> list[Trial]:
    """Read (or validate, for DataFrames) every log with :mod:`corl_warp.io.logs`; split trials.

    Raises :class:`InputError` naming the file for a wrong number of command columns, and
    the trial for one with fewer than 2 rows.
    """
    from ..io.logs import command_columns, read_log, split_trials, validate_log

    from ..io.validate import distinct_files

    out: list[Trial] = []
    logs = list(logs)
    if not logs:
        raise InputError("no logs given")
    distinct_files(logs, "log")  # the same data twice would count as twice the trials
    for k, log in enumerate(logs):
        if isinstance(log, pd.DataFrame):
            source = str(log.attrs.get("source", f"<DataFrame {k}>"))
            df = validate_log(log, source=source, max_gap=max_gap)
        else:
            source = str(log)
            df = read_log(log, max_gap=max_gap)
        cmds = command_columns(df)
        if num_thrusters is not None and len(cmds) != num_thrusters:
            raise InputError(f"{source}: the log has {len(cmds)} command columns (cmd0..cmd{len(cmds) - 1}) but "
                             f"{vehicle_name} has {num_thrusters} thrusters")
        for tr in split_trials(df):
            tid = str(tr["trial"].iloc[0])
            if len(tr) < 2:
                raise InputError(f"{source}: trial '{tid}' (row {int(tr.index[0]) + 1}) has only one row; "
                                 f"nothing to predict")
            out.append(Trial(source, tid, tr["t"].to_numpy(np.float64), tr[list(_STATE)].to_numpy(np.float64),
                             tr[cmds].to_numpy(np.float64), tr.index.to_numpy() + 1))
    return out


def parse_horizon(text) -> float | None:
    """``"step"`` -> 0 (one row), ``"trial"``/``"all"``/``"inf"`` -> None (whole trial), else seconds >= 0."""
    if text is None:
        return None
    if isinstance(text, str):
        key = text.strip().lower()
        if key in ("step", "one-step", "1step"):
            return 0.0
        if key in ("trial", "all", "inf", "whole", "none"):
            return None
        try:
            text = float(key)
        except ValueError:
            raise InputError(f"horizon must be seconds, 'step' or 'trial', got '{text}'") from None
    h = float(text)
    if math.isinf(h):
        return None
    if not (h >= 0):
        raise InputError(f"horizon must be >= 0 seconds, got {text}")
    return h


def make_windows(trials: Sequence[Trial], horizon: float | None) -> np.ndarray:
    """(Nw, 3) int windows (trial index, first row, last row), indices into each trial.

    A window covers the rows up to ``horizon`` [s] after its first (at least one); the next
    starts at its last row. ``None``: one window per trial.
    """
    out = []
    for i, tr in enumerate(trials):
        n = len(tr.t)
        if horizon is None:
            out.append((i, 0, n - 1))
            continue
        s = 0
        while s < n - 1:
            e = int(np.searchsorted(tr.t, tr.t[s] + horizon * (1 + 1e-9) + 1e-9, side="right")) - 1
            e = min(max(e, s + 1), n - 1)
            out.append((i, s, e))
            s = e
    return np.array(out, dtype=np.int64).reshape(-1, 3)


def default_grid(trials: Sequence[Trial], dt: float | None = None, substeps: int | None = None
                 ) -> tuple[float, int]:
    """(dt, substeps): the common log step when all trials are uniform at one step, else
    :data:`IRREGULAR_DT`; substeps: at least 2, and the physics step <= 0.01 s (see the module docstring)."""
    if dt is None:
        steps = [tr.uniform_step() for tr in trials]
        if steps and all(s is not None for s in steps) and max(steps) - min(steps) <= 1e-6 * min(steps):
            dt = round(float(np.median(steps)), 9)
        else:
            dt = IRREGULAR_DT
    if not (dt > 0):
        raise InputError(f"dt must be > 0, got {dt}")
    if substeps is None:
        substeps = max(2, int(math.ceil(dt / MAX_SUBSTEP - 1e-9)))
    return float(dt), int(substeps)


# --------------------------------------------------------------------------- numpy physics

def lag_thrust_states(t: np.ndarray, cmd: np.ndarray, vehicle, tau_lag: float, k_rev: float = 1.0,
                      gain=None) -> np.ndarray:
    """(n, T) thrust state [N] at each row time of a trial: T' = (T_cmd - T) / tau_lag with the
    row commands held (zero-order hold), integrated exactly from T = 0 at the first row
    (:func:`corl_warp.sysid.lag.lag_states` of the thrust curve)."""
    from .lag import lag_states

    return lag_states(t, thrust_curve(vehicle, cmd, k_rev, gain), tau_lag)


def mass_matrix(vehicle, m_a=None) -> np.ndarray:
    """(6, 6) M_RB + diag(m_a) [kg, kg m^2] about the COM."""
    M = np.zeros((6, 6))
    M[:3, :3] = vehicle.mass * np.eye(3)
    M[3:, 3:] = vehicle.inertia
    if m_a is not None:
        M += np.diag(np.asarray(m_a, dtype=np.float64).reshape(6))
    return M


def coriolis_terms(vehicle, nu: np.ndarray, R: np.ndarray, m_a=None, v_c=None) -> np.ndarray:
    """(n, 6) C_RB(nu) nu + C_A(nu_r) nu_r [N, N m], body frame (docs/spec/effects.md)."""
    v, w = nu[:, :3], nu[:, 3:]
    out = np.concatenate([vehicle.mass * np.cross(w, v), np.cross(w, w @ vehicle.inertia.T)], axis=1)
    if m_a is not None and np.any(np.asarray(m_a) != 0):
        m_a = np.asarray(m_a, dtype=np.float64).reshape(6)
        vr = v if v_c is None else v - np.einsum("nji,j->ni", R, np.asarray(v_c, dtype=np.float64).reshape(3))
        av, aw = m_a[:3] * vr, m_a[3:] * w
        out[:, :3] += np.cross(w, av)
        out[:, 3:] += np.cross(vr, av) + np.cross(w, aw)
    return out


def savgol_derivative(t: np.ndarray, y: np.ndarray, window: int = SG_WINDOW, order: int = SG_ORDER) -> np.ndarray:
    """d y / d t (n, ...) by a Savitzky-Golay filter (see the module docstring); NaN when the
    trial has no more than ``order`` + 1 samples."""
    from scipy.signal import savgol_filter

    if window < 3 or window % 2 == 0 or order < 1 or order >= window:
        raise InputError(f"Savitzky-Golay window must be odd >= 3 and order in [1, window), got "
                         f"window={window}, order={order}")
    n = len(t)
    win = min(window, n if n % 2 == 1 else n - 1)
    if win <= order:
        return np.full_like(y, np.nan, dtype=np.float64)
    h = np.diff(t)
    med = float(np.median(h))
    if np.all(np.abs(h - med) <= 1e-6 * med + 1e-12):
        return savgol_filter(y, win, order, deriv=1, delta=med, axis=0, mode="interp")
    grid = np.arange(t[0], t[-1] + 0.5 * med, med)
    yg = np.stack([np.interp(grid, t, y[:, j]) for j in range(y.shape[1])], axis=1)
    win = min(win, len(grid) if len(grid) % 2 == 1 else len(grid) - 1)
    dg = savgol_filter(yg, win, order, deriv=1, delta=med, axis=0, mode="interp")
    return np.stack([np.interp(t, grid, dg[:, j]) for j in range(y.shape[1])], axis=1)


# --------------------------------------------------------------------------- simulator side

def clone_model(model):
    """A copy of ``model`` with fresh (unbound) effects, so per-world parameter changes do not leak."""
    from ..effects import make_effect
    from ..model import HydroModel

    effects = [make_effect(e.name, e.vehicle, {k: np.array(v) if not isinstance(v, str) else v
                                               for k, v in e.values.items()}, where=e.where)
               for e in model.effects]
    return HydroModel(model.vehicle, effects, model.path, model.description)


def _body(R: np.ndarray, wrench_world: np.ndarray) -> np.ndarray:
    f = np.einsum("nji,nj->ni", R, wrench_world[:, :3])
    t = np.einsum("nji,nj->ni", R, wrench_world[:, 3:])
    return np.concatenate([f, t], axis=1)


def model_wrench_at(sim, states: np.ndarray, commands: np.ndarray | None = None,
                    thrust_state: np.ndarray | None = None, weight: bool = True,
                    roles=("hydrostatic", "hydrodynamic")) -> np.ndarray:
    """(n, 6) body-frame model wrench [N, N m] at measured states (n, 13), through ``sim``.

    The effects of ``roles`` (``sim.wrench``), the thrust for ``commands`` (n, T)
    when given (from the lag state ``thrust_state`` (n, T) when given; the Simulator applies
    the thrust after one lag substep, and so does this), and the weight ``R^T (0, 0, -m g)``.
    Rows are evaluated in chunks of ``sim.num_worlds``.
    """
    from ..simulator import identity_states

    n, W = len(states), sim.num_worlds
    R = quat_to_matrix(states[:, 3:7])
    out = np.empty((n, 6))
    T = sim.vehicle.num_thrusters
    for a in range(0, n, W):
        b = min(a + W, n)
        chunk = identity_states(W)
        chunk[: b - a] = states[a:b]
        sim.set_states(chunk)
        if commands is not None:
            c = np.zeros((W, T), dtype=np.float32)
            c[: b - a] = commands[a:b]
            sim.set_commands(c)
            if thrust_state is not None:
                th = np.zeros((W, T), dtype=np.float32)
                th[: b - a] = thrust_state[a:b]
                sim.control.thrust.assign(th)
        w = sim.wrench(roles=roles, thrusters=commands is not None)
        out[a:b] = _body(R[a:b], w[: b - a].astype(np.float64))
    if weight:
        out[:, :3] += -sim.vehicle.mass * sim.gravity * R[:, 2, :]  # R^T e_z is the 3rd row of R
    return out


class WindowRunner:
    """Run the multiple-shooting windows of ``trials`` as parallel worlds of one Simulator.

    ``n_sets`` parameter sets run side by side (world ``b * Nw + w`` is window ``w`` under set
    ``b``); ``min_worlds`` pads the world count (e.g. for wrench evaluation in chunks).
    """

    def __init__(self, model, trials: Sequence[Trial], windows: np.ndarray, dt: float, substeps: int,
                 n_sets: int = 1, device=None, min_worlds: int = 0):
        from ..rollout import zoh_commands
        from ..simulator import Simulator

        self.model = clone_model(model)
        self.trials = list(trials)
        self.windows = windows
        self.dt, self.substeps = float(dt), int(substeps)
        self.n_sets = int(n_sets)
        self.offsets = np.cumsum([0] + [len(tr.t) for tr in trials])  # global row index of each trial's row 0
        Nw = self.num_windows = len(windows)
        if Nw == 0:
            raise InputError("no windows to replay")
        T = model.vehicle.num_thrusters
        # grid per window and the predicted rows
        rel_end = np.array([trials[i].t[e] - trials[i].t[s] for i, s, e in windows])
        self.steps = np.maximum(1, np.ceil(rel_end / self.dt - 1e-6).astype(np.int64))
        K = self.K = int(self.steps.max())
        self.commands = np.zeros((K, Nw, T))
        self.x0 = np.zeros((Nw, 13))
        rows, wins, j0s, alphas = [], [], [], []
        for w, (i, s, e) in enumerate(windows):
            tr = trials[i]
            self.x0[w] = tr.states[s]
            grid = tr.t[s] + self.dt * np.arange(K)
            self.commands[:, w] = zoh_commands(tr.t, tr.cmd, grid)
            tau = (tr.t[s + 1:e + 1] - tr.t[s]) / self.dt
            j0 = np.minimum(np.floor(tau + 1e-6).astype(np.int64), self.steps[w] - 1)
            rows.append(self.offsets[i] + np.arange(s + 1, e + 1))
            wins.append(np.full(e - s, w))
            j0s.append(j0)
            alphas.append(np.clip(tau - j0, 0.0, 1.0))
        self.pred_rows = np.concatenate(rows)
        self.pred_window = np.concatenate(wins)
        self._j0 = np.concatenate(j0s)
        self._alpha = np.concatenate(alphas)[:, None]
        self.num_rows = int(self.offsets[-1])
        self.num_worlds = max(self.n_sets * Nw, int(min_worlds), 1)
        self.sim = Simulator(self.model, num_worlds=self.num_worlds, device=device, dt=self.dt,
                             substeps=self.substeps, check_every=0)

    # -- parameters --------------------------------------------------------------------------
    def set_params(self, sets: Sequence[dict]) -> None:
        """Per-set parameter values: ``sets[b][(effect, param)] = value`` (the parameter's shape).

        Worlds of set b get its values; padding worlds get set 0's."""
        if len(sets) != self.n_sets:
            raise InputError(f"expected {self.n_sets} parameter sets, got {len(sets)}")
        from .regressors import value_key

        keys = sorted({k for s in sets for k in s})
        Nw = self.num_windows
        for eff, par in keys:
            e = self.sim_effect(eff)
            base = np.asarray(e.values[value_key(eff, par)])[0]
            vals = [np.asarray(s.get((eff, par), base), dtype=np.float64) for s in sets]
            arr = np.repeat(np.stack(vals), Nw, axis=0)
            if self.num_worlds > len(arr):
                arr = np.concatenate([arr, np.repeat(arr[:1], self.num_worlds - len(arr), axis=0)])
            e.set(par, arr)
        self.sim.invalidate_graph()  # rebound effect arrays: a captured CUDA graph would still read the old ones
        self._sets = [dict(s) for s in sets]

    def sim_effect(self, name: str):
        for e in self.sim.effects:
            if e.name == name:
                return e
        raise InputError(f"the model has no effect '{name}'")

    def _thrust0(self) -> np.ndarray | None:
        """(W, T) thrust state at every world's window start, or None without a lag."""
        from .regressors import param_array, thruster_gains

        sets = getattr(self, "_sets", [{}] * self.n_sets)
        lags = [float(np.reshape(s.get(("thruster_lag", "tau_lag"),
                                        param_array(self.model, "thruster_lag", "tau_lag")), -1)[0])
                for s in sets]
        if max(lags) <= 0:
            return None
        cache: dict[tuple, dict[int, np.ndarray]] = {}
        out = np.zeros((self.num_worlds, self.model.vehicle.num_thrusters))
        for b, s in enumerate(sets):
            k_rev = float(np.reshape(s.get(("thruster_asymmetry", "k_rev"),
                                           param_array(self.model, "thruster_asymmetry", "k_rev")), -1)[0])
            gain = s.get(("thruster_gain", "gain"), thruster_gains(self.model))
            gain = None if gain is None else np.asarray(gain, dtype=np.float64).reshape(-1)
            key = (lags[b], k_rev, None if gain is None else tuple(gain))
            if key not in cache:
                cache[key] = {}
            per_trial = cache[key]
            for w, (i, s0, _) in enumerate(self.windows):
                if i not in per_trial:
                    tr = self.trials[i]
                    per_trial[i] = lag_thrust_states(tr.t, tr.cmd, self.model.vehicle, lags[b], k_rev, gain)
                out[b * self.num_windows + w] = per_trial[i][s0]
        return out

    # -- running -----------------------------------------------------------------------------
    def run(self) -> np.ndarray:
        """(n_sets, num_rows, 6) predicted body velocities at every log row (NaN at rows no
        window predicts: each trial's first row; rows of a diverged window are non-finite)."""
        sim, W, Nw, K = self.sim, self.num_worlds, self.num_windows, self.K
        x0 = np.zeros((W, 13), dtype=np.float32)
        x0[:, 6] = 1.0
        x0[: self.n_sets * Nw] = np.tile(self.x0, (self.n_sets, 1))
        cmd = np.zeros((K, W, self.model.vehicle.num_thrusters), dtype=np.float32)
        cmd[:, : self.n_sets * Nw] = np.tile(self.commands, (1, self.n_sets, 1))
        sim.set_states(x0)
        th = self._thrust0()
        if th is not None:
            sim.control.thrust.assign(th.astype(np.float32))
        traj = np.empty((K + 1, self.n_sets * Nw, 6))
        traj[0] = sim.states()[: self.n_sets * Nw, 7:13]
        with np.errstate(invalid="ignore"):
            for k in range(K):
                sim.set_commands(cmd[k])
                sim.step()
                traj[k + 1] = sim.states()[: self.n_sets * Nw, 7:13]
        out = np.full((self.n_sets, self.num_rows, 6), np.nan)
        for b in range(self.n_sets):
            world = b * Nw + self.pred_window
            a = self._alpha
            out[b, self.pred_rows] = (1 - a) * traj[self._j0, world] + a * traj[self._j0 + 1, world]
        return out

    def diverged_windows(self) -> np.ndarray:
        idx, _, _ = self.sim.unhealthy()
        return np.unique(idx[idx < self.n_sets * self.num_windows] % self.num_windows)


# --------------------------------------------------------------------------- replay

@dataclass
class ReplayResult:
    """Predicted vs measured body velocities and the residual wrench, one row per log row.

    ``rows`` columns: ``source, trial, row`` (1-based in the file), ``t`` [s], ``window``,
    ``start`` (True on a trial's first row, which no window predicts), measured ``u..r``,
    predicted ``u_pred..r_pred`` [m/s, rad/s], ``du..dr`` the Savitzky-Golay derivative
    [m/s^2, rad/s^2], ``Fx_model..Mz_model`` the model wrench at the measured state and
    ``Fx_res..Mz_res`` the residual wrench [N, N m] (body frame, about the COM).
    """

    rows: pd.DataFrame
    horizon: float | None
    dt: float
    substeps: int
    sg_window: int
    sg_order: int
    model: str = ""
    sources: list[str] = field(default_factory=list)

    def velocity_error(self) -> np.ndarray:
        """(n, 6) predicted - measured at predicted rows."""
        r = self.rows[~self.rows["start"]]
        return r[[f"{a}_pred" for a in AXES]].to_numpy() - r[list(AXES)].to_numpy()

    def velocity_rmse(self) -> dict[str, float]:
        """Per-axis RMSE of predicted vs measured velocities [m/s, rad/s] over predicted rows."""
        e = self.velocity_error()
        return {a: float(np.sqrt(np.nanmean(e[:, i] ** 2))) for i, a in enumerate(AXES)}

    def wrench_rmse(self) -> dict[str, float]:
        """Per-axis RMS of the residual wrench [N, N m] over all rows."""
        r = self.rows[[f"{a}_res" for a in WRENCH_AXES]].to_numpy()
        return {a: float(np.sqrt(np.nanmean(r[:, i] ** 2))) for i, a in enumerate(WRENCH_AXES)}

    def trials(self) -> list[tuple[str, str]]:
        return list(dict.fromkeys(zip(self.rows["source"], self.rows["trial"])))


def replay(model, logs: Iterable, horizon: float | None = None, *, dt: float | None = None,
           substeps: int | None = None, sg_window: int = SG_WINDOW, sg_order: int = SG_ORDER,
           device=None, max_gap: float = DEFAULT_MAX_GAP, batch: int = 512, trials: Sequence[Trial] | None = None
           ) -> ReplayResult:
    """Replay ``logs`` (paths or DataFrames) through ``model`` (a HydroModel or a model file).

    See the module docstring for the windows, the time grid and the residual wrench.
    ``batch`` bounds the worlds used to evaluate the wrench at the measured rows (in chunks).
    Raises :class:`InputError` for bad logs and :class:`SimulationDiverged` naming the log,
    trial and row of a window whose prediction went non-finite or out of range.
    """
    from ..model import HydroModel, load_model
    from .regressors import param_array, thruster_gains

    if not isinstance(model, HydroModel):
        model = load_model(model)
    name = model.path.stem if model.path is not None else "model"
    if trials is None:
        trials = load_trials(logs, model.vehicle.num_thrusters, max_gap,
                             vehicle_name=f"vehicle {model.vehicle.path.name}")
    horizon = parse_horizon(horizon) if isinstance(horizon, str) else horizon
    dt, substeps = default_grid(trials, dt, substeps)
    savgol_derivative(np.arange(3.0), np.zeros((3, 1)), sg_window, sg_order)  # validate the filter early
    windows = make_windows(trials, horizon)
    n_rows = sum(len(tr.t) for tr in trials)
    runner = WindowRunner(model, trials, windows, dt, substeps, n_sets=1, device=device,
                          min_worlds=min(n_rows, batch))
    pred = runner.run()[0]
    bad = runner.diverged_windows()
    finite = np.isfinite(pred[runner.pred_rows]).all(axis=1)
    if len(bad) or not finite.all():
        w = int(bad[0]) if len(bad) else int(runner.pred_window[np.flatnonzero(~finite)[0]])
        i, s, _ = windows[w]
        tr = trials[i]
        raise SimulationDiverged(f"model '{name}' diverged replaying {tr.source}: trial '{tr.trial}', window from "
                                 f"row {tr.rows[s]} (t = {tr.t[s]:.3f} s)", worlds=[w], step=-1,
                                 quantity="prediction")

    states = np.concatenate([tr.states for tr in trials])
    cmd = np.concatenate([tr.cmd for tr in trials])
    t_all = np.concatenate([tr.t for tr in trials])
    m_a = param_array(model, "added_mass", "m_a")
    v_c = param_array(model, "current", "v_c")
    tau_lag = float(param_array(model, "thruster_lag", "tau_lag"))
    k_rev = float(param_array(model, "thruster_asymmetry", "k_rev"))
    thrust = None
    if tau_lag > 0:
        gain = thruster_gains(model)
        thrust = np.concatenate([lag_thrust_states(tr.t, tr.cmd, model.vehicle, tau_lag, k_rev, gain)
                                 for tr in trials])
    tau_model = model_wrench_at(runner.sim, states, cmd, thrust)
    nu = states[:, 7:13]
    R = quat_to_matrix(states[:, 3:7])
    nu_dot = np.concatenate([savgol_derivative(tr.t, tr.nu, sg_window, sg_order) for tr in trials])
    M = mass_matrix(model.vehicle, m_a)
    tau_res = nu_dot @ M.T + coriolis_terms(model.vehicle, nu, R, m_a, v_c) - tau_model

    window_of_row = np.full(n_rows, -1)
    window_of_row[runner.pred_rows] = runner.pred_window
    start = np.zeros(n_rows, dtype=bool)
    start[runner.offsets[:-1]] = True
    df = pd.DataFrame({
        "source": np.concatenate([[tr.source] * len(tr.t) for tr in trials]),
        "trial": np.concatenate([[tr.trial] * len(tr.t) for tr in trials]),
        "row": np.concatenate([tr.rows for tr in trials]),
        "t": t_all, "window": window_of_row, "start": start,
    })
    for j, a in enumerate(AXES):
        df[a] = nu[:, j]
    for j, a in enumerate(AXES):
        df[f"{a}_pred"] = pred[:, j]
    for j, a in enumerate(AXES):
        df[f"d{a}"] = nu_dot[:, j]
    for j, a in enumerate(WRENCH_AXES):
        df[f"{a}_model"] = tau_model[:, j]
    for j, a in enumerate(WRENCH_AXES):
        df[f"{a}_res"] = tau_res[:, j]
    return ReplayResult(df, horizon, dt, substeps, sg_window, sg_order, model=name,
                        sources=list(dict.fromkeys(tr.source for tr in trials)))
