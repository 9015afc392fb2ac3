"""Vehicle trajectory logs (docs/spec/data-formats.md): read, validate, write, split.

A log is a table, CSV or Parquet, one row per sample:

========================  ==============================================  =========
column                    meaning                                         unit
========================  ==============================================  =========
``t``                     time, strictly increasing within a trial        s
``trial`` (optional)      trial identifier; rows of a trial contiguous    -
``x, y, z``               COM position, world frame (z up)                m
``qx, qy, qz, qw``        orientation, world-from-body unit quaternion    -
``u, v, w``               body-frame linear velocity of the COM           m/s
``p, q, r``               body-frame angular velocity                     rad/s
``cmd0 ... cmdK``         thruster commands, normalised PWM in [-1, 1],   -
                          held until the next row (K + 1 >= 1 thrusters)
========================  ==============================================  =========

Extra columns are kept and ignored. Validation happens once, here, at the boundary;
every error is an :class:`~corl_warp.errors.InputError` that names the file, the
1-based data row (the first row under the header is row 1; in a CSV that is line 2)
and the column.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..assets import locate
from ..errors import InputError
from .atomic import write_frame
from .validate import POSITION_LIMIT, RATE_LIMIT, SPEED_LIMIT, TIME_LIMIT, csv_header

__all__ = [
    "STATE_COLUMNS",
    "POSITION_COLUMNS",
    "QUATERNION_COLUMNS",
    "VELOCITY_COLUMNS",
    "DEFAULT_MAX_GAP",
    "QUAT_NORM_TOL",
    "COMMAND_TOL",
    "command_columns",
    "read_log",
    "validate_log",
    "write_log",
    "split_trials",
    "log_format",
]

POSITION_COLUMNS = ("x", "y", "z")  # [m] COM, world frame
QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")  # world-from-body, xyzw
VELOCITY_COLUMNS = ("u", "v", "w", "p", "q", "r")  # [m/s, rad/s] body frame, at the COM
STATE_COLUMNS = ("t",) + POSITION_COLUMNS + QUATERNION_COLUMNS + VELOCITY_COLUMNS

DEFAULT_MAX_GAP = 1.0  # [s] largest time step allowed inside a trial
QUAT_NORM_TOL = 1e-3  # |q| must lie within this of 1 (then it is renormalised)
COMMAND_TOL = 1e-6  # commands may overshoot [-1, 1] by this much (then they are clipped)

#: largest magnitude of each column (corl_warp.io.validate: physical bounds inside float32's range)
LIMITS = {"t": TIME_LIMIT, **{c: POSITION_LIMIT for c in POSITION_COLUMNS},
          **{c: SPEED_LIMIT for c in VELOCITY_COLUMNS[:3]}, **{c: RATE_LIMIT for c in VELOCITY_COLUMNS[3:]}}

_CMD_RE = re.compile(r"^cmd(\d+)$")
_CSV_SUFFIXES = (".csv", ".csv.gz", ".txt")
_PARQUET_SUFFIXES = (".parquet", ".pq")


def command_columns(df: pd.DataFrame) -> list[str]:
    """The thruster command columns of ``df``, ``["cmd0", ..., "cmdK"]`` in thruster order.

    Does not check contiguity (see :func:`validate_log`).
    """
    found = [(int(m.group(1)), c) for c in map(str, df.columns) if (m := _CMD_RE.match(c))]
    return [c for _, c in sorted(found)]


def log_format(path: Path | str) -> str:
    """``"csv"`` or ``"parquet"`` by the file name; InputError for any other name."""
    name = str(path).lower()
    if name.endswith(_CSV_SUFFIXES):
        return "csv"
    if name.endswith(_PARQUET_SUFFIXES):
        return "parquet"
    raise InputError(f"{path}: unknown log format (expected a name ending in "
                     f"{', '.join(_CSV_SUFFIXES + _PARQUET_SUFFIXES)})")


def read_log(path: str | os.PathLike, *, max_gap: float = DEFAULT_MAX_GAP) -> pd.DataFrame:
    """Read and validate a trajectory log (CSV or Parquet, chosen by the file name).

    Returns a new DataFrame with a ``trial`` column of strings (``"0"`` for every row when
    the file has none), the state columns and command columns as float64, quaternions
    renormalised, commands clipped to [-1, 1], extra columns kept, index 0..n-1 (so data
    row ``i + 1`` of the file is index ``i``). ``max_gap`` [s] is the largest time step
    allowed between consecutive rows of a trial.

    Raises :class:`InputError` naming the file, the row and the column on the first
    problem found (see :func:`validate_log` for the checks). A name ``assets/...`` that is not
    a file here is the packaged file of that name (e.g. the example logs).
    """
    path = locate(path)
    fmt = log_format(path)
    if not path.is_file():
        raise InputError(f"{path}: log file does not exist")
    try:
        if fmt == "csv":
            csv_header(path)  # one name per column, every row as wide as the header
            df = pd.read_csv(path, dtype={"trial": str}, skipinitialspace=True, encoding="utf-8-sig")
        else:
            df = pd.read_parquet(path)
    except InputError:
        raise
    except Exception as e:  # parser errors: report them at the boundary, with the file
        raise InputError(f"{path}: cannot be read as {fmt.upper()}: {e}") from e
    return validate_log(df, source=str(path), max_gap=max_gap)


def _where(source: str, row: int, column: str, more: int = 0) -> str:
    extra = f" (and {more} more row{'s' if more > 1 else ''})" if more else ""
    return f"{source}: row {row}, column '{column}'{extra}"


def _first_bad(mask: np.ndarray) -> tuple[int, int]:
    """Index of the first True in a 1-D mask, and how many more there are."""
    idx = np.flatnonzero(mask)
    return int(idx[0]), len(idx) - 1


def validate_log(df: pd.DataFrame, *, source: str = "<DataFrame>", max_gap: float = DEFAULT_MAX_GAP) -> pd.DataFrame:
    """Validate a log table and return a cleaned copy (see :func:`read_log`).

    Checks, in order; the first failure raises :class:`InputError` naming ``source``,
    the 1-based row and the column:

    1. required columns present: ``t x y z qx qy qz qw u v w p q r`` and ``cmd0..cmdK``
       (at least ``cmd0``, no index skipped);
    2. every value of those columns numeric, then finite (no empty cell, NaN or inf), then within
       its physical bound (:data:`LIMITS`);
    3. ``trial`` (when present) has no empty value, and the rows of a trial are
       contiguous: a trial id that reappears after another trial is an error;
    4. ``t`` strictly increasing within a trial, with no step larger than ``max_gap`` [s];
    5. quaternion norm within :data:`QUAT_NORM_TOL` of 1 (then renormalised);
    6. commands within [-1, 1] up to :data:`COMMAND_TOL` (then clipped).
    """
    if not isinstance(df, pd.DataFrame):
        raise InputError(f"{source}: expected a table, got {type(df).__name__}")
    if not (np.isfinite(max_gap) and max_gap > 0):
        raise InputError(f"max_gap must be a positive number of seconds, got {max_gap}")
    df = df.copy()
    df.columns = [str(c).strip() for c in df.columns]
    if df.columns.duplicated().any():
        dup = df.columns[df.columns.duplicated()][0]
        raise InputError(f"{source}: column '{dup}' appears more than once")
    if len(df) == 0:
        raise InputError(f"{source}: the log has no rows")

    # 1. columns
    missing = [c for c in STATE_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{source}: missing column '{missing[0]}' (required: {' '.join(STATE_COLUMNS)} cmd0..cmdK)"
                         + (f"; also missing: {', '.join(missing[1:])}" if len(missing) > 1 else ""))
    cmds = command_columns(df)
    if not cmds:
        raise InputError(f"{source}: missing column 'cmd0' (thruster commands cmd0..cmdK, at least one)")
    for k, c in enumerate(cmds):
        if c != f"cmd{k}":
            raise InputError(f"{source}: missing column 'cmd{k}' (command columns must be contiguous cmd0..cmdK; "
                             f"found {', '.join(cmds)})")
    numeric = list(STATE_COLUMNS) + cmds

    # 2. numeric and finite
    for c in numeric:
        col = df[c]
        if not pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col):
            conv = pd.to_numeric(col, errors="coerce")
            bad = conv.isna().to_numpy() & col.notna().to_numpy()
            if bad.any():
                i, more = _first_bad(bad)
                raise InputError(f"{_where(source, i + 1, c, more)}: not a number: {col.iloc[i]!r}")
            col = conv
        df[c] = col.astype(np.float64)
    values = df[numeric].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        i = int(rows[0])
        j = int(np.flatnonzero(bad[i])[0])
        what = "empty or NaN" if np.isnan(values[i, j]) else f"not finite ({values[i, j]})"
        raise InputError(f"{_where(source, i + 1, numeric[j], len(rows) - 1)}: value is {what}")
    limits = np.array([LIMITS.get(c, np.inf) for c in numeric])
    big = np.abs(values) > limits
    if big.any():
        rows = np.flatnonzero(big.any(axis=1))
        i = int(rows[0])
        j = int(np.flatnonzero(big[i])[0])
        raise InputError(f"{_where(source, i + 1, numeric[j], len(rows) - 1)}: {values[i, j]:g} is beyond the "
                         f"physical bound +/-{limits[j]:g} (values must fit the simulator's float32 arithmetic)")

    # 3. trials
    if "trial" in df.columns:
        tr = df["trial"]
        if tr.isna().any():
            i, more = _first_bad(tr.isna().to_numpy())
            raise InputError(f"{_where(source, i + 1, 'trial', more)}: empty trial id")
        tr = tr.map(_trial_id)
    else:
        tr = pd.Series(["0"] * len(df), index=df.index)
    df["trial"] = tr.to_numpy(dtype=object)
    ids = df["trial"].to_numpy(dtype=object)
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    seen: dict[str, int] = {}
    for s in starts:
        if ids[s] in seen:
            raise InputError(f"{_where(source, s + 1, 'trial')}: trial '{ids[s]}' reappears after other trials "
                             f"(it started at row {seen[ids[s]] + 1}); rows of a trial must be contiguous")
        seen[ids[s]] = s

    # 4. time
    t = df["t"].to_numpy()
    same = np.r_[False, ids[1:] == ids[:-1]]
    dt = np.r_[np.inf, np.diff(t)]
    bad = same & (dt <= 0)
    if bad.any():
        i, more = _first_bad(bad)
        raise InputError(f"{_where(source, i + 1, 't', more)}: time {t[i]:.6g} s is not after the previous row's "
                         f"{t[i - 1]:.6g} s (trial '{ids[i]}'); t must increase strictly within a trial")
    bad = same & (dt > max_gap)
    if bad.any():
        i, more = _first_bad(bad)
        raise InputError(f"{_where(source, i + 1, 't', more)}: gap of {dt[i]:.6g} s after row {i} "
                         f"(trial '{ids[i]}') exceeds max_gap = {max_gap:g} s")

    # 5. quaternions
    q = df[list(QUATERNION_COLUMNS)].to_numpy()
    n = np.linalg.norm(q, axis=1)
    bad = np.abs(n - 1.0) > QUAT_NORM_TOL
    if bad.any():
        i, more = _first_bad(bad)
        raise InputError(f"{source}: row {i + 1}, columns 'qx, qy, qz, qw'"
                         + (f" (and {more} more rows)" if more else "")
                         + f": quaternion norm {n[i]:.6g} is not within {QUAT_NORM_TOL:g} of 1")
    df[list(QUATERNION_COLUMNS)] = q / n[:, None]

    # 6. commands
    a = df[cmds].to_numpy()
    bad = np.abs(a) > 1.0 + COMMAND_TOL
    if bad.any():
        rows = np.flatnonzero(bad.any(axis=1))
        i = int(rows[0])
        j = int(np.flatnonzero(bad[i])[0])
        raise InputError(f"{_where(source, i + 1, cmds[j], len(rows) - 1)}: command {a[i, j]:.6g} is outside [-1, 1]")
    df[cmds] = np.clip(a, -1.0, 1.0)

    extras = [c for c in df.columns if c not in ("trial", *numeric)]
    return df[["trial", *numeric, *extras]].reset_index(drop=True)


def _trial_id(x) -> str:
    """Trial ids as strings; integral floats (Parquet/CSV round trips) print without '.0'."""
    if isinstance(x, (float, np.floating)) and float(x).is_integer():
        return str(int(x))
    return str(x).strip()


def write_log(df: pd.DataFrame, path: str | os.PathLike, *, max_gap: float = DEFAULT_MAX_GAP) -> Path:
    """Validate ``df`` and write it atomically as CSV or Parquet (chosen by the file name).

    The target is replaced only once the whole file is written; on any error nothing is
    left behind. Returns the path written.
    """
    path = Path(path)
    fmt = log_format(path)
    clean = validate_log(df, source=f"log to be written to {path}", max_gap=max_gap)
    return write_frame(clean, path, fmt)


def split_trials(df: pd.DataFrame) -> list[pd.DataFrame]:
    """The trials of a validated log, in order of appearance, as separate DataFrames.

    Each keeps the original index (so ``index + 1`` is still the file's row number).
    A table without a ``trial`` column is a single trial.
    """
    if "trial" not in df.columns:
        return [df] if len(df) else []
    ids = df["trial"].to_numpy(dtype=object)
    cuts = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    bounds = np.r_[0, cuts, len(df)]
    return [df.iloc[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
