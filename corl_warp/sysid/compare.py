"""Compare models on trajectory logs: velocity-prediction and residual-wrench errors per axis.

Every model replays the same logs (:func:`corl_warp.sysid.replay.replay`, multiple-shooting
windows of one ``horizon``); for each it reports the per-axis RMSE of predicted vs measured
body velocities [m/s, rad/s] and the per-axis RMS of the residual wrench [N, N m]. Outputs
(:func:`write_comparison`): a printed table, ``compare.json`` and two PNG figures,
``traces.png`` (predicted vs measured velocities per axis, for the first trials) and
``errors.png`` (bar charts of both errors per axis and model). Everything is computed before
anything is written, and each file is written atomically.

Also here: drag curves of two models along one axis and the crossover speed above which one
(a linear fit) departs from the other (the truth) by more than a tolerance.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..io.logs import DEFAULT_MAX_GAP
from .replay import AXES, SG_ORDER, SG_WINDOW, WRENCH_AXES, ReplayResult, load_trials, replay

__all__ = ["Comparison", "compare_models", "write_comparison", "traces_figure", "model_names", "drag_curve",
           "crossover_speed", "CROSS_TOL"]

_VEL_UNITS = ("m/s",) * 3 + ("rad/s",) * 3
_WRENCH_UNITS = ("N",) * 3 + ("N m",) * 3
CROSS_TOL = 0.20  # relative drag error that defines the crossover speed


@dataclass
class Comparison:
    """Replays of several models on the same logs (``results[name]``)."""

    results: dict[str, ReplayResult]
    paths: dict[str, str] = field(default_factory=dict)
    horizon: float | None = None

    def metrics(self) -> dict:
        return {name: {"velocity_rmse": r.velocity_rmse(), "wrench_rmse": r.wrench_rmse(),
                       "rows": int(len(r.rows)), "predicted_rows": int((~r.rows["start"]).sum()),
                       "path": self.paths.get(name, "")}
                for name, r in self.results.items()}

    def table(self) -> str:
        m = self.metrics()
        w = max(8, *(len(n) for n in m))
        head = (f"{'model':<{w}} " + " ".join(f"{a:>9}" for a in AXES) + "  | "
                + " ".join(f"{a:>8}" for a in WRENCH_AXES))
        units = (f"{'':<{w}} " + " ".join(f"{u:>9}" for u in _VEL_UNITS) + "  | "
                 + " ".join(f"{u:>8}" for u in _WRENCH_UNITS))
        lines = [f"velocity RMSE (horizon {_horizon_text(self.horizon)})  |  residual-wrench RMS", head, units,
                 "-" * len(head)]
        for name, v in m.items():
            lines.append(f"{name:<{w}} " + " ".join(f"{v['velocity_rmse'][a]:>9.4g}" for a in AXES) + "  | "
                         + " ".join(f"{v['wrench_rmse'][a]:>8.4g}" for a in WRENCH_AXES))
        return "\n".join(lines)

    def to_json(self) -> dict:
        any_r = next(iter(self.results.values()))
        return {"horizon": self.horizon, "horizon_text": _horizon_text(self.horizon), "dt": any_r.dt,
                "substeps": any_r.substeps, "savgol": {"window": any_r.sg_window, "order": any_r.sg_order},
                "logs": any_r.sources, "units": {"velocity_rmse": dict(zip(AXES, _VEL_UNITS)),
                                                 "wrench_rmse": dict(zip(WRENCH_AXES, _WRENCH_UNITS))},
                "models": self.metrics()}


def _horizon_text(h: float | None) -> str:
    return "whole trial" if h is None else ("one row" if h == 0 else f"{h:g} s")


def model_names(paths: Sequence) -> list[str]:
    """Display names: file stems, made unique with a suffix."""
    names: list[str] = []
    for p in paths:
        base = Path(str(p)).stem if not hasattr(p, "effects") else (p.path.stem if p.path else "model")
        name, k = base, 2
        while name in names:
            name, k = f"{base}-{k}", k + 1
        names.append(name)
    return names


def compare_models(logs: Sequence, models: Sequence, horizon: float | None = None, *, dt: float | None = None,
                   substeps: int | None = None, sg_window: int = SG_WINDOW, sg_order: int = SG_ORDER,
                   device=None, max_gap: float = DEFAULT_MAX_GAP, names: Sequence[str] | None = None) -> Comparison:
    """Replay ``logs`` through each of ``models`` (HydroModels or model files) at one ``horizon``."""
    from ..model import HydroModel, load_model

    if not models:
        raise InputError("compare needs at least one model")
    loaded = [m if isinstance(m, HydroModel) else load_model(m) for m in models]
    names = list(names) if names is not None else model_names(models)
    T = {m.vehicle.num_thrusters for m in loaded}
    if len(T) != 1:
        raise InputError(f"the models' vehicles have different thruster counts: {sorted(T)}")
    trials = load_trials(logs, T.pop(), max_gap, vehicle_name="the models' vehicle")
    results = {}
    for name, m in zip(names, loaded):
        results[name] = replay(m, None, horizon, dt=dt, substeps=substeps, sg_window=sg_window, sg_order=sg_order,
                               device=device, trials=trials)
        results[name].model = name
    paths = {n: str(m.path) if m.path else "" for n, m in zip(names, loaded)}
    return Comparison(results, paths, horizon)


# --------------------------------------------------------------------------- figures

def _segments(t: np.ndarray, meas: np.ndarray, pred: np.ndarray, window: np.ndarray, start: np.ndarray):
    """x, y with NaN breaks: each window's prediction drawn from its measured start."""
    xs, ys = [], []
    wins = window.copy()
    for w in np.unique(wins[wins >= 0]):
        idx = np.flatnonzero(wins == w)
        s = idx[0] - 1  # the window's first row (the previous window's last, or the trial start)
        xs += [t[s], *t[idx], np.nan]
        ys += [meas[s], *pred[idx], np.nan]
    return np.array(xs), np.array(ys)


def traces_figure(comp: Comparison, max_trials: int = 2):
    """A matplotlib figure (6 rows, one column per trial) of the measured body velocities [m/s, rad/s]
    and every model's multiple-shooting predictions, each window drawn from its measured start, for
    the first ``max_trials`` trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next(iter(comp.results.values()))
    trials = first.trials()[:max_trials]
    fig, axes = plt.subplots(6, len(trials), figsize=(6.5 * len(trials), 11), squeeze=False, sharex="col")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (src, tid) in enumerate(trials):
        for name_k, (name, r) in enumerate(comp.results.items()):
            rows = r.rows[(r.rows["source"] == src) & (r.rows["trial"] == tid)]
            t = rows["t"].to_numpy()
            for i, a in enumerate(AXES):
                ax = axes[i, c]
                if name_k == 0:
                    ax.plot(t, rows[a].to_numpy(), ".", ms=1.5, color="0.2", label="measured", zorder=3)
                x, y = _segments(t, rows[a].to_numpy(), rows[f"{a}_pred"].to_numpy(), rows["window"].to_numpy(),
                                 rows["start"].to_numpy())
                ax.plot(x, y, "-", lw=1.0, color=colors[(name_k + 1) % len(colors)], label=name)
                ax.set_ylabel(f"{a} [{_VEL_UNITS[i]}]")
        axes[0, c].set_title(f"{Path(src).name}: trial {tid}", fontsize=9)
        axes[-1, c].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(f"predicted vs measured body velocities (horizon {_horizon_text(comp.horizon)})")
    fig.tight_layout()
    return fig


def _errors_figure(comp: Comparison):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = comp.metrics()
    names = list(m)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    width = 0.8 / len(names)
    panels = [(axes[0, 0], "velocity_rmse", AXES[:3], "velocity RMSE [m/s]"),
              (axes[0, 1], "velocity_rmse", AXES[3:], "angular-rate RMSE [rad/s]"),
              (axes[1, 0], "wrench_rmse", WRENCH_AXES[:3], "residual force RMS [N]"),
              (axes[1, 1], "wrench_rmse", WRENCH_AXES[3:], "residual moment RMS [N m]")]
    for ax, key, labels, title in panels:
        x = np.arange(len(labels))
        for k, n in enumerate(names):
            ax.bar(x + (k - (len(names) - 1) / 2) * width, [m[n][key][a] for a in labels], width, label=n)
        ax.set_xticks(x, labels)
        ax.set_title(title, fontsize=10)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"error per axis (horizon {_horizon_text(comp.horizon)})")
    fig.tight_layout()
    return fig


def _png_bytes(fig) -> bytes:
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def write_comparison(comp: Comparison, out_dir: str | os.PathLike, max_trials: int = 2) -> list[Path]:
    """Write ``compare.json``, ``traces.png`` and ``errors.png`` into ``out_dir``. All contents
    are produced in memory first; each file is then written atomically."""
    from ..io.atomic import atomic_write_files

    text = json.dumps(comp.to_json(), indent=2) + "\n"
    images = {"traces.png": _png_bytes(traces_figure(comp, max_trials)),
              "errors.png": _png_bytes(_errors_figure(comp))}
    return atomic_write_files(out_dir, {**images, "compare.json": text})


# --------------------------------------------------------------------------- drag curves

def drag_curve(model, axis: int, speeds: np.ndarray, device=None) -> np.ndarray:
    """(n,) the model's hydrodynamic load on ``axis`` [N or N m] at body velocity ``speeds`` (n,)
    along that axis alone (level, through ``Simulator.hydro_wrench``); drag opposes motion, so
    this is negative for positive speeds."""
    from ..simulator import Simulator

    speeds = np.asarray(speeds, dtype=np.float64)
    nu = np.zeros((len(speeds), 6))
    nu[:, axis] = speeds
    sim = Simulator(model, num_worlds=len(speeds), device=device, check_every=0)
    return sim.hydro_wrench(nu)[:, axis]


def crossover_speed(fitted, truth, axis: int, direction: int, v_max: float, tol: float = CROSS_TOL,
                    n: int = 400, device=None) -> tuple[float, np.ndarray, np.ndarray]:
    """Speed above which ``fitted``'s drag on ``axis`` departs from ``truth``'s by more than
    ``tol`` of the true drag, searched above the speed where the two agree best.

    Returns (crossover [m/s or rad/s] (inf if none up to ``v_max``), speeds (n,), relative error (n,)).
    """
    v = np.linspace(v_max / n, v_max, n) * direction
    f_fit, f_true = drag_curve(fitted, axis, v, device), drag_curve(truth, axis, v, device)
    err = np.abs(f_fit - f_true) / np.maximum(np.abs(f_true), 1e-12)
    s = np.abs(v)
    above = (s > s[np.argmin(err)]) & (err > tol)
    return (float(s[above][0]) if above.any() else float("inf")), s, err
