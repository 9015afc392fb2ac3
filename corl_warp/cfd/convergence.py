"""Mesh study: one velocity at several refinement levels, and the Richardson estimate.

Each level halves the cell size on and near the hull (refinement ratio r = 2). For a quantity
f at the three finest levels f1 (coarsest), f2, f3 (finest), the observed order is
``p = ln((f2 - f1) / (f3 - f2)) / ln r`` and the extrapolated (grid-independent) value
``f_inf = f3 + (f3 - f2) / (r**p - 1)`` (Richardson); Roache's grid convergence index of the
finest level is ``GCI = 1.25 |(f3 - f2) / f3| / (r**p - 1)``. The estimate needs monotone
convergence, ``(f2 - f1) / (f3 - f2) > 0``; otherwise (oscillating values) no order is
reported. With two levels the order is not observable: ``assumed_order`` (default 2, the
schemes' formal order) is used and the result says so. The error of a level is
``(f_level - f_inf) / |f_inf|``. An observed order below 1 (the schemes are second order) means
the levels are not in the asymptotic range; the estimate is then flagged as unreliable.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.atomic import atomic_write_text, write_frame
from ..io.tables import WRENCH_COLUMNS
from .case import Fluid, SolverSettings, run_case
from .foam import OpenFOAM, find_openfoam
from .hull import hull_from_vehicle
from .mesh import MeshSpec, build_mesh

__all__ = ["richardson", "richardson_table", "mesh_study", "study_markdown", "write_study", "NEAR_ZERO"]

NEAR_ZERO = 0.01  # a component below this share of the largest force (moment; or force x L) is not assessed


def richardson(values: Sequence[float], ratio: float = 2.0, assumed_order: float = 2.0) -> dict:
    """Richardson estimate from values at successively refined levels (coarsest first, >= 2).

    Returns ``order`` (observed, or the assumed one), ``order_observed`` (bool), ``extrapolated``,
    ``gci`` (of the finest level) and ``errors`` (relative error of each level); NaN where the
    convergence is oscillatory or the values do not change.
    """
    f = np.asarray(values, dtype=np.float64)
    if f.ndim != 1 or len(f) < 2:
        raise InputError(f"richardson needs values at >= 2 levels, got {f.tolist()}")
    nan = {"order": math.nan, "order_observed": False, "extrapolated": math.nan, "gci": math.nan,
           "errors": [math.nan] * len(f)}
    d32 = f[-1] - f[-2]
    if len(f) >= 3:
        d21 = f[-2] - f[-3]
        if d32 == 0.0 or d21 == 0.0 or d21 / d32 <= 0.0:
            return {**nan, "note": "oscillatory or unchanged: no order"}
        p, observed = math.log(d21 / d32) / math.log(ratio), True
        if p <= 0:
            return {**nan, "order": p, "order_observed": True,
                    "note": "differences do not shrink: not in the asymptotic range"}
    else:
        p, observed = float(assumed_order), False
    note = "" if observed else f"order assumed ({p:g}): two levels"
    if observed and p < 1.0:
        note = "order < 1: not in the asymptotic range, the estimate is unreliable"
    ext = f[-1] + d32 / (ratio ** p - 1.0)
    gci = 1.25 * abs(d32 / f[-1]) / (ratio ** p - 1.0) if f[-1] != 0 else math.nan
    errs = [float((x - ext) / abs(ext)) if ext != 0 else math.nan for x in f]
    return {"order": float(p), "order_observed": observed, "extrapolated": float(ext), "gci": float(gci),
            "errors": errs, "note": note}


def mesh_study(vehicle_path: str | Path, velocity: Sequence[float], levels: Sequence[int],
               settings: SolverSettings | None = None, base: MeshSpec | None = None,
               mesh_cache: str | Path | None = None, foam: OpenFOAM | None = None,
               progress=print) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run ``velocity`` on the meshes of ``levels``; (per-level table, Richardson table per component)."""
    from dataclasses import replace

    from ..vehicle import load_vehicle

    levels = sorted(int(x) for x in levels)
    if len(levels) < 2 or len(set(levels)) != len(levels) or np.any(np.diff(levels) != 1):
        raise InputError(f"a mesh study needs >= 2 consecutive levels (e.g. 2 3 4), got {list(levels)}")
    nu = np.asarray(velocity, dtype=np.float64).reshape(-1)
    if nu.shape != (6,) or not np.all(np.isfinite(nu)) or not np.any(nu):
        raise InputError(f"--velocity must be 6 finite numbers u v w p q r, not all zero; got {list(velocity)}")
    foam = foam or find_openfoam()
    vehicle = load_vehicle(vehicle_path)
    hull = hull_from_vehicle(vehicle)
    fluid = Fluid.from_vehicle(vehicle)
    settings = settings or SolverSettings()
    base = base or MeshSpec()
    rows = []
    with tempfile.TemporaryDirectory(prefix="corl_warp-study-") as tmp:
        for lev in levels:
            spec = replace(base, level=lev, box_level=None if base.box_level is None else min(base.box_level, lev))
            mesh = build_mesh(hull, spec, foam, cache=mesh_cache)
            res = run_case(Path(tmp) / f"L{lev}", mesh, nu, fluid, foam, settings, name=f"level {lev}")
            cell = 2 * spec.domain * mesh.hull_length / spec.background / 2 ** lev
            row = {"level": lev, "cells": mesh.cells, "hull_faces": mesh.hull_faces, "h_hull_m": cell,
                   "hull_length_m": mesh.hull_length}
            row.update(zip(WRENCH_COLUMNS, res["wrench"]))
            row.update({f"{c}_std": s for c, s in zip(WRENCH_COLUMNS, res["wrench_std"])})
            row.update({k: res[k] for k in ("iterations", "converged", "residuals_met", "cpu_s")})
            rows.append(row)
            if progress:
                progress(f"level {lev}: {mesh.cells} cells, wrench {np.round(res['wrench'], 4).tolist()}, "
                         f"{res['iterations']} iterations, {res['cpu_s']:.1f} CPU s")
    per_level = pd.DataFrame(rows)
    return per_level, richardson_table(per_level)


def richardson_table(per_level: pd.DataFrame) -> pd.DataFrame:
    """Richardson estimate of each wrench component of a per-level table (columns level, Fx..Mz).

    A component whose finest value is below NEAR_ZERO of the load's scale (the largest force, or
    the largest moment divided by the hull length L; for moments the largest moment or force x L)
    is zero by symmetry up to noise and is not assessed."""
    levels = per_level["level"].tolist()
    rich = []
    finest = per_level[list(WRENCH_COLUMNS)].to_numpy()[-1]
    length = float(per_level["hull_length_m"].iloc[-1]) if "hull_length_m" in per_level else 1.0
    f_max, m_max = np.abs(finest[:3]).max(), np.abs(finest[3:]).max()
    scale = (max(f_max, m_max / length), max(m_max, f_max * length))  # force [N], moment [N m]
    for k, c in enumerate(WRENCH_COLUMNS):
        if abs(finest[k]) < NEAR_ZERO * scale[k // 3]:
            rich.append({"component": c, "finest": finest[k], "extrapolated": math.nan, "order": math.nan,
                         "order_observed": False, "gci_finest": math.nan,
                         **{f"error_L{lev}": math.nan for lev in levels},
                         "note": f"near zero (< {NEAR_ZERO:.0%} of the largest): not assessed"})
            continue
        r = richardson(per_level[c].to_numpy())
        rich.append({"component": c, "finest": per_level[c].iloc[-1], "extrapolated": r["extrapolated"],
                     "order": r["order"], "order_observed": r["order_observed"], "gci_finest": r["gci"],
                     **{f"error_L{lev}": e for lev, e in zip(levels, r["errors"])}, "note": r.get("note", "")})
    return pd.DataFrame(rich)


def study_markdown(per_level: pd.DataFrame, rich: pd.DataFrame, velocity: Sequence[float]) -> str:
    lv = per_level["level"].tolist()
    lines = [f"Mesh study at body velocity (u, v, w, p, q, r) = {tuple(float(x) for x in velocity)}", "",
             "| level | cells | hull faces | cell on hull [mm] | " + " | ".join(WRENCH_COLUMNS) + " | iterations | CPU s |",
             "|---" * (6 + len(WRENCH_COLUMNS)) + "|"]
    for r in per_level.itertuples():
        lines.append(f"| {r.level} | {r.cells:,} | {r.hull_faces:,} | {1e3 * r.h_hull_m:.1f} | "
                     + " | ".join(f"{getattr(r, c):.4g}" for c in WRENCH_COLUMNS)
                     + f" | {r.iterations} | {r.cpu_s:.0f} |")
    lines += ["", "| component | finest | Richardson | order | GCI finest | " + " | ".join(f"error L{x}" for x in lv)
              + " | note |", "|---" * (6 + len(lv)) + "|"]
    for r in rich.itertuples():
        errs = " | ".join(_pct(getattr(r, f"error_L{x}")) for x in lv)
        lines.append(f"| {r.component} | {r.finest:.4g} | {_num(r.extrapolated)} | {_num(r.order, '.2f')} | "
                     f"{_pct(r.gci_finest)} | {errs} | {r.note} |")
    return "\n".join(lines) + "\n"


def _num(x, fmt=".4g") -> str:
    return "n/a" if not np.isfinite(x) else format(x, fmt)


def _pct(x) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:+.1f}%"


def write_study(per_level: pd.DataFrame, rich: pd.DataFrame, velocity, out: str | Path) -> dict[str, Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"levels": out / "mesh_study_levels.csv", "richardson": out / "mesh_study_richardson.csv",
             "md": out / "mesh_study.md"}
    write_frame(per_level, paths["levels"], "csv")
    write_frame(rich, paths["richardson"], "csv")
    atomic_write_text(paths["md"], study_markdown(per_level, rich, velocity))
    return paths
