"""Open-loop rollouts: command sequences through the Simulator, trajectories out as logs.

One path serves `corl-warp simulate`, trial generation and replay: commands are held
(zero-order hold) from their time stamp to the next, as the log format says.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .errors import InputError, first_line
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
    """A command sequence: columns t, cmd0..cmd{T-1} (exactly one per thruster); t strictly increasing;
    commands in [-1, 1]. Errors name the file, the row and the column."""
    import re
    from pathlib import Path

    from .io.validate import TIME_LIMIT, csv_header

    path = Path(path)
    if not path.is_file():
        raise InputError(f"command file '{path}' " + ("is a folder" if path.is_dir() else "does not exist"))
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pd.read_parquet(path)
            names = [str(c).strip() for c in df.columns]
        else:
            names = csv_header(path, "t, cmd0..cmdK")  # one name per column, every row as wide as the header
            df = pd.read_csv(path, skipinitialspace=True, encoding="utf-8-sig", dtype=str, keep_default_na=False)
    except InputError:
        raise
    except Exception as e:  # parser and decoding errors: at the boundary, with the file
        raise InputError(f"{path}: cannot be read as a command table ({first_line(e)})") from None
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:  # (pandas would rename the second 't' to 't.1')
        raise InputError(f"{path}: column(s) {', '.join(repr(d) for d in dup)} appear more than once in the header")
    df.columns = [str(c).strip() for c in df.columns]
    names = list(df.columns)
    cols = ["t"] + [f"cmd{j}" for j in range(num_thrusters)]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (the vehicle has {num_thrusters} thrusters; "
                         f"columns found: {', '.join(names)})")
    extra = [c for c in names if re.fullmatch(r"cmd\d+", c) and c not in cols]
    if extra:
        raise InputError(f"{path}: column(s) {', '.join(extra)} name thrusters the vehicle does not have (it has "
                         f"{num_thrusters}: cmd0..cmd{num_thrusters - 1})")
    if len(df) == 0:
        raise InputError(f"{path}: no data rows")
    values = df[cols].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{path}: row {r + 1}, column '{cols[c]}': not a finite number ({df[cols[c]].iloc[r]!r})")
    t, cmd = values[:, 0], values[:, 1:]
    if np.any(np.abs(t) > TIME_LIMIT):
        r = int(np.argmax(np.abs(t) > TIME_LIMIT))
        raise InputError(f"{path}: row {r + 1}, column 't': {t[r]:g} s is beyond +/-{TIME_LIMIT:g} s")
    step = np.diff(t)
    if np.any(step <= 0):
        r = int(np.argmax(step <= 0)) + 2
        raise InputError(f"{path}: row {r}, column 't': time must increase strictly ({t[r - 2]} then {t[r - 1]})")
    out = np.abs(cmd) > 1.0 + 1e-6
    if out.any():
        r, c = np.argwhere(out)[0]
        raise InputError(f"{path}: row {r + 1}, column 'cmd{c}': command {cmd[r, c]} outside [-1, 1]")
    return t, np.clip(cmd, -1.0, 1.0)


def simulate_commands(model: HydroModel, t_cmd: np.ndarray, cmd: np.ndarray, dt: float = 0.02, substeps: int = 2,
                      duration: float | None = None, device=None, x0: np.ndarray | None = None) -> pd.DataFrame:
    """One vehicle from rest at the origin (or ``x0``) under a command sequence; the trajectory as a log.

    The log starts at the first command's time ``t_cmd[0]`` and lasts ``duration`` [s] (default: until
    the last command's time, ``t_cmd[-1] - t_cmd[0]``), one row per ``dt``."""
    from .io.validate import check_steps

    t_cmd = np.asarray(t_cmd, dtype=np.float64)
    span = float(t_cmd[-1] - t_cmd[0])
    if duration is None and span <= 0:
        raise InputError("the commands span no time (a single row): give a duration")
    duration = span if duration is None else float(duration)
    k_steps = check_steps(duration, dt)
    times = dt * np.arange(k_steps + 1)
    commands = zoh_commands(t_cmd - t_cmd[0], cmd, times)
    sim = Simulator(model, num_worlds=1, device=device, dt=dt, substeps=substeps)
    start = identity_states(1) if x0 is None else np.asarray(x0, dtype=np.float32).reshape(1, 13)
    states = rollout(sim, start, commands[:-1, None, :])
    return log_frame(times + t_cmd[0], states[:, 0], commands)
