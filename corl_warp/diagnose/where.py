"""Where a model fails: residuals per axis, against speed and each velocity component, per trial
and per manoeuvre.

Manoeuvre of a weak-form window (the documented definition, from commands and rates; the first
that applies):

- ``coasting``: every command of every row in the window is inside its thruster's dead band
  (no thrust at all);
- ``turning``: the window-mean angular speed |(p, q, r)| is at least :data:`TURN_RATE`;
- ``accelerating``: some command changes within the window by more than :data:`CMD_CHANGE`
  (a step or a sweep of the commanded thrust);
- ``steady``: constant commands and slow rotation (cruising, holding station).
"""

from __future__ import annotations

import numpy as np

from ..sysid.replay import AXES, WRENCH_AXES
from ..sysid.weakform import WeakForm

__all__ = ["MANOEUVRES", "TURN_RATE", "CMD_CHANGE", "BINS", "manoeuvres", "binned_r2", "dependence",
           "per_group_rms"]

MANOEUVRES = ("coasting", "turning", "accelerating", "steady")
TURN_RATE = 0.2  # [rad/s] window-mean |(p, q, r)| from which a window is "turning"
CMD_CHANGE = 0.05  # [-] command change within a window from which it is "accelerating"
BINS = 10  # bins of a velocity component for binned means and the binned R^2


def manoeuvres(wf: WeakForm, vehicle) -> np.ndarray:
    """(Nw,) manoeuvre name of every window (see the module docstring)."""
    db = np.asarray(vehicle.thruster_dead_band, dtype=np.float64)
    nu = wf.window_velocity()
    out = np.empty(wf.num_windows, dtype=object)
    for w in range(wf.num_windows):
        c = wf.cmd[wf.win.a[w]:wf.win.b[w] + 1]
        if np.all(np.abs(c) <= db[None, :]):
            out[w] = "coasting"
        elif np.linalg.norm(nu[w, 3:]) >= TURN_RATE:
            out[w] = "turning"
        elif np.max(c.max(axis=0) - c.min(axis=0)) > CMD_CHANGE:
            out[w] = "accelerating"
        else:
            out[w] = "steady"
    return out


def binned_r2(x: np.ndarray, y: np.ndarray, bins: int = BINS) -> tuple[float, np.ndarray, np.ndarray]:
    """Share of the variance of ``y`` explained by its mean in equal-count bins of ``x``; and the bin
    centres and means (for plots)."""
    n = len(x)
    if n < 2 * bins or np.ptp(x) <= 0:
        return 0.0, np.zeros(0), np.zeros(0)
    order = np.argsort(x)
    parts = np.array_split(order, bins)
    centres = np.array([x[p].mean() for p in parts])
    means = np.array([y[p].mean() for p in parts])
    fitted = np.empty(n)
    for p, m in zip(parts, means):
        fitted[p] = m
    var = float(np.var(y))
    r2 = 0.0 if var <= 0 else float(1.0 - np.mean((y - fitted) ** 2) / var)
    return max(r2, 0.0), centres, means


def dependence(vel: np.ndarray, res: np.ndarray) -> dict:
    """Binned R^2 of each residual axis against each velocity component and the speed |(u, v, w)|:
    ``{Fx: {u: r2, ..., speed: r2}, ...}``."""
    speed = np.linalg.norm(vel[:, :3], axis=1)
    cols = {a: vel[:, j] for j, a in enumerate(AXES)}
    cols["speed"] = speed
    out = {}
    for i, a in enumerate(WRENCH_AXES):
        out[a] = {k: binned_r2(x, res[:, i])[0] for k, x in cols.items()}
    return out


def per_group_rms(res: np.ndarray, labels: np.ndarray, names) -> dict:
    """{name: {"windows": n, Fx: rms, ...}} of residual rows (n, 6) grouped by ``labels``."""
    out = {}
    for name in names:
        m = labels == name
        row = {"windows": int(m.sum())}
        for i, a in enumerate(WRENCH_AXES):
            row[a] = float(np.sqrt(np.mean(res[m, i] ** 2))) if m.any() else None
        out[str(name)] = row
    return out
