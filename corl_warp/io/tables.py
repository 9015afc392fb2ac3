"""Hydrodynamic wrench tables (CFD or towing tank): read, validate, write.

Format (docs/spec/data-formats.md): one row per sample, CSV or Parquet, header naming

=====================  ===================================================  ========
column                 meaning                                              unit
=====================  ===================================================  ========
u, v, w                body-frame linear velocity of the COM                m/s
p, q, r                body-frame angular velocity                          rad/s
Fx, Fy, Fz             hydrodynamic force, body frame                       N
Mx, My, Mz             hydrodynamic moment about the COM, body frame        N m
kind (optional)        ``linear``, ``angular`` or ``coupled``               -
case (optional)        identifier of the CFD case                           -
=====================  ===================================================  ========

Body frame: x forward, y left, z up (docs/spec/vehicle.md). Extra columns are kept.
A ``linear`` row has p = q = r = 0 and an ``angular`` row u = v = w = 0 (within
:data:`KIND_ZERO_TOL`).

Errors are :class:`~corl_warp.errors.InputError` naming the file, the column and the row.
Rows are counted as the user sees them: for CSV "data row k (line k + 1)", the header being
line 1; for Parquet "row k", both 1-based.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..assets import locate
from ..errors import InputError
from .atomic import write_frame
from .validate import RATE_LIMIT, SPEED_LIMIT, WRENCH_LIMIT, csv_header

__all__ = [
    "VELOCITY_COLUMNS",
    "LINEAR_VELOCITY_COLUMNS",
    "ANGULAR_VELOCITY_COLUMNS",
    "WRENCH_COLUMNS",
    "REQUIRED_COLUMNS",
    "KINDS",
    "KIND_ZERO_TOL",
    "read_wrench_table",
    "write_wrench_table",
    "validate_wrench_table",
    "table_format",
]

LINEAR_VELOCITY_COLUMNS = ("u", "v", "w")  # [m/s] body frame, COM
ANGULAR_VELOCITY_COLUMNS = ("p", "q", "r")  # [rad/s] body frame
VELOCITY_COLUMNS = LINEAR_VELOCITY_COLUMNS + ANGULAR_VELOCITY_COLUMNS
WRENCH_COLUMNS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")  # [N, N m] body frame, about the COM
REQUIRED_COLUMNS = VELOCITY_COLUMNS + WRENCH_COLUMNS
KINDS = ("linear", "angular", "coupled")
KIND_ZERO_TOL = 1e-9  # [m/s or rad/s] a velocity of a "zero" component must be within this of 0
#: largest magnitude of each column (corl_warp.io.validate: physical bounds inside float32's range)
LIMITS = {**{c: SPEED_LIMIT for c in LINEAR_VELOCITY_COLUMNS}, **{c: RATE_LIMIT for c in ANGULAR_VELOCITY_COLUMNS},
          **{c: WRENCH_LIMIT for c in WRENCH_COLUMNS}}

_CSV_SUFFIXES = (".csv",)
_PARQUET_SUFFIXES = (".parquet", ".pq")


def table_format(path: Path) -> str:
    """``"csv"`` or ``"parquet"`` by the suffix; InputError for any other."""
    path = Path(path)
    s = path.suffix.lower()
    if s in _CSV_SUFFIXES:
        return "csv"
    if s in _PARQUET_SUFFIXES:
        return "parquet"
    raise InputError(f"{path}: unknown table format '{path.suffix}' (use .csv, .parquet or .pq)")


class _Rows:
    """Names a row of the source as the user sees it."""

    def __init__(self, is_csv: bool, lines: np.ndarray | None = None):
        self.is_csv = is_csv
        self.lines = lines  # CSV: 1-based file line of each kept data row

    def __call__(self, i: int) -> str:
        if self.is_csv and self.lines is not None:
            line = int(self.lines[i])
            return f"data row {line - 1} (line {line})"
        return f"row {i + 1}"


def _read_csv(path: Path) -> tuple[pd.DataFrame, _Rows]:
    names = csv_header(path, ", ".join(REQUIRED_COLUMNS))  # shape checked: one name each, rows as wide
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, na_filter=False, skip_blank_lines=False,
                         skipinitialspace=True, encoding="utf-8-sig")
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise InputError(f"{path}: malformed CSV: {e}") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file ({e})") from None
    if len(df.columns) != len(names):  # pandas took a column as the index: rows longer than the header
        raise InputError(f"{path}: malformed CSV: data rows have more fields than the header's {len(names)}")
    df.columns = names
    # Line of each data row: header is line 1 (no multi-line quoted fields in numeric tables).
    lines = np.arange(len(df)) + 2
    blank = (df == "").all(axis=1).to_numpy() if len(df.columns) else np.zeros(len(df), bool)
    if blank.any():
        df = df.loc[~blank].reset_index(drop=True)
        lines = lines[~blank]
    for c in df.columns:
        if c in REQUIRED_COLUMNS or c in ("kind", "case"):
            continue
        try:  # extra columns: numbers where they are all numbers, else text
            df[c] = pd.to_numeric(df[c])
        except (ValueError, TypeError):
            pass
    return df, _Rows(True, lines)


def _read_parquet(path: Path) -> tuple[pd.DataFrame, _Rows]:
    import pyarrow.parquet as pq

    try:
        names = pq.read_schema(path).names
    except Exception as e:  # pyarrow raises several types for a bad file
        raise InputError(f"{path}: not a readable Parquet file ({e})") from None
    _check_duplicates(path, names)
    df = pd.read_parquet(path)
    df = df.reset_index(drop=True) if not isinstance(df.index, pd.RangeIndex) else df
    return df, _Rows(False)


def _check_duplicates(path, names) -> None:
    seen, dup = set(), []
    for n in names:
        if n in seen and n not in dup:
            dup.append(n)
        seen.add(n)
    if dup:
        raise InputError(f"{path}: duplicate column name(s) in the header: {', '.join(repr(d) for d in dup)}")


def read_wrench_table(path: str | os.PathLike, require_wrench: bool = True) -> pd.DataFrame:
    """Read and validate a wrench table (CSV or Parquet, by suffix).

    Returns a DataFrame with columns u v w p q r Fx Fy Fz Mx My Mz as float64
    ([m/s], [rad/s], [N], [N m]; body frame, moments about the COM), ``kind`` and ``case``
    as strings where present, and any extra columns as read. Raises InputError naming the
    file and the column/row on a missing or duplicate column, a non-numeric or non-finite
    value, a bad or inconsistent ``kind``, or an empty table. With ``require_wrench=False`` only
    the velocity columns are required (a table of query velocities); wrench columns present
    are still validated. A name ``assets/...`` that is not a file here is the packaged table of
    that name (e.g. ``assets/data/coupled.parquet``).
    """
    path = locate(path)
    fmt = table_format(path)
    if not path.is_file():
        raise InputError(f"wrench table '{path}' does not exist")
    df, rows = _read_csv(path) if fmt == "csv" else _read_parquet(path)
    return _validate(df, str(path), rows, require_wrench)


def validate_wrench_table(df: pd.DataFrame, source: str = "<DataFrame>") -> pd.DataFrame:
    """Validate an in-memory wrench table; returns a cleaned copy (see :func:`read_wrench_table`).

    Rows are named 1-based in the frame's current order; ``source`` names it in messages.
    """
    names = [str(c) for c in df.columns]
    _check_duplicates(source, names)
    return _validate(df.reset_index(drop=True), source, _Rows(False))


def _validate(df: pd.DataFrame, where: str, rows: _Rows, require_wrench: bool = True) -> pd.DataFrame:
    cols = [str(c) for c in df.columns]
    required = REQUIRED_COLUMNS if require_wrench else VELOCITY_COLUMNS
    missing = [c for c in required if c not in cols]
    if missing:
        lower = {c.lower(): c for c in cols}
        hints = [f"'{m}' (found '{lower[m.lower()]}': names are case-sensitive)" if m.lower() in lower else f"'{m}'"
                 for m in missing]
        raise InputError(f"{where}: missing required column(s) {', '.join(hints)}; "
                         f"a {'wrench' if require_wrench else 'velocity'} table needs {' '.join(required)} "
                         f"(columns found: {', '.join(cols)})")
    if len(df) == 0:
        raise InputError(f"{where}: the table has no data rows")
    out = df.copy()
    for c in REQUIRED_COLUMNS:
        if c in cols:
            out[c] = _numeric_column(df[c], c, where, rows)
    if "kind" in out.columns:
        out["kind"] = _kind_column(out, where, rows)
    if "case" in out.columns:
        out["case"] = out["case"].astype(str)
    return out


def _numeric_column(col: pd.Series, name: str, where: str, rows: _Rows) -> pd.Series:
    if pd.api.types.is_bool_dtype(col.dtype):
        raise InputError(f"{where}: column '{name}' holds booleans, expected numbers")
    if pd.api.types.is_numeric_dtype(col.dtype):
        values = col.to_numpy(dtype=np.float64, na_value=np.nan)
        raw = None
    else:
        raw = col.astype(object).to_numpy()
        values = pd.to_numeric(col, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)
    bad = ~np.isfinite(values)
    if bad.any():
        idx = np.flatnonzero(bad)
        i = int(idx[0])
        if raw is not None and not _is_number_text(raw[i]):
            text = str(raw[i])
            what = "an empty value" if text.strip() == "" else f"'{text}', which is not a number"
        else:
            what = f"{values[i]} (values must be finite)"
        more = f" ({len(idx) - 1} more bad value(s) in this column)" if len(idx) > 1 else ""
        raise InputError(f"{where}: column '{name}', {rows(i)}: {what}{more}")
    limit = LIMITS.get(name, math.inf)
    big = np.abs(values) > limit
    if big.any():
        idx = np.flatnonzero(big)
        i = int(idx[0])
        more = f" ({len(idx) - 1} more such value(s) in this column)" if len(idx) > 1 else ""
        raise InputError(f"{where}: column '{name}', {rows(i)}: {values[i]:g} is beyond the physical bound "
                         f"+/-{limit:g} (values must fit the simulator's float32 arithmetic){more}")
    return pd.Series(values, index=col.index, name=name, dtype=np.float64)


def _is_number_text(x) -> bool:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return False
    try:
        float(str(x))
        return True
    except ValueError:
        return False


def _kind_column(df: pd.DataFrame, where: str, rows: _Rows) -> pd.Series:
    kind = df["kind"].astype(object).map(lambda k: "" if k is None or (isinstance(k, float) and math.isnan(k))
                                         else str(k).strip().lower())
    ok = kind.isin(KINDS).to_numpy()
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(f"{where}: column 'kind', {rows(i)}: '{df['kind'].iloc[i]}' is not one of {', '.join(KINDS)}")
    k = kind.to_numpy()
    for label, zero_cols in (("linear", ANGULAR_VELOCITY_COLUMNS), ("angular", LINEAR_VELOCITY_COLUMNS)):
        z = df[list(zero_cols)].to_numpy(dtype=np.float64)
        bad = (k == label) & (np.abs(z) > KIND_ZERO_TOL).any(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            nz = ", ".join(f"{c}={z[i, j]:g}" for j, c in enumerate(zero_cols) if abs(z[i, j]) > KIND_ZERO_TOL)
            raise InputError(f"{where}: {rows(i)}: kind '{label}' requires {'='.join(zero_cols)}=0, got {nz} "
                             f"({int(bad.sum())} such row(s); use kind 'coupled' for combined velocities)")
    return pd.Series(k, index=df.index, name="kind", dtype=object).astype(str)


def write_wrench_table(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Validate ``df`` and write it atomically as CSV or Parquet (by the suffix of ``path``).

    Columns are written in the order u..r, Fx..Mz, then the others as given. CSV floats are
    written at full precision (``repr``), so reading back gives the same float64 values.
    """
    path = Path(path)
    fmt = table_format(path)
    clean = validate_wrench_table(df, source=f"table for {path}")
    order = list(REQUIRED_COLUMNS) + [c for c in clean.columns if c not in REQUIRED_COLUMNS]
    clean = clean[order]
    return write_frame(clean, path, fmt)
