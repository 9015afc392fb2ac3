"""Read the OpenFOAM ``forces`` function object output into wrench-table rows.

Layout (the ``forces`` function object of OpenFOAM v1912)::

    <case>/postProcessing/forces/<start time>/force.dat
    <case>/postProcessing/forces/<start time>/moment.dat

A restart adds a folder named by its start time; the folders are read in time order and
concatenated, a later folder replacing the rows of earlier ones from its first time on.
Each data line is tab-separated: the iteration/time, then ``(total_x total_y total_z)``,
``(pressure_x ...)`` and ``(viscous_x ...)``. ``moment.dat`` has the same layout, moments
about the ``CofR`` written in the header.

Physics and frames:

- OpenFOAM reports the force of the fluid **on** the body: this is already the
  hydrodynamic wrench of the wrench table (no sign change). A body moving along +x gives
  Fx < 0.
- The values are in the STL (mesh) axes. They are taken to be the body axes of
  docs/spec/vehicle.md (x forward, y left, z up), as the case generator must author them.
- Moments are about the CofR. The table wants them about the COM: by default the CofR is
  assumed to be at the COM (put the COM at the STL origin and ``CofR (0 0 0)``). If the
  COM is elsewhere, pass ``com`` (STL coordinates, [m]) and the moment is transferred:
  ``M_com = M_cofr + (cofr - com) x F``.
- Units: N and N m as written (``rhoInf`` must be the real water density).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from .tables import KIND_ZERO_TOL, KINDS, REQUIRED_COLUMNS, VELOCITY_COLUMNS, WRENCH_COLUMNS, validate_wrench_table

__all__ = ["read_openfoam_forces", "read_forces_dat", "openfoam_cases_to_table"]

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf)"
_VEC = re.compile(r"\(\s*(" + _NUM + r")\s+(" + _NUM + r")\s+(" + _NUM + r")\s*\)", re.IGNORECASE)
_LINE = re.compile(r"^\s*(" + _NUM + r")((?:\s*\([^()]*\))+)\s*$", re.IGNORECASE)
_COFR = re.compile(r"^#\s*CofR\s*:\s*(.*)$")


def read_forces_dat(path: str | os.PathLike) -> dict:
    """Parse one ``force.dat`` or ``moment.dat``.

    Returns ``{"time": (T,), "total": (T, 3), "pressure": (T, 3) or None,
    "viscous": (T, 3) or None, "cofr": (3,) or None}``. Raises InputError naming the file
    and the line on a malformed line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"OpenFOAM forces file '{path}' does not exist")
    times, vecs, ncols, cofr = [], [], None, None
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                m = _COFR.match(s)
                if m:
                    v = _VEC.fullmatch(m.group(1).strip())
                    if v is None:
                        raise InputError(f"{path}, line {lineno}: cannot read the CofR vector from '{s}'")
                    cofr = np.array([float(x) for x in v.groups()])
                continue
            m = _LINE.match(s)
            groups = m.group(2) if m else ""
            found = _VEC.findall(groups) if m else []
            # Every parenthesised group must be a 3-vector of numbers.
            if m is None or len(found) != groups.count("("):
                raise InputError(f"{path}, line {lineno}: malformed data line (expected 'time<TAB>(x y z)<TAB>"
                                 f"(x y z)<TAB>(x y z)'): '{s[:120]}'")
            if ncols is None:
                ncols = len(found)
            elif len(found) != ncols:
                raise InputError(f"{path}, line {lineno}: {len(found)} vectors, earlier lines have {ncols}")
            row = np.array([float(x) for vec in found for x in vec])
            if not np.all(np.isfinite(row)) or not np.isfinite(float(m.group(1))):
                raise InputError(f"{path}, line {lineno}: non-finite value in '{s[:120]}' (diverged solution?)")
            times.append(float(m.group(1)))
            vecs.append(row)
    if not times:
        raise InputError(f"{path}: no data lines (the solver wrote only the header?)")
    t = np.array(times)
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise InputError(f"{path}: times are not increasing (time {t[k + 1]:g} follows {t[k]:g})")
    a = np.vstack(vecs)
    return {
        "time": t,
        "total": a[:, 0:3],
        "pressure": a[:, 3:6] if ncols >= 2 else None,
        "viscous": a[:, 6:9] if ncols >= 3 else None,
        "cofr": cofr,
    }


def _time_dirs(forces_dir: Path) -> list[Path]:
    dirs = []
    for d in forces_dir.iterdir():
        if d.is_dir():
            try:
                dirs.append((float(d.name), d))
            except ValueError:
                continue
    return [d for _, d in sorted(dirs, key=lambda x: x[0])]


def _concat(parts: list[dict]) -> dict:
    """Concatenate restarts: a later part replaces earlier rows from its first time on."""
    out = {k: [] for k in ("time", "total", "pressure", "viscous")}
    for i, p in enumerate(parts):
        later = parts[i + 1:]
        t_end = min((q["time"][0] for q in later), default=np.inf)
        keep = p["time"] < t_end
        for k in out:
            out[k].append(p[k][keep] if p[k] is not None else None)
    res = {"time": np.concatenate(out["time"]), "total": np.concatenate(out["total"])}
    for k in ("pressure", "viscous"):
        res[k] = None if any(x is None for x in out[k]) else np.concatenate(out[k])
    res["cofr"] = parts[-1]["cofr"]
    return res


def read_openfoam_forces(case_dir: str | os.PathLike, velocity: Sequence[float] | None = None, n_avg: int = 100,
                         com: Sequence[float] | None = None, function_name: str = "forces") -> dict:
    """Mean hydrodynamic wrench of a steady OpenFOAM case over its last ``n_avg`` iterations.

    Args:
        case_dir: the OpenFOAM case (holds ``postProcessing/<function_name>/<time>/``).
        velocity: the body velocity the case simulates, (u, v, w, p, q, r) [m/s, rad/s],
            body frame; returned as given (OpenFOAM's files do not record it).
        n_avg: number of final iterations averaged (the case must have at least this many).
        com: COM in STL coordinates [m]; default: the CofR is the COM (see module docstring).

    Returns a dict: ``wrench`` (6,) mean (Fx, Fy, Fz, Mx, My, Mz) [N, N m], body frame,
    about the COM; ``wrench_std`` (6,) standard deviation over the same iterations (a
    convergence flag); ``pressure`` and ``viscous`` (6,) means of the parts (None if not
    written); ``velocity`` (6,) or None; ``n_avg``; ``n_iterations`` (rows after joining
    restarts); ``time`` (first, last) of the averaged window; ``cofr`` (3,) or None;
    ``case`` (the folder name); ``case_dir``.
    """
    case_dir = Path(case_dir)
    if not case_dir.is_dir():
        raise InputError(f"OpenFOAM case folder '{case_dir}' does not exist")
    if int(n_avg) < 1:
        raise InputError(f"n_avg must be >= 1, got {n_avg}")
    n_avg = int(n_avg)
    vel = None
    if velocity is not None:
        vel = np.asarray(velocity, dtype=np.float64).reshape(-1)
        if vel.shape != (6,) or not np.all(np.isfinite(vel)):
            raise InputError(f"{case_dir}: velocity must be 6 finite numbers (u, v, w, p, q, r), got {velocity}")
    forces_dir = case_dir / "postProcessing" / function_name
    if not forces_dir.is_dir():
        raise InputError(f"{case_dir}: no '{forces_dir.relative_to(case_dir)}' folder (is the '{function_name}' "
                         f"function object in system/controlDict, and has the solver run?)")
    dirs = _time_dirs(forces_dir)
    if not dirs:
        raise InputError(f"{forces_dir}: no time folders (expected e.g. '0/force.dat')")
    f_parts, m_parts = [], []
    for d in dirs:
        for name, parts in (("force.dat", f_parts), ("moment.dat", m_parts)):
            if not (d / name).is_file():
                raise InputError(f"{d}: missing '{name}' (the forces function object writes force.dat and "
                                 f"moment.dat in each time folder)")
            parts.append(read_forces_dat(d / name))
    force, moment = _concat(f_parts), _concat(m_parts)
    if force["time"].shape != moment["time"].shape or not np.array_equal(force["time"], moment["time"]):
        raise InputError(f"{forces_dir}: force.dat and moment.dat have different times "
                         f"({len(force['time'])} vs {len(moment['time'])} rows; last {force['time'][-1]:g} vs "
                         f"{moment['time'][-1]:g})")
    n = len(force["time"])
    if n < n_avg:
        raise InputError(f"{forces_dir}: only {n} iterations written, fewer than n_avg={n_avg} to average "
                         f"(run longer or pass a smaller n_avg)")
    cofr = moment["cofr"] if moment["cofr"] is not None else force["cofr"]
    shift = None
    if com is not None:
        c = np.asarray(com, dtype=np.float64).reshape(3)
        shift = (cofr if cofr is not None else np.zeros(3)) - c

    def wrench(key):
        if force[key] is None or moment[key] is None:
            return None
        F, M = force[key][-n_avg:], moment[key][-n_avg:]
        if shift is not None:
            M = M + np.cross(shift, F)
        return np.hstack([F, M])

    total = wrench("total")
    parts = {k: wrench(k) for k in ("pressure", "viscous")}
    return {
        "wrench": total.mean(axis=0),
        "wrench_std": total.std(axis=0),
        "pressure": None if parts["pressure"] is None else parts["pressure"].mean(axis=0),
        "viscous": None if parts["viscous"] is None else parts["viscous"].mean(axis=0),
        "velocity": vel,
        "n_avg": n_avg,
        "n_iterations": n,
        "time": (float(force["time"][-n_avg]), float(force["time"][-1])),
        "cofr": cofr,
        "case": case_dir.name,
        "case_dir": str(case_dir),
    }


def openfoam_cases_to_table(cases: Sequence[tuple[str | os.PathLike, Sequence[float]]], kind: str,
                            n_avg: int = 100, com: Sequence[float] | None = None) -> pd.DataFrame:
    """Build a wrench table from OpenFOAM cases.

    ``cases`` is a list of ``(case_dir, (u, v, w, p, q, r))``; ``kind`` is ``linear``,
    ``angular`` or ``coupled`` (checked against the velocities). Columns: u..r, Fx..Mz,
    ``kind``, ``case`` (the case folder as given), ``Fx_std`` .. ``Mz_std`` (std over the
    averaged iterations) and ``n_iterations``. Validated as :func:`read_wrench_table` does.
    """
    if kind not in KINDS:
        raise InputError(f"kind must be one of {', '.join(KINDS)}, got '{kind}'")
    if len(cases) == 0:
        raise InputError("openfoam_cases_to_table: no cases given")
    rows = []
    for item in cases:
        try:
            case_dir, velocity = item
        except (TypeError, ValueError):
            raise InputError(f"each case must be (case_dir, (u, v, w, p, q, r)), got {item!r}") from None
        if velocity is None:
            raise InputError(f"{case_dir}: the case's velocity (u, v, w, p, q, r) is required")
        vel = np.asarray(velocity, dtype=np.float64).reshape(-1)
        zero = {"linear": (3, 6, "p, q, r"), "angular": (0, 3, "u, v, w")}.get(kind)
        if zero and vel.shape == (6,) and np.any(np.abs(vel[zero[0]:zero[1]]) > KIND_ZERO_TOL):
            raise InputError(f"{case_dir}: kind '{kind}' requires {zero[2]} = 0, got velocity {list(vel)}")
        res = read_openfoam_forces(case_dir, velocity=velocity, n_avg=n_avg, com=com)
        row = dict(zip(VELOCITY_COLUMNS, res["velocity"]))
        row.update(zip(WRENCH_COLUMNS, res["wrench"]))
        row["kind"] = kind
        row["case"] = str(case_dir)
        row.update({f"{c}_std": s for c, s in zip(WRENCH_COLUMNS, res["wrench_std"])})
        row["n_iterations"] = res["n_iterations"]
        rows.append(row)
    df = pd.DataFrame(rows)
    df = df[list(REQUIRED_COLUMNS) + [c for c in df.columns if c not in REQUIRED_COLUMNS]]
    return validate_wrench_table(df, source=f"OpenFOAM cases ({kind})")
