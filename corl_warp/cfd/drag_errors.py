"""The drag-model error table (paper Table I) for any set of models against a wrench table.

For each row, the force error is the norm of the 3-vector difference |F_model - F_table| [N]
and the moment error |M_model - M_table| [N m]. Reported per model and load: RMSE
(sqrt of the mean squared norm) and MAE (mean norm), over all rows and over the lower 75% of
the speed range, where the speed of a row is |(u, v, w)| [m/s] and the lower 75% are the rows
with speed <= s_min + 0.75 (s_max - s_min) of the table.

Each ratio of RMSEs to the last model comes with a paired bootstrap 95% interval (rows resampled
with replacement, the same rows for both models; :func:`rmse_ratio_interval`); a ratio is called
different from 1 only when its interval excludes 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.atomic import atomic_path, atomic_write_text
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS
from ..model import HydroModel

__all__ = ["DragErrors", "drag_errors", "write_report", "rmse_ratio_interval"]

LOW_FRACTION = 0.75
BOOTSTRAP = 2000  # bootstrap replicates of the ratio intervals


def rmse_ratio_interval(a: np.ndarray, b: np.ndarray, replicates: int = BOOTSTRAP, seed: int = 0,
                        level: float = 0.95) -> tuple[float, float]:
    """Paired bootstrap interval of RMSE(a) / RMSE(b) for per-row errors ``a`` and ``b`` of the same rows."""
    a2, b2 = np.asarray(a, float) ** 2, np.asarray(b, float) ** 2
    idx = np.random.default_rng(seed).integers(0, len(a2), size=(replicates, len(a2)))
    den = b2[idx].mean(axis=1)
    r = np.sqrt(a2[idx].mean(axis=1) / np.where(den > 0, den, np.nan))
    lo, hi = np.nanpercentile(r, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


@dataclass
class DragErrors:
    table: pd.DataFrame  # one row per (model, load): RMSE/MAE all and low75, n
    per_row: dict[str, np.ndarray]  # model -> (N, 2) force and moment error norms
    speed: np.ndarray  # (N,) [m/s]
    out_of_range: dict[str, dict]  # model -> SDM out-of-range counts (if it has an SDM)


def model_wrench(model: HydroModel, nu: np.ndarray, device=None) -> tuple[np.ndarray, dict]:
    from ..simulator import Simulator

    sim = Simulator(model, num_worlds=len(nu), device=device, check_every=0)
    w = sim.hydro_wrench(nu)
    sdm = model.effect("sdm")
    return w, (sdm.out_of_range() if sdm is not None else {})


def drag_errors(table: pd.DataFrame, models: dict[str, HydroModel], device=None) -> DragErrors:
    nu = table[list(VELOCITY_COLUMNS)].to_numpy(dtype=np.float64)
    ref = table[list(WRENCH_COLUMNS)].to_numpy(dtype=np.float64)
    speed = np.linalg.norm(nu[:, :3], axis=1)
    low = speed <= speed.min() + LOW_FRACTION * (speed.max() - speed.min())
    rows, per_row, oor = [], {}, {}
    for name, model in models.items():
        w, oor[name] = model_wrench(model, nu, device)
        if not np.isfinite(w).all():  # never a NaN in the table: name the first row the model cannot evaluate
            from ..errors import InputError

            raise InputError(f"model '{name}': the wrench is not finite at table row "
                             f"{int(np.argmax(~np.isfinite(w).all(axis=1))) + 1}")
        err = np.stack([np.linalg.norm(w[:, :3] - ref[:, :3], axis=1), np.linalg.norm(w[:, 3:] - ref[:, 3:], axis=1)],
                       axis=1)
        per_row[name] = err
        for k, load in enumerate(("force N", "moment N m")):
            e = err[:, k]
            rows.append({"model": name, "load": load, "rmse_all": np.sqrt(np.mean(e ** 2)), "mae_all": e.mean(),
                         "rmse_low75": np.sqrt(np.mean(e[low] ** 2)), "mae_low75": e[low].mean(),
                         "n_all": len(e), "n_low75": int(low.sum())})
    return DragErrors(pd.DataFrame(rows), per_row, speed, oor)


def markdown(res: DragErrors) -> str:
    t = res.table
    n_all, n_low = int(t.n_all.iloc[0]), int(t.n_low75.iloc[0])
    lines = [f"RMSE / mean absolute error of the force and moment vectors; all n = {n_all:,}; "
             f"lower 75% speed range n = {n_low:,}.", "",
             "| model | load | RMSE all | MAE all | RMSE low75 | MAE low75 |", "|---|---|---|---|---|---|"]
    for r in t.itertuples():
        fmt = "{:.2f}" if r.load.startswith("force") else "{:.3f}"
        lines.append(f"| {r.model} | {r.load} | " + " | ".join(fmt.format(x) for x in
                                                               (r.rmse_all, r.mae_all, r.rmse_low75, r.mae_low75)) + " |")
    names = list(dict.fromkeys(t.model))
    if len(names) > 1:
        base = names[-1]
        lines += ["", f"Ratios to '{base}' (RMSE, all rows; paired bootstrap 95% interval over the rows):"]
        for n in names[:-1]:
            for k, load in enumerate(("force N", "moment N m")):
                a = t[(t.model == n) & (t.load == load)].rmse_all.iloc[0]
                b = t[(t.model == base) & (t.load == load)].rmse_all.iloc[0]
                if b > 0:
                    lo, hi = rmse_ratio_interval(res.per_row[n][:, k], res.per_row[base][:, k])
                    verdict = "not significantly different from 1" if lo <= 1.0 <= hi else (
                        "significantly lower" if hi < 1.0 else "significantly higher")
                    ratio = f"{a / b:.2f} [{lo:.2f}, {hi:.2f}], {verdict}"
                else:
                    ratio = "n/a (zero reference error)"
                lines.append(f"- {n} / {base}, {load.split()[0]}: {ratio}")
    for n, c in res.out_of_range.items():
        if c and (c.get("linear") or c.get("angular")):
            lines.append(f"- {n}: {c['linear']} rows outside the SDM's linear training range, "
                         f"{c['angular']} outside its angular range (extrapolated)")
    return "\n".join(lines) + "\n"


def plot(res: DragErrors, path: Path, bins: int = 12) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.linspace(res.speed.min(), res.speed.max(), bins + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    idx = np.clip(np.digitize(res.speed, edges) - 1, 0, bins - 1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, err in res.per_row.items():
        for k, ax in enumerate(axes):
            r = [np.sqrt(np.mean(err[idx == b, k] ** 2)) if np.any(idx == b) else np.nan for b in range(bins)]
            ax.plot(mid, r, marker="o", label=name)
    for ax, lab in zip(axes, ("force RMSE [N]", "moment RMSE [N m]")):
        ax.set_xlabel("speed |(u, v, w)| [m/s]")
        ax.set_ylabel(lab)
        ax.axvline(res.speed.min() + LOW_FRACTION * (res.speed.max() - res.speed.min()), color="0.6", ls="--", lw=1)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Drag-model error against the wrench table, by speed (dashed: 75% of the speed range)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def write_report(res: DragErrors, out_dir: str | Path) -> dict[str, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "drag_errors.csv", "md": out / "drag_errors.md", "png": out / "drag_errors.png"}
    with atomic_path(paths["csv"]) as tmp:
        res.table.to_csv(tmp, index=False)
    atomic_write_text(paths["md"], markdown(res))
    plot(res, paths["png"])
    return paths
