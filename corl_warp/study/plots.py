"""Figures of missions and studies (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["top_view", "box_plot"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def top_view(flight, path: str | Path, title: str = "") -> Path:
    """The runs' paths seen from above (x, y) against the pattern: legs, waypoints with their arrival
    circles, the start; a run's unreached waypoints are marked where it gave up."""
    plt = _pyplot()
    pat = flight.pattern
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    p = pat.path()
    ax.plot(p[:, 0], p[:, 1], "--", color="0.4", lw=1.2, label="pattern", zorder=1)
    for k, w in enumerate(pat.waypoints):
        ax.add_patch(plt.Circle(w.position[:2], pat.pos_tol, fill=False, color="0.5", lw=0.8, zorder=1))
        ax.annotate(f"{k + 1}", w.position[:2], textcoords="offset points", xytext=(6, 6), fontsize=8, color="0.3")
    ax.plot(*pat.start.position[:2], "ks", ms=6, label="start", zorder=3)
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(1, len(flight.states))))
    for i, (x, res) in enumerate(zip(flight.states, flight.results)):
        if len(x) == 0:
            continue
        reached = sum(s.reached for s in res.segments)
        ax.plot(x[:, 0], x[:, 1], color=colors[i], lw=1.0,
                label=f"run {i}: {reached}/{pat.num_segments} reached", zorder=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title or f"{pat.name} pattern, {len(flight.states)} runs", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def box_plot(groups: dict[str, dict[str, list[float]]], ylabel: str, path: str | Path, title: str = "") -> Path:
    """Box plots of one metric: ``groups[group][series] = values`` (e.g. group = reward set, series =
    drag model); one box per series within each group."""
    plt = _pyplot()
    series = sorted({s for g in groups.values() for s in g}, key=lambda s: list(SERIES_ORDER).index(s)
                    if s in SERIES_ORDER else len(SERIES_ORDER))
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(groups) * max(1, len(series)) / 2), 3.6))
    width = 0.8 / max(1, len(series))
    colors = plt.cm.tab10(np.arange(len(series)))
    for j, s in enumerate(series):
        data, pos = [], []
        for g_i, g in enumerate(groups):
            vals = [v for v in groups[g].get(s, []) if np.isfinite(v)]
            if vals:
                data.append(vals)
                pos.append(g_i + (j - (len(series) - 1) / 2) * width)
        if data:
            b = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False)
            for patch in b["boxes"]:
                patch.set_facecolor(colors[j])
                patch.set_alpha(0.6)
        ax.plot([], [], "s", color=colors[j], alpha=0.6, label=s)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(list(groups))
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


SERIES_ORDER = ("box", "linear", "sdm")
