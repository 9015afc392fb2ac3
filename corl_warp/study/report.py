"""The study's report: ``report.md`` and ``report.html`` with the tables, box plots and path figures.

Tables (every mission metric over the reported segments that were reached, pooled over runs and
seeds; waypoints reached over all reported segments):

- per-cell training: iterations run of the budget, the best validation, whether the plateau rule
  ended it, held-out success on the cell's own training model;
- tank missions per drag model and reward set: waypoints reached, median per-segment tracking
  error, traversal time and control effort;
- the median gains of the SDM over the inertia box (and over linear system ID) in %, per reward set
  and pooled, with hierarchical bootstrap 95% intervals over seeds and runs
  (:mod:`corl_warp.study.stats`), each marked significant or not;
- field missions per drag model; the payload table; success and return on the own model beside
  the same on the plant.
"""

from __future__ import annotations

import html
import json
import re
import shutil
from collections import defaultdict
from pathlib import Path

from ..io.atomic import atomic_write_text
from .mission import METRICS
from .stats import Interval, bootstrap_median, bootstrap_median_gain

__all__ = ["write_report", "markdown_to_html", "collect"]

UNITS = {"mean_cross_track_m": "m", "traversal_time_s": "s", "control_effort_s": "s"}
SHORT = {"mean_cross_track_m": "tracking error", "traversal_time_s": "traversal time",
         "control_effort_s": "control effort"}
ORDER = {"box": 0, "linear": 1, "sdm": 2}
REWARD_ORDER = {"conservative": 0, "balanced": 1, "aggressive": 2, "survey": 3}
#: a cell whose held-out success on its own training model is below this did not learn its task
NOT_LEARNED = 0.10


def _read(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def collect(out: Path, results: list[dict]) -> dict:
    """Per arm (group, drag, reward): seeds -> runs -> reached reported segment values per metric; and
    reached / reported counts."""
    arms: dict = defaultdict(lambda: {"metrics": {k: defaultdict(lambda: defaultdict(list)) for k, _, _ in METRICS},
                                      "reached": 0, "reported": 0, "cells": []})
    for r in results:
        if r.get("status") != "done":
            continue
        c = r["cell"]
        key = (c["group"], c["drag"], c["reward"])
        doc = _read(Path(out) / "cells" / r["name"] / "mission" / "mission.json")
        arm = arms[key]
        arm["cells"].append(r)
        if doc is None:
            continue
        for row in doc["segments"]:
            if not row["reported"]:
                continue
            arm["reported"] += 1
            if not row["reached"]:
                continue
            arm["reached"] += 1
            for k, _, _ in METRICS:
                if row[k] is not None:
                    arm["metrics"][k][c["seed"]][row["run"]].append(row[k])
    return arms


def _nested(arm, key) -> list[list[list[float]]]:
    return [list(runs.values()) for runs in arm["metrics"][key].values()]


def _fmt(x, spec=".3f"):
    return "n/a" if x is None else format(x, spec)


def _pct(x):
    return "n/a" if x is None else f"{100 * x:.0f}%"


def _sorted(keys):
    return sorted(keys, key=lambda k: (ORDER.get(k[1], 9), k[1], REWARD_ORDER.get(k[2], 9)))


def _mean(vals):
    vals = [v for v in vals if v is not None]
    return None if not vals else sum(vals) / len(vals)


def _metric_table(arms, group, lines):
    keys = _sorted([k for k in arms if k[0] == group])
    if not keys:
        return
    lines += ["| drag model | reward | waypoints reached | median tracking error [m] | median traversal time [s] | "
              "median control effort [s] | held-out success, own model | pose success, plant |",
              "|---|---|---|---|---|---|---|---|"]
    for k in keys:
        a = arms[k]
        med = {m: bootstrap_median(_nested(a, m)) for m, _, _ in METRICS}
        own = _mean([c["eval_own"]["success_rate"] for c in a["cells"]])
        plant = _mean([c["eval_plant"]["success_rate"] for c in a["cells"]])
        lines.append(f"| {k[1]} | {k[2]} | {a['reached']}/{a['reported']} | {med['mean_cross_track_m'].text('.3f')} | "
                     f"{med['traversal_time_s'].text('.1f')} | {med['control_effort_s'].text('.1f')} | {_pct(own)} | "
                     f"{_pct(plant)} |")
    lines.append("")
    lines.append("Medians with their bootstrap 95% interval (over seeds and runs); metrics over the reported segments "
                 "that were reached.")
    lines.append("")


def _verdict(iv: Interval) -> str:
    if iv.value is None:
        return "n/a (no reached segments in one arm)"
    if iv.low is None:
        return "no interval"
    return "**significant**" if iv.significant else "not significant (the interval contains 0)"


def _gain_table(arms, base: str, other: str, group: str, lines) -> list[tuple]:
    rewards = sorted({k[2] for k in arms if k[0] == group and k[1] in (base, other)}, key=lambda r: REWARD_ORDER.get(r, 9))
    rows = []
    pairs = [(r, [(group, base, r)], [(group, other, r)]) for r in rewards
             if (group, base, r) in arms and (group, other, r) in arms]
    if len(pairs) > 1:
        pairs.append(("all reward sets pooled", [p[1][0] for p in pairs], [p[2][0] for p in pairs]))
    if not pairs:
        return rows
    lines += [f"| reward | metric | median {base} | median {other} | gain of {other} over {base} [%] (95% interval) | |",
              "|---|---|---|---|---|---|"]
    for label, bkeys, okeys in pairs:
        for m, unit, _ in METRICS:
            bn = [s for k in bkeys for s in _nested(arms[k], m)]
            on = [s for k in okeys for s in _nested(arms[k], m)]
            iv = bootstrap_median_gain(bn, on)
            mb, mo = bootstrap_median(bn).value, bootstrap_median(on).value
            lines.append(f"| {label} | {SHORT[m]} | {_fmt(mb, '.3g')} {unit} | {_fmt(mo, '.3g')} {unit} | "
                         f"{iv.text('+.0f')} | {_verdict(iv)} |")
            rows.append((label, m, iv))
    lines.append("")
    return rows


def _figures(out: Path, arms, lines):
    from .plots import box_plot

    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    for group in ("tank", "field", "payload"):
        keys = [k for k in arms if k[0] == group]
        if not keys:
            continue
        lines.append(f"**{group} missions: per-segment metrics** (boxes over every reached reported segment of every "
                     "run and seed)")
        lines.append("")
        for m, unit, label in METRICS:
            groups = defaultdict(dict)
            for k in _sorted(keys):
                groups[k[2]][k[1]] = [v for s in _nested(arms[k], m) for run in s for v in run]
            p = box_plot(dict(groups), f"{label} [{unit}]", fig_dir / f"{group}_{m}.png", f"{group}: {label}")
            lines.append(f"![{group} {label}](figures/{p.name})")
        lines.append("")
    # one path figure per arm (its first seed)
    lines.append("**Paths on the plant** (seen from above; the first seed of each cell)")
    lines.append("")
    for k in _sorted(arms):
        cells = sorted(arms[k]["cells"], key=lambda c: c["cell"]["seed"])
        if not cells:
            continue
        src = out / "cells" / cells[0]["name"] / "mission" / "paths.png"
        if src.is_file():
            dst = fig_dir / f"paths_{cells[0]['name']}.png"
            shutil.copyfile(src, dst)
            lines.append(f"![{cells[0]['name']}](figures/{dst.name})")
    lines.append("")


def _over_gpus(meta: dict) -> str:
    gpus = meta.get("gpus") or 1
    return f" over {gpus} GPUs" if gpus > 1 and (meta.get("jobs") or 1) > 1 else ""


def write_report(out: str | Path, results: list[dict], meta: dict) -> dict:
    """Write ``report.md``, ``report.html`` and ``results.json`` into ``out``; returns the results data."""
    out = Path(out)
    arms = collect(out, results)
    done = [r for r in results if r.get("status") == "done"]
    failed = [r for r in results if r.get("status") != "done"]
    lines = ["# corl-warp study", ""]
    kind = "quick study (balanced tank cell per drag model, one seed)" if meta.get("quick") else "full study"
    lines += [f"{kind}: {len(done)} cells done, {len(failed)} failed; device {meta.get('device')}, "
              f"{meta.get('jobs')} cell(s) at a time{_over_gpus(meta)}; wall time of this run {meta.get('wall_s_this_run')} s "
              f"(load average {meta.get('load_average')}).",
              f"Every policy was trained on its drag model and flown zero-shot on the plant `{meta.get('plant')}` "
              f"(drag models: {', '.join(f'{k} = `{v}`' for k, v in meta.get('models', {}).items())}).", ""]
    if failed:
        lines += ["## Failed cells", "", "| cell | error |", "|---|---|"]
        lines += [f"| {r['name']} | {r.get('error', '')} |" for r in failed]
        lines += ["", "Re-run the same command to retry them (finished cells are skipped).", ""]

    lines += ["## Training: each cell on its own model's plateau", "",
              "| cell | iterations run (planned, most) | best validation (iteration) | ended by | held-out success, "
              "own model | same, nominal buoyancy | time this run [s] |", "|---|---|---|---|---|---|---|"]
    for r in sorted(done, key=lambda r: r["name"]):
        p, own, nom = r["plateau"], r["eval_own"], r.get("eval_own_nominal")
        lines.append(f"| {r['name']} | {p['iterations_run']} ({p['planned']}, {p['budget']}) | {_pct(p['best_success'])} "
                     f"({p['best_iteration']}) | {p['stopped_by']}{'' if p['plateau'] else ' (no plateau)'} | "
                     f"{_pct(own['success_rate'])} ({own['successes']}/{own['episodes']}) | "
                     f"{_pct(nom['success_rate']) if nom else 'n/a'} | {r.get('seconds_this_run', 'n/a')} |")
    lines += ["", "Validation: held-out episodes of the training model (buoyancy drawn in the training range, a random "
              "stream the evaluations below never use) from the last quarter of the planned iterations on; the "
              "cell's policy is the best validated one. Training ends at the plan if the last validations did not "
              "beat the best before them (a plateau), else it goes on until they do or the most iterations are run. "
              "Held-out success: 0.20 m and 25 deg (survey cells: 0.5 m) held over the last 1 s of a 10 s episode "
              "from a spawn within 5 m.", ""]
    unlearned = [r["name"] for r in sorted(done, key=lambda r: r["name"])
                 if r["eval_own"]["success_rate"] < NOT_LEARNED]
    if unlearned:
        lines += [f"**Did not learn** (held-out success below {NOT_LEARNED:.0%} on their own training model): "
                  f"{', '.join(unlearned)}. Their missions are in the tables below, so a drag model's row there "
                  "measures these training runs as well as the model.", ""]

    gains = []
    if any(k[0] == "tank" for k in arms):
        lines += ["## Tank missions (1.7 m box, last 3 segments) on the plant", ""]
        _metric_table(arms, "tank", lines)
        lines += ["### Median gains of the SDM over the inertia box", "",
                  "Gain = (median of the inertia-box policy - median of the SDM policy) / median of the inertia-box "
                  "policy: positive where the SDM policy tracks closer, arrives sooner, or spends less effort. "
                  "The CORL-AUV paper reports 19% (tracking error), 11% (traversal time) and 31% (control effort) on "
                  "hardware.", ""]
        gains += _gain_table(arms, "box", "sdm", "tank", lines)
        more = []
        if _gain_table(arms, "linear", "sdm", "tank", more):
            lines += ["### Median gains of the SDM over linear system ID", ""] + more
    if any(k[0] == "field" for k in arms):
        lines += ["## Field missions (U-shape, 4 m sides, survey reward) on the plant", ""]
        _metric_table(arms, "field", lines)
        _gain_table(arms, "box", "sdm", "field", lines)
    if any(k[0] == "payload" for k in arms):
        lines += ["## Payload: +0.907 kg at the stern (trained with the doubled buoyancy range)", "",
                  "| drag model | reward (best tank set) | waypoints reached | median tracking error [m] | "
                  "pose success own model + payload | pose success plant + payload |", "|---|---|---|---|---|---|"]
        for k in _sorted([k for k in arms if k[0] == "payload"]):
            a = arms[k]
            own = _mean([c["eval_own_payload"]["success_rate"] for c in a["cells"] if c.get("eval_own_payload")])
            plant = _mean([c["eval_plant"]["success_rate"] for c in a["cells"]])
            lines.append(f"| {k[1]} | {k[2]} | {a['reached']}/{a['reported']} | "
                         f"{bootstrap_median(_nested(a, 'mean_cross_track_m')).text('.3f')} | {_pct(own)} | {_pct(plant)} |")
        lines += ["", "The CORL-AUV paper: on hardware with the payload the SDM policy reached 15/15 waypoints, the "
                  "others 0/15.", ""]

    lines += ["## Does the simulator predict transfer?", "",
              "Held-out pose episodes (spawn within 5 m, 10 s) of each cell's policy on its own training model and on "
              "the plant (payload cells: both with the payload); mean over seeds.", "",
              "| drag model | group | reward | success own model | success plant | return own model | return plant |",
              "|---|---|---|---|---|---|---|"]
    for k in _sorted(arms):
        cells = arms[k]["cells"]
        own_key = "eval_own_payload" if k[0] == "payload" else "eval_own"
        own = [c[own_key] for c in cells if c.get(own_key)]
        pl = [c["eval_plant"] for c in cells]
        lines.append(f"| {k[1]} | {k[0]} | {k[2]} | {_pct(_mean([e['success_rate'] for e in own]))} | "
                     f"{_pct(_mean([e['success_rate'] for e in pl]))} | {_fmt(_mean([e['return_mean'] for e in own]), '.1f')} | "
                     f"{_fmt(_mean([e['return_mean'] for e in pl]), '.1f')} |")
    lines.append("")
    if arms:
        lines += ["## Figures", ""]
        _figures(out, arms, lines)
    lines += ["## Definitions", "",
              "- waypoint reached: tank ||p|| <= 0.20 m and orientation error <= 25 deg, field ||p|| <= 0.5 m, within "
              "the segment's timeout (else not reached, and the mission moves on);",
              "- tracking error: the distance from the line through the segment, time-averaged over the segment;",
              "- traversal time: from the sample that finished the previous segment to the one that finished this;",
              "- control effort: zero-order-hold integral over the segment of the sum over the thrusters of PWM^2;",
              "- bootstrap: seeds resampled, then runs within each seed, segments pooled; 2000 replicates; a "
              "difference is significant when its 95% interval excludes 0.", ""]
    md = "\n".join(lines)
    atomic_write_text(out / "report.md", md)
    atomic_write_text(out / "report.html", markdown_to_html(md, "corl-warp study"))
    data = {"meta": meta, "cells": results,
            "gains": [{"reward": g[0], "metric": g[1], "gain_pct": g[2].value, "low": g[2].low, "high": g[2].high,
                       "significant": g[2].significant} for g in gains]}
    atomic_write_text(out / "results.json", json.dumps(data, indent=1, default=str) + "\n")
    return data


# -- a small Markdown subset to HTML (headings, paragraphs, lists, tables, images, bold, code) ------
def _inline(text: str) -> str:
    t = html.escape(text)
    t = re.sub(r"!\[([^\]]*)\]\(([^)]+)\)", r'<img alt="\1" src="\2" style="max-width:48%">', t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return t


def markdown_to_html(md: str, title: str) -> str:
    """The report's Markdown as a standalone HTML page (the subset the report uses)."""
    out, para, table, in_list = [], [], [], False

    def flush():
        nonlocal para, table, in_list
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para = []
        if table:
            rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in table if not re.match(r"^\|[-| ]+\|$", r)]
            out.append("<table>")
            for i, row in enumerate(rows):
                tag = "th" if i == 0 else "td"
                out.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in row) + "</tr>")
            out.append("</table>")
            table = []
        if in_list:
            out.append("</ul>")
            in_list = False

    for line in md.splitlines():
        if line.startswith("|"):
            if para or in_list:
                flush()
            table.append(line)
            continue
        if table:
            flush()
        if not line.strip():
            flush()
        elif line.startswith("#"):
            flush()
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("- "):
            if para:
                flush()
            if not in_list:
                out.append("<ul>")
                in_list = True
            out.append(f"<li>{_inline(line[2:])}</li>")
        else:
            para.append(line)
    flush()
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;font-size:90%}"
             "th{background:#eee}code{background:#f4f4f4}")
    return (f"<!doctype html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(out) + "\n</body></html>\n")
