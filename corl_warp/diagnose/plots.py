"""Figures of a diagnosis (matplotlib, Agg). Each function returns a figure; :func:`png` renders it."""

from __future__ import annotations

import io

import numpy as np

from ..sysid.replay import AXES, WRENCH_AXES
from .where import MANOEUVRES, binned_r2

__all__ = ["png", "residual_vs_velocity", "residual_time", "manoeuvre_bars", "ranking_bars", "before_after",
           "table_heatmaps"]

_UNITS = ("N",) * 3 + ("N m",) * 3
_VUNITS = ("m/s",) * 3 + ("rad/s",) * 3
_CLASS_COLORS = {"coasting": "tab:blue", "turning": "tab:orange", "accelerating": "tab:green", "steady": "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png(fig, dpi: int = 80) -> bytes:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def residual_vs_velocity(vel: np.ndarray, res: np.ndarray, noise: np.ndarray, classes=None, title: str = "",
                         with_speed: bool = True, max_points: int = 4000):
    """Residual of each wrench axis (rows) against each velocity component and the speed (columns):
    points, binned means and the +/- noise band."""
    plt = _plt()
    cols = [(a, vel[:, j], _VUNITS[j]) for j, a in enumerate(AXES)]
    if with_speed:
        cols.append(("speed", np.linalg.norm(vel[:, :3], axis=1), "m/s"))
    n = len(vel)
    pick = np.arange(n) if n <= max_points else np.random.default_rng(0).choice(n, max_points, replace=False)
    fig, axes = plt.subplots(6, len(cols), figsize=(2.3 * len(cols), 11), squeeze=False)
    colors = None
    if classes is not None:
        colors = [_CLASS_COLORS.get(c, "k") for c in np.asarray(classes)[pick]]
    for i, a in enumerate(WRENCH_AXES):
        for j, (name, x, unit) in enumerate(cols):
            ax = axes[i, j]
            ax.scatter(x[pick], res[pick, i], s=2, c=colors if colors is not None else "0.3", alpha=0.5, lw=0)
            r2, xc, ym = binned_r2(x, res[:, i])
            if len(xc):
                ax.plot(xc, ym, "-", color="crimson", lw=1.5)
            if noise is not None:
                ax.axhspan(-noise[i], noise[i], color="tab:cyan", alpha=0.25, lw=0)
            ax.set_title(f"R2 {r2:.2f}", fontsize=7, pad=2)
            ax.tick_params(labelsize=6)
            if j == 0:
                ax.set_ylabel(f"{a} [{_UNITS[i]}]", fontsize=8)
            if i == 5:
                ax.set_xlabel(f"{name} [{unit}]", fontsize=8)
    if classes is not None:
        handles = [plt.Line2D([], [], ls="", marker="o", color=c, label=k) for k, c in _CLASS_COLORS.items()]
        fig.legend(handles=handles, loc="upper right", fontsize=7, ncol=4)
    fig.suptitle(title or "residual wrench against velocity (points: windows; red: binned mean; band: +/- noise)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def residual_time(wf, nominal: np.ndarray, refit: np.ndarray, final: np.ndarray, noise: np.ndarray, trials,
                  classes=None, max_trials: int = 4):
    """Window-mean residual over time for the first trials: nominal, own parameters refitted and with the
    selected effects (held out), with the noise band."""
    plt = _plt()
    ids = list(range(min(max_trials, len(trials))))
    fig, axes = plt.subplots(6, len(ids), figsize=(4.2 * len(ids), 11), squeeze=False, sharex="col")
    for c, i in enumerate(ids):
        m = wf.win.trial == i
        t = wf.win.tc[m]
        for k, a in enumerate(WRENCH_AXES):
            ax = axes[k, c]
            ax.axhspan(-noise[k], noise[k], color="tab:cyan", alpha=0.25, lw=0)
            ax.plot(t, nominal[m, k], "-", lw=1, color="crimson", label="nominal")
            ax.plot(t, refit[m, k], "-", lw=0.8, color="tab:orange", label="own parameters refitted (held out)")
            ax.plot(t, final[m, k], "-", lw=0.8, color="tab:green", label="with the selected effects (held out)")
            if classes is not None:
                cls = np.asarray(classes)[m]
                for name, col in _CLASS_COLORS.items():
                    sel = cls == name
                    if sel.any():
                        ax.plot(t[sel], np.zeros(sel.sum()), "|", ms=4, color=col)
            ax.tick_params(labelsize=6)
            if c == 0:
                ax.set_ylabel(f"{a} [{_UNITS[k]}]", fontsize=8)
        axes[0, c].set_title(f"trial {trials[i].trial}", fontsize=8)
        axes[-1, c].set_xlabel("t [s]", fontsize=8)
    axes[0, 0].legend(fontsize=6, loc="best")
    fig.suptitle("window-mean residual wrench over time (ticks on 0: manoeuvre)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def manoeuvre_bars(per_class: dict, noise: np.ndarray):
    """RMS residual per axis per manoeuvre, in multiples of the noise level."""
    plt = _plt()
    names = [n for n in MANOEUVRES if per_class.get(n, {}).get("windows", 0) > 0]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    x = np.arange(6)
    width = 0.8 / max(len(names), 1)
    for k, n in enumerate(names):
        vals = [(per_class[n][a] or 0.0) / noise[i] for i, a in enumerate(WRENCH_AXES)]
        ax.bar(x + (k - (len(names) - 1) / 2) * width, vals, width, color=_CLASS_COLORS[n],
               label=f"{n} ({per_class[n]['windows']} windows)")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xticks(x, WRENCH_AXES)
    ax.set_ylabel("residual RMS / noise")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title("where it fails, by manoeuvre (nominal model)", fontsize=10)
    fig.tight_layout()
    return fig


def ranking_bars(ranking: list[dict]):
    """Held-out explained fraction of every candidate with its null threshold."""
    plt = _plt()
    rows = list(reversed(ranking))
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1.2))
    y = np.arange(len(rows))
    frac = [r["explained_fraction"] for r in rows]
    colors = ["tab:green" if r["significant"] else ("tab:gray" if r["identifiable"] else "0.85") for r in rows]
    ax.barh(y, frac, color=colors)
    ax.plot([r["null_threshold"] for r in rows], y, "k|", ms=12, label="null threshold")
    ax.set_yticks(y, [f"{r['effect']} ({r['status']})" for r in rows], fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_xlabel("held-out explained fraction of the residual variance")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("which effect is missing (green: significant)", fontsize=10)
    fig.tight_layout()
    return fig


def before_after(before: dict, after: dict, keys, units, title: str):
    """Bars of held-out errors per axis before and after adding an effect (one panel per metric)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(keys), figsize=(5.5 * len(keys), 3.6), squeeze=False)
    for ax, (key, label, axes_names) in zip(axes[0], keys):
        b, a = before.get(key), after.get(key)
        if not b or not a:
            ax.set_visible(False)
            continue
        x = np.arange(len(axes_names))
        ax.bar(x - 0.2, [b[n] for n in axes_names], 0.4, label="before", color="crimson")
        ax.bar(x + 0.2, [a[n] for n in axes_names], 0.4, label="after", color="tab:green")
        ax.set_xticks(x, axes_names)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def table_heatmaps(vel: np.ndarray, res: np.ndarray, pairs: dict, bins: int = 12):
    """Per wrench axis, the binned mean residual over the two velocity components it depends on most."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 8), squeeze=False)
    for i, a in enumerate(WRENCH_AXES):
        ax = axes[i // 3, i % 3]
        j, k = pairs[a]
        x, y = vel[:, j], vel[:, k]
        ex = np.linspace(x.min(), x.max() + 1e-12, bins + 1)
        ey = np.linspace(y.min(), y.max() + 1e-12, bins + 1)
        s, _, _ = np.histogram2d(x, y, [ex, ey], weights=res[:, i])
        c, _, _ = np.histogram2d(x, y, [ex, ey])
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.where(c > 0, s / c, np.nan)
        lim = np.nanmax(np.abs(m)) if np.isfinite(m).any() else 1.0
        im = ax.pcolormesh(ex, ey, m.T, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="flat")
        fig.colorbar(im, ax=ax, label=f"mean residual {a} [{_UNITS[i]}]")
        ax.set_xlabel(f"{AXES[j]} [{_VUNITS[j]}]")
        ax.set_ylabel(f"{AXES[k]} [{_VUNITS[k]}]")
        ax.set_title(f"{a}: residual over ({AXES[j]}, {AXES[k]})", fontsize=9)
    fig.suptitle("where in velocity space the model's wrench is wrong (binned mean residual)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig
