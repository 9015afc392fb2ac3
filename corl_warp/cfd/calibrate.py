"""How well a model matches CFD, component by component, and the ``hull_drag`` coefficients fit to CFD.

Per wrench component k the comparison gives the least-squares ratio of model to CFD through the
origin, ``sum(model_k * cfd_k) / sum(cfd_k^2)`` (1 = right on average, 3 = three times too
strong), the RMS of each and their correlation.

``hull_drag`` is linear in its coefficients: its wrench is ``c_p W_p + c_b W_b + c_f W_f + k_pot W_pot
+ W_stokes`` with basis wrenches W evaluated by the model itself at the table's velocities. The
coefficients are fit by bounded linear least squares (their documented ranges), forces and
moments each scaled by their RMS in the CFD table so that both count.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS
from .drag_errors import model_wrench

__all__ = ["compare_components", "fit_hull_drag", "HULL_DRAG_COEFFICIENTS"]

HULL_DRAG_COEFFICIENTS = {"cp": (0.0, 2.0), "cb": (0.0, 2.0), "cf": (0.0, 0.1), "k_pot": (0.0, 2.0)}


def compare_components(table: pd.DataFrame, model, device=None) -> pd.DataFrame:
    """One row per wrench component: ratio (least squares, model / CFD), rms_cfd, rms_model, corr, n."""
    nu = table[list(VELOCITY_COLUMNS)].to_numpy(np.float64)
    ref = table[list(WRENCH_COLUMNS)].to_numpy(np.float64)
    w, _ = model_wrench(model, nu, device)
    rows = []
    for k, c in enumerate(WRENCH_COLUMNS):
        a, b = ref[:, k], w[:, k]
        den = float(a @ a)
        corr = float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 and a.std() > 0 and b.std() > 0 else float("nan")
        rows.append({"component": c, "ratio": float(a @ b) / den if den > 0 else float("nan"),
                     "rms_cfd": float(np.sqrt(np.mean(a * a))), "rms_model": float(np.sqrt(np.mean(b * b))),
                     "corr": corr, "n": len(a)})
    return pd.DataFrame(rows)


def _hull_drag(vehicle, **values):
    from ..model import model_from_effects

    return model_from_effects([("hull_drag", values)], vehicle=vehicle)


def fit_hull_drag(table: pd.DataFrame, vehicle, device=None) -> dict:
    """Coefficients of ``hull_drag`` (cp, cb, cf, k_pot) that best match the table; with ``fit_rms``
    and ``default_rms`` (scaled residual RMS after and before)."""
    from scipy.optimize import lsq_linear

    if len(table) < 4:
        raise InputError(f"fitting hull_drag needs >= 4 CFD rows, got {len(table)}")
    nu = table[list(VELOCITY_COLUMNS)].to_numpy(np.float64)
    ref = table[list(WRENCH_COLUMNS)].to_numpy(np.float64)
    zero = {k: 0.0 for k in HULL_DRAG_COEFFICIENTS}
    stokes, _ = model_wrench(_hull_drag(vehicle, **zero), nu, device)
    basis = []
    for k, (_, hi) in HULL_DRAG_COEFFICIENTS.items():
        probe = min(1.0, hi)  # a value in the coefficient's range
        w, _ = model_wrench(_hull_drag(vehicle, **{**zero, k: probe}), nu, device)
        basis.append((w - stokes) / probe)
    scale = np.array([np.sqrt(np.mean(ref[:, :3] ** 2))] * 3 + [np.sqrt(np.mean(ref[:, 3:] ** 2))] * 3)
    scale = np.where(scale > 0, scale, 1.0)
    A = np.stack([(b / scale).reshape(-1) for b in basis], axis=1)
    y = ((ref - stokes) / scale).reshape(-1)
    lo = [b[0] for b in HULL_DRAG_COEFFICIENTS.values()]
    hi = [b[1] for b in HULL_DRAG_COEFFICIENTS.values()]
    sol = lsq_linear(A, y, bounds=(lo, hi))
    default = _hull_drag(vehicle).effect("hull_drag").values
    x0 = np.array([float(default[k][0]) for k in HULL_DRAG_COEFFICIENTS])
    rms = lambda x: float(np.sqrt(np.mean((A @ x - y) ** 2)))  # noqa: E731
    return {**{k: float(v) for k, v in zip(HULL_DRAG_COEFFICIENTS, sol.x)}, "fit_rms": rms(sol.x),
            "default_rms": rms(x0), "rows": len(table)}
