"""Numbers at the boundary: finite, in range, and small enough for the kernels' float32 arithmetic.

The simulator's kernels compute in float32 (largest value about 3.4e38). A value that is finite
in float64 can still become inf there, or make a product (a drag coefficient times a squared
velocity, an added mass times two velocities) overflow. So every number that enters is checked
against a physical bound well inside float32's range:

======================  ==========  ======================================================
bound                   value       applies to
======================  ==========  ======================================================
PARAM_LIMIT             1e12        |model parameter| (SI units), unless the parameter's
                                    own range is narrower
SPEED_LIMIT             1e3 m/s     |u|, |v|, |w| of tables and logs
RATE_LIMIT              1e3 rad/s   |p|, |q|, |r| of tables and logs
WRENCH_LIMIT            1e12 N, N m |Fx| .. |Mz| of tables
POSITION_LIMIT          1e7 m       |x|, |y|, |z| of logs
TIME_LIMIT              1e9 s       |t| of logs and command files
======================  ==========  ======================================================

With these, the largest product a kernel forms (a coefficient of 1e12 times two velocities of
1e3) is about 1e18, twenty orders of magnitude below float32's limit.

The ``argparse`` types of the command line (:func:`positive_float`, :func:`finite_float`,
:func:`positive_int`, ...) refuse NaN, inf, a fraction where a count is meant and values out of
range, so that ``--dt 0`` or ``--duration -5`` is an error naming the option, not a Python error
later.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = [
    "FLOAT32_MAX", "PARAM_LIMIT", "SPEED_LIMIT", "RATE_LIMIT", "WRENCH_LIMIT", "POSITION_LIMIT", "TIME_LIMIT",
    "MAX_STEPS", "number", "finite_float", "positive_float", "nonneg_float", "fraction", "positive_int",
    "nonneg_int", "port", "check_magnitude", "check_steps", "distinct_files", "csv_header", "file_sha256",
]

FLOAT32_MAX = float(np.finfo(np.float32).max)  # about 3.4e38
PARAM_LIMIT = 1e12  # [SI] largest |model parameter|
SPEED_LIMIT = 1e3  # [m/s]
RATE_LIMIT = 1e3  # [rad/s]
WRENCH_LIMIT = 1e12  # [N, N m]
POSITION_LIMIT = 1e7  # [m]
TIME_LIMIT = 1e9  # [s]
MAX_STEPS = 10_000_000  # control steps of one simulated run (a log of this many rows is about 1 GB)


def _parse_float(text: str) -> float:
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got '{text}'")
    return x


def _parse_int(text: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        pass
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if not (math.isfinite(x) and x.is_integer() and abs(x) < 2 ** 53):
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'")
    return int(x)


def number(kind: type = float, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False, none: bool = False, what: str = ""):
    """An ``argparse`` type: a finite ``kind`` (float or int) within [lo, hi] (open ends where asked);
    with ``none``, the text ``none`` gives None. The error names the range."""
    if not what:
        parts = []
        if lo is not None:
            parts.append(f"{'>' if lo_open else '>='} {lo:g}")
        if hi is not None:
            parts.append(f"{'<' if hi_open else '<='} {hi:g}")
        what = ("a whole number" if kind is int else "a number") + (f" {' and '.join(parts)}" if parts else "")

    def parse(text):
        if none and str(text).strip().lower() == "none":
            return None
        x = _parse_int(text) if kind is int else _parse_float(text)
        if ((lo is not None and (x <= lo if lo_open else x < lo))
                or (hi is not None and (x >= hi if hi_open else x > hi))):
            raise argparse.ArgumentTypeError(f"expected {what}, got '{text}'")
        return x

    parse.__name__ = what  # argparse names the type in "invalid <name> value" messages
    return parse


#: finite float, any sign
finite_float = number(float, what="a finite number")
#: float > 0 (a step, a duration, a scale)
positive_float = number(float, 0.0, lo_open=True, what="a positive number")
#: float >= 0
nonneg_float = number(float, 0.0, what="a number >= 0")
#: float in [0, 1)
fraction = number(float, 0.0, 1.0, hi_open=True, what="a fraction in [0, 1)")
#: int >= 1
positive_int = number(int, 1, what="a whole number >= 1")
#: int >= 0
nonneg_int = number(int, 0, what="a whole number >= 0")
#: TCP port, 0 (any free port) to 65535
port = number(int, 0, 65535, what="a TCP port 0..65535")


def check_magnitude(values, limit: float, where: str) -> np.ndarray:
    """``values`` as float64, finite and with |value| <= ``limit``; else InputError naming ``where``
    (and the first offending value)."""
    arr = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(arr) | (np.abs(np.nan_to_num(arr, nan=np.inf)) > limit)
    if bad.any():
        v = arr.reshape(-1)[int(np.flatnonzero(bad.reshape(-1))[0])]
        reason = "not finite" if not np.isfinite(v) else f"beyond +/-{limit:g}"
        raise InputError(f"{where}: value {v:g} is {reason} (the simulator computes in float32; "
                         f"values must be finite with magnitude at most {limit:g})")
    return arr


def check_steps(duration: float, dt: float, where: str = "duration") -> int:
    """The number of control steps of ``duration`` [s] at ``dt`` [s] (rounded): at least 1, at most
    :data:`MAX_STEPS`; else InputError."""
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"{where} must be a positive number of seconds, got {duration}")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive number of seconds, got {dt}")
    steps = duration / dt
    if steps > MAX_STEPS:
        raise InputError(f"{where} {duration:g} s at dt = {dt:g} s is {steps:.3g} steps; at most {MAX_STEPS} "
                         f"are run at once")
    k = int(round(steps))
    if k < 1:
        raise InputError(f"{where} {duration:g} s is shorter than one step (dt = {dt:g} s)")
    return k


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def distinct_files(paths, what: str = "file") -> None:
    """Refuse a file given twice: the same file (by its resolved path or ``os.path.samefile``) or two
    files of identical content, which would count the same data twice. Non-file entries (DataFrames)
    are skipped."""
    seen: list[tuple[str, Path, str]] = []
    for p in paths:
        if not isinstance(p, (str, os.PathLike)):
            continue
        path = Path(p)
        if not path.is_file():
            continue
        digest = file_sha256(path)
        for name, other, d in seen:
            same = path.resolve() == other.resolve() or os.path.samefile(path, other)
            if same or d == digest:
                how = "given twice" if same else f"holds the same data as {what} '{name}'"
                raise InputError(f"{what} '{p}' {how}: each {what} counts once (remove the repeat)")
        seen.append((str(p), path, digest))


def csv_header(path: str | os.PathLike, expected: str = "") -> list[str]:
    """The column names of a CSV file (stripped), after checking its shape with the stdlib reader: UTF-8
    text (a BOM is allowed; ``.gz`` is decompressed), a non-empty header naming each column once, and
    every row holding as many fields as the header (pandas would shift the values of a longer row into
    the wrong columns, or drop them). Blank lines are allowed. InputError names the file and the line;
    ``expected`` describes the header in the message for an empty file."""
    import csv
    import gzip

    path = Path(path)
    opener = gzip.open if str(path).lower().endswith(".gz") else open
    want = f" (expected a header row naming the columns{': ' + expected if expected else ''})"
    try:
        with opener(path, "rt", newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise InputError(f"{path}: empty file{want}")
            names = [h.strip() for h in header]
            if not any(names):
                raise InputError(f"{path}: line 1 is empty{want}")
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise InputError(f"{path}: duplicate column name(s) in the header: {', '.join(repr(d) for d in dup)}")
            for row in reader:
                if len(row) != len(names) and any(c.strip() for c in row):
                    raise InputError(f"{path}: line {reader.line_num}: {len(row)} field(s), but the header names "
                                     f"{len(names)} columns")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file (byte {e.start}); save it as UTF-8 CSV") from None
    except (csv.Error, EOFError, gzip.BadGzipFile) as e:
        raise InputError(f"{path}: malformed CSV ({e})") from None
    return names
