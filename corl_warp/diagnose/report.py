"""Writing a diagnosis: DIR/report.json, DIR/report.html (self-contained: the figures are embedded
as data URIs) and the PNG figures, all computed in memory first and then written atomically."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from ..sysid.replay import AXES, WRENCH_AXES
from . import plots
from .where import MANOEUVRES

__all__ = ["log_figures", "add_figures", "table_figures", "render_html", "write_outputs", "json_safe",
           "write_log_report", "write_table_report"]


def json_safe(x):
    """Plain JSON values: numpy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    return x


# --------------------------------------------------------------------------- figures

def log_figures(diag) -> dict[str, bytes]:
    """PNG figures of a log diagnosis."""
    from ..sysid.compare import Comparison, traces_figure

    if diag.wf is None or diag.y is None:
        return {}
    wf = diag.wf
    noise = np.array([diag.baseline["noise_rms"][a] for a in WRENCH_AXES])
    nominal = diag.heldout["nominal"]
    out = {
        "residual_vs_velocity.png": plots.png(plots.residual_vs_velocity(
            wf.window_velocity(), nominal, noise, diag.classes,
            "nominal model: window-mean residual wrench against each velocity component and the speed")),
        "residual_time.png": plots.png(plots.residual_time(wf, nominal, diag.heldout["refit"], diag.heldout["final"],
                                                           noise, diag.trials, diag.classes)),
        "manoeuvres.png": plots.png(plots.manoeuvre_bars(diag.where["per_manoeuvre"], noise)),
        "ranking.png": plots.png(plots.ranking_bars(diag.ranking)),
    }
    if diag.replay is not None:
        name = diag.model.path.stem if diag.model.path else "model"
        comp = Comparison({name: diag.replay}, horizon=diag.settings["horizon"])
        out["traces.png"] = plots.png(traces_figure(comp, max_trials=2))
    return out


def add_figures(added, model_name: str = "nominal") -> dict[str, bytes]:
    """Held-out errors before and after adding an effect, and predicted traces of both models."""
    from ..sysid.compare import Comparison, traces_figure

    keys = [("velocity_rmse", "held-out velocity RMSE [m/s, rad/s]", AXES),
            ("residual_rms", "held-out residual RMS [N, N m]", WRENCH_AXES)]
    out = {f"add_{added.effect}.png": plots.png(plots.before_after(
        added.before, added.after, keys, None, f"adding {added.effect}: held-out error before and after"))}
    rb, ra = added.replays.get("before"), added.replays.get("after")
    if rb is not None and ra is not None:
        comp = Comparison({model_name: rb, f"+ {added.effect}": ra}, horizon=added.settings["horizon"])
        out[f"add_{added.effect}_traces.png"] = plots.png(traces_figure(comp, max_trials=2))
    return out


def table_figures(tdiag) -> dict[str, bytes]:
    """Residual against each velocity component and heat maps for a wrench-table diagnosis."""
    res = tdiag.residual
    noise = None
    return {"table_residual_vs_velocity.png": plots.png(plots.residual_vs_velocity(
                tdiag.nu, res, noise, None, "table: model wrench error against each velocity component and the speed",
                max_points=6000)),
            "table_heatmaps.png": plots.png(plots.table_heatmaps(tdiag.nu, res, tdiag.pairs)),
            "ranking.png": plots.png(plots.ranking_bars(tdiag.ranking))}


# --------------------------------------------------------------------------- html

_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right;
font-size:13px}th{background:#f2f2f2}td.l,th.l{text-align:left}.sig{background:#d9f2d9}.verdict{font-size:1.15em;
padding:0.6em;background:#fff6d6;border-left:4px solid #e0b000}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}
code{background:#f4f4f4;padding:1px 4px}"""


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(v) else f"{v:.{digits}g}"
    return html.escape(str(v))


def _table(header, rows, classes=None) -> str:
    out = ["<table><tr>" + "".join(f"<th class='l'>{html.escape(h)}</th>" if k == 0 else f"<th>{html.escape(h)}</th>"
                                   for k, h in enumerate(header)) + "</tr>"]
    for i, r in enumerate(rows):
        cls = f" class='{classes[i]}'" if classes and classes[i] else ""
        out.append(f"<tr{cls}>" + "".join(f"<td class='l'>{_fmt(v)}</td>" if k == 0 else f"<td>{_fmt(v)}</td>"
                                          for k, v in enumerate(r)) + "</tr>")
    return "".join(out) + "</table>"


def _params_text(r: dict) -> str:
    if r["effect"] == "coupled_drag":
        C = np.asarray(r["params"]["C"])
        big = np.argsort(-np.abs(C).reshape(-1))[:4]
        from ..effects.coupled_drag import COUPLED_PAIRS

        parts = [f"C[{WRENCH_AXES[k // 21]},{AXES[COUPLED_PAIRS[k % 21][0]]}{AXES[COUPLED_PAIRS[k % 21][1]]}]="
                 f"{C.reshape(-1)[k]:.3g}" for k in big]
        return "largest: " + ", ".join(parts)
    if r["effect"] == "polynomial_drag":
        from ..effects.polynomial_drag import POLY_TERMS

        c = np.asarray(r["params"]["c"]).reshape(6, -1)
        nz = [(i, k) for i in range(6) for k in range(c.shape[1]) if abs(c[i, k]) > 1e-12]
        return ", ".join(f"{WRENCH_AXES[i]}: {c[i, k]:.3g} {POLY_TERMS[k]}" for i, k in nz) or "no terms"
    out = []
    for k, v in r["params"].items():
        out.append(f"{k} = " + (("[" + ", ".join(f"{x:.4g}" for x in v) + "]") if isinstance(v, list) else f"{v:.4g}"))
    return "; ".join(out)


def _ranking_html(ranking) -> str:
    rows, cls = [], []
    for k, r in enumerate(ranking, 1):
        rows.append([f"{k}. {r['effect']}", r["status"], r["explained_fraction"], r.get("explained_fraction_alone"),
                     r["null_threshold"], r["significant"], r["identifiable"], _params_text(r),
                     "; ".join(r.get("notes", []))])
        cls.append("sig" if r["significant"] else "")
    return _table(["effect", "status", "explained (held out)", "alone", "null threshold", "significant",
                   "identifiable", "fitted parameters", "notes"], rows, cls)


def _img(name: str, data: bytes) -> str:
    return (f"<p><img alt='{html.escape(name)}' src='data:image/png;base64,{base64.b64encode(data).decode()}'>"
            f"<br><small>{html.escape(name)}</small></p>")


def render_html(body: dict, images: dict[str, bytes], summary: str) -> str:
    """A self-contained HTML page of a diagnosis report (``body`` is report.json's content)."""
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>corl-warp diagnose</title>"
             f"<style>{_CSS}</style></head><body>", "<h1>Model diagnosis</h1>",
             f"<p>model <code>{html.escape(str(body.get('model', '')))}</code> "
             f"({html.escape(', '.join(body.get('model_effects', [])))}); "
             f"data: {html.escape(', '.join(map(str, body.get('logs', [body.get('table', '')]))))}</p>",
             f"<p class='verdict'>{html.escape(body.get('message', ''))}</p>"]
    base = body.get("baseline") or {}
    if body.get("kind") == "logs" and base.get("residual_rms"):
        rows = [[a, base["residual_rms"][a], base["residual_rms_refit_heldout"][a],
                 base["residual_rms_final_heldout"][a], base["noise_rms"][a],
                 (body["where"]["per_axis"][a] or {}).get("depends_most_on"),
                 (body["where"]["per_axis"][a] or {}).get("worst_manoeuvre")] for a in WRENCH_AXES]
        parts += ["<h2>Where it fails</h2>", "<p>Window-mean residual wrench [N, N m] of the weak form: the wrench "
                  "the model lacks, averaged over each window.</p>",
                  _table(["axis", "nominal RMS", "own parameters refitted (held out)", "with selected effects "
                          "(held out)", "noise", "depends most on", "worst manoeuvre"], rows)]
        if base.get("velocity_rmse"):
            parts.append(_table(["velocity RMSE"] + list(AXES),
                                [[f"horizon {base.get('horizon')} s"] + [base["velocity_rmse"][a] for a in AXES],
                                 ["sensor noise"] + [base["velocity_noise"][a] for a in AXES]]))
        pm = body["where"]["per_manoeuvre"]
        parts.append(_table(["manoeuvre", "windows"] + list(WRENCH_AXES),
                            [[m, pm[m]["windows"]] + [pm[m][a] for a in WRENCH_AXES] for m in MANOEUVRES]))
        defs = body["where"].get("manoeuvre_definition", {})
        parts.append("<p><small>" + "; ".join(f"<b>{html.escape(k)}</b>: {html.escape(v)}" for k, v in defs.items())
                     + "</small></p>")
    elif body.get("kind") == "table" and base.get("rmse"):
        parts += ["<h2>Where it fails</h2>",
                  _table(["axis", "RMSE nominal", "own parameters refitted (held out)", "with selected effects "
                          "(held out)", "table RMS", "depends most on"],
                         [[a, base["rmse"][a], base["rmse_refit_heldout"][a], base["rmse_final_heldout"][a],
                           base["table_rms"][a], body["where"]["per_axis"][a]["depends_most_on"]]
                          for a in WRENCH_AXES])]
    if body.get("ranking"):
        parts += ["<h2>Which effect is missing</h2>", "<p>Explained fraction: share of the held-out (blocked "
                  "cross-validated) residual energy that the effect removes; significant: above its null threshold "
                  "and selected by forward selection with backward pruning.</p>", _ranking_html(body["ranking"])]
    u = body.get("unexplained")
    if u:
        parts += ["<h2>Unexplained: outside the vocabulary</h2>",
                  f"<p>After the significant effects the held-out residual is {u['residual_to_noise']:.2f} times its "
                  f"noise level (null replicates up to {u['null_residual_to_noise']:.2f}) and structured.</p>",
                  _table(["axis", "x noise", "follows", "binned R2", "largest when"],
                         [[a, p["to_noise"], p["correlates_with"], p["binned_r2"], p["regime"]]
                          for a, p in u["per_axis"].items()])]
        if u["terms"]:
            parts += [f"<p>Proposed terms (sparse regression, held-out explained fraction "
                      f"{u['explained_fraction']:.2f}; tau_i = -c phi(nu_r); add with <code>--add "
                      f"polynomial_drag</code>):</p>",
                      _table(["axis", "term", "c", "se"], [[t["axis"], t["term"], t["coefficient"], t["se"]]
                                                          for t in u["terms"]])]
    added = body.get("added")
    if added:
        b, a = added["heldout"]["before"], added["heldout"]["after"]
        rows = []
        if b.get("velocity_rmse") and a.get("velocity_rmse"):
            rows += [[f"velocity {k}", b["velocity_rmse"][k], a["velocity_rmse"][k]] for k in AXES]
        key = "residual_rms" if "residual_rms" in b else "rmse"
        rows += [[f"residual {k}", b[key][k], a[key][k]] for k in WRENCH_AXES]
        parts += [f"<h2>Added: {html.escape(added['effect'])}</h2>",
                  f"<p>new model: <code>{html.escape(str(added.get('model_file')))}</code></p>",
                  _table(["held-out error", "before", "after"], rows)]
    parts.append("<h2>Figures</h2>")
    parts += [_img(n, d) for n, d in images.items()]
    parts.append("<h2>Summary</h2><pre>" + html.escape(summary) + "</pre></body></html>")
    return "\n".join(parts)


def write_outputs(out_dir, body: dict, images: dict[str, bytes], summary: str) -> list[Path]:
    """Write the figures, report.json and report.html into ``out_dir`` (atomically, each)."""
    from ..io.atomic import atomic_write_files

    body = json_safe(body)
    text = json.dumps(body, indent=2) + "\n"
    page = render_html(body, images, summary)
    return atomic_write_files(out_dir, {**images, "report.json": text, "report.html": page})


def write_log_report(diag, out_dir, added=None) -> list[Path]:
    """Write a log diagnosis (and an :class:`~.add.AddResult`) into ``out_dir``: report.json, report.html,
    figures. The new model itself is written by :func:`~.add.write_model`."""
    body, images, summary = diag.to_json(), log_figures(diag), diag.summary()
    if added is not None:
        body["added"] = added.to_json()
        images.update(add_figures(added, diag.model.path.stem if diag.model.path else "model"))
        summary += "\n" + added.summary()
    return write_outputs(out_dir, body, images, summary)


def write_table_report(tdiag, out_dir, added: dict | None = None) -> list[Path]:
    """Write a wrench-table diagnosis (and the report of :func:`~.table.add_effect_table`) into ``out_dir``."""
    body, summary = tdiag.to_json(), tdiag.summary()
    images = table_figures(tdiag) if tdiag.ranking else {}
    if added is not None:
        body["added"] = added
        b, a = added["heldout"]["before"]["rmse"], added["heldout"]["after"]["rmse"]
        summary += ("\nadd " + added["effect"] + ": held-out wrench RMSE before -> after: "
                    + "  ".join(f"{k} {b[k]:.4g}->{a[k]:.4g}" for k in WRENCH_AXES))
        images[f"add_{added['effect']}.png"] = plots.png(plots.before_after(
            added["heldout"]["before"], added["heldout"]["after"],
            [("rmse", "held-out wrench RMSE [N, N m]", WRENCH_AXES)], None,
            f"adding {added['effect']}: held-out error before and after"))
    return write_outputs(out_dir, body, images, summary)
