"""Open-loop rollouts: command sequences through the Simulator, trajectories out as logs.

One path serves `corl-warp simulate`, trial generation and replay: commands are held
(zero-order hold) from their time stamp to the next, as the log format says.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .errors import InputError
from .model import HydroModel
from .simulator import Simulator, identity_states

__all__ = ["zoh_commands", "rollout", "log_frame", "simulate_commands", "read_commands"]

LOG_STATE_COLUMNS = ["x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "w", "p", "q", "r"]


def zoh_commands(t_rows: np.ndarray, cmd_rows: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Commands in force at ``times``: the row with the largest t_row <= t (the first row before it)."""
    idx = np.searchsorted(t_rows, times + 1e-9, side="right") - 1
    return cmd_rows[np.clip(idx, 0, len(t_rows) - 1)]


def rollout(sim: Simulator, x0: np.ndarray, commands: np.ndarray, progress=None) -> np.ndarray:
    """Run every world from ``x0`` (N, 13) under ``commands`` (K, N, T), one row per control step.

    Returns the states (K + 1, N, 13) at t = 0, dt, ..., K dt.
    """
    k_steps = commands.shape[0]
    sim.set_states(x0)
    out = np.empty((k_steps + 1, sim.num_worlds, 13), dtype=np.float64)
    out[0] = sim.states()
    for k in range(k_steps):
        sim.set_commands(commands[k])
        sim.step()
        out[k + 1] = sim.states()
        if progress is not None:
            progress.update(1)
    return out


def log_frame(times: np.ndarray, states: np.ndarray, commands: np.ndarray, trial: str = "0") -> pd.DataFrame:
    """A trajectory log (docs/spec/data-formats.md) from states (K, 13) and commands (K, T)."""
    df = pd.DataFrame(states, columns=LOG_STATE_COLUMNS)
    df.insert(0, "t", times)
    df.insert(1, "trial", trial)
    for j in range(commands.shape[1]):
        df[f"cmd{j}"] = np.clip(commands[:, j], -1.0, 1.0)
    return df


def read_commands(path, num_thrusters: int) -> tuple[np.ndarray, np.ndarray]:
    """A command sequence: columns t, cmd0..cmd{T-1}; t strictly increasing; commands in [-1, 1]."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise InputError(f"command file '{path}' does not exist")
    try:
        df = pd.read_parquet(path) if path.suffix in (".parquet", ".pq") else pd.read_csv(path, skipinitialspace=True)
    except Exception as e:
        raise InputError(f"{path}: cannot be read: {e}") from e
    cols = ["t"] + [f"cmd{j}" for j in range(num_thrusters)]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (the vehicle has {num_thrusters} thrusters; "
                         f"columns found: {', '.join(map(str, df.columns))})")
    if len(df) == 0:
        raise InputError(f"{path}: no data rows")
    values = df[cols].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{path}: row {r + 1}, column '{cols[c]}': not a finite number ({df[cols[c]].iloc[r]!r})")
    t, cmd = values[:, 0], values[:, 1:]
    step = np.diff(t)
    if np.any(step <= 0):
        r = int(np.argmax(step <= 0)) + 2
        raise InputError(f"{path}: row {r}, column 't': time must increase strictly ({t[r - 2]} then {t[r - 1]})")
    out = np.abs(cmd) > 1.0 + 1e-6
    if out.any():
        r, c = np.argwhere(out)[0]
        raise InputError(f"{path}: row {r + 1}, column 'cmd{c}': command {cmd[r, c]} outside [-1, 1]")
    return t, cmd


def simulate_commands(model: HydroModel, t_cmd: np.ndarray, cmd: np.ndarray, dt: float = 0.02, substeps: int = 2,
                      duration: float | None = None, device=None, x0: np.ndarray | None = None) -> pd.DataFrame:
    """One vehicle from rest at the origin (or ``x0``) under a command sequence; the trajectory as a log."""
    duration = float(t_cmd[-1] if duration is None else duration)
    k_steps = int(round(duration / dt))
    times = dt * np.arange(k_steps + 1)
    commands = zoh_commands(t_cmd - t_cmd[0], cmd, times)
    sim = Simulator(model, num_worlds=1, device=device, dt=dt, substeps=substeps)
    start = identity_states(1) if x0 is None else np.asarray(x0, dtype=np.float32).reshape(1, 13)
    states = rollout(sim, start, commands[:-1, None, :])
    return log_frame(times + t_cmd[0], states[:, 0], commands)
