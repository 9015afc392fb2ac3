"""Diagnose a model on a hydrodynamic wrench table (CFD or towing tank): where in velocity space its
wrench is wrong and which effect explains the error.

Residual of each row: the table's wrench minus the model's hydrodynamic wrench at that velocity
(:meth:`~corl_warp.simulator.Simulator.hydro_wrench`: every hydrodynamic effect plus the steady
added-mass load -C_A(nu) nu) [N, N m], each axis divided by the table's RMS on that axis (so the
axes count by their relative error). A table's velocities are relative to the water and its
wrench is hydrodynamic, so the candidates are the drag effects and the steady added-mass (Munk)
load; the hydrostatic and thruster effects and the current do not apply.

Scoring is the same as for logs (:mod:`.select`): the model's own linear, quadratic and added-mass
parameters refitted as nuisance, held-out explained fractions from K-fold cross-validation
(rows in random folds, or whole ``case`` groups when the table has that column), forward
selection with backward pruning. The null is a permutation test: the residual rows are shuffled
against the velocities :data:`PERMUTATIONS` times (destroying any dependence on velocity) and a
candidate's threshold is :data:`~.null.NULL_SCALE` times the largest explained fraction it
reaches there, and at least :data:`~.null.MIN_FRACTION`.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..effects.fitting import Motion
from ..errors import InputError
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS
from ..sysid.regressors import FIT_SPECS, effect_regressors, param_array, param_labels
from ..sysid.replay import AXES, WRENCH_AXES
from .candidates import NUISANCE, Group
from .defaults import FOLDS, PERMUTATIONS
from .logs import Diagnosis, ranking_rows, summary_head
from .null import MIN_FRACTION, NULL_SCALE
from .select import CANDIDATE_COND_LIMIT, Scorer, Selection, present_shares, round_one_scores, select_effects
from ._threads import single_threaded
from .where import dependence, per_group_rms

__all__ = ["TABLE_CANDIDATES", "NOT_APPLICABLE", "MIN_ROWS", "CLEAN_RELATIVE", "TableDiagnosis",
           "diagnose_table", "table_groups", "model_table_wrench", "add_effect_table"]

TABLE_CANDIDATES = ("quadratic_drag", "linear_drag", "added_mass", "coupled_drag")
NOT_APPLICABLE = {
    "current": "a table's velocities are relative to the water",
    "net_buoyancy": "hydrostatic: not part of a hydrodynamic wrench table",
    "cob_offset": "hydrostatic: not part of a hydrodynamic wrench table",
    "thruster_lag": "thrusters are not part of a wrench table",
    "thruster_asymmetry": "thrusters are not part of a wrench table",
    "thruster_gain": "thrusters are not part of a wrench table",
}
MIN_ROWS = 30  # fewer rows: too few to tell
CLEAN_RELATIVE = 0.02  # residual RMS below this fraction of the table's RMS on every axis: the model is right


def model_table_wrench(model, nu: np.ndarray, device=None, batch: int = 8192) -> np.ndarray:
    """(n, 6) the model's hydrodynamic wrench [N, N m] at body velocities ``nu`` (n, 6), in chunks."""
    from ..simulator import Simulator

    n = len(nu)
    W = max(1, min(n, batch))
    sim = Simulator(model, num_worlds=W, device=device, check_every=0)
    out = np.empty((n, 6))
    for a in range(0, n, W):
        b = min(a + W, n)
        chunk = np.zeros((W, 6))
        chunk[: b - a] = nu[a:b]
        out[a:b] = sim.hydro_wrench(chunk)[: b - a]
    return out


def table_groups(model, nu: np.ndarray, effects=TABLE_CANDIDATES) -> dict[str, Group]:
    """Groups (rows as 'windows', :class:`.candidates.Group`) of the table candidates at velocities ``nu``."""
    motion = Motion(model.vehicle, nu, nu, np.broadcast_to(np.eye(3), (len(nu), 3, 3)))  # level, in still water
    out = {}
    for eff in dict.fromkeys([*NUISANCE, *effects]):
        present = model.has(eff)
        par = FIT_SPECS[eff].params[0]
        base = param_array(model, eff, par).reshape(-1)
        X = effect_regressors(eff, par, motion).transpose(0, 2, 1)
        if eff == "added_mass":  # steady: only the Munk load -C_A(nu) nu
            X = -X
        g = Group(eff, "present" if present else "missing", par, param_labels(eff, par), base,
                  np.ascontiguousarray(X))
        if eff == "linear_drag" and present and not np.array_equal(param_array(model, eff, "d_pos"),
                                                                   param_array(model, eff, "d_neg")):
            g.notes.append("the model's linear drag differs by direction; refitted as symmetric deltas")
        out[eff] = g
    return out


def _folds(n: int, folds: int, seed: int, case: np.ndarray | None):
    rng = np.random.default_rng(seed)
    if case is not None and len(np.unique(case)) >= folds:
        ids = np.unique(case)
        assign = dict(zip(ids, rng.permutation(len(ids)) % folds))
        fold = np.array([assign[c] for c in case])
    else:
        fold = rng.permutation(n) % folds
    return [(fold != f, fold == f) for f in range(folds)]


@dataclass
class TableDiagnosis(Diagnosis):
    """The outcome of :func:`diagnose_table`."""

    source: str = ""
    nu: np.ndarray | None = None
    table: np.ndarray | None = None
    residual: np.ndarray | None = None
    scale: np.ndarray | None = None
    pairs: dict = field(default_factory=dict)
    selection: Selection | None = None
    groups: dict = field(default_factory=dict)
    nuisance: list = field(default_factory=list)
    scorer: Scorer | None = None
    null: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        m = self.model
        return {"kind": "table", "model": str(m.path) if m.path else "", "model_effects": m.effect_names,
                "table": self.source, "logs": [self.source], "verdict": self.verdict, "message": self.message,
                "ranking": self.ranking, "baseline": self.baseline, "where": self.where,
                "not_applicable": NOT_APPLICABLE, "null": self.null, "settings": self.settings,
                "selection": None if self.selection is None else {"selected": self.selection.selected,
                                                                   "history": self.selection.history}}

    def summary(self) -> str:
        def axis_line(j, a, b, w):
            return (f"  {a}  {b['rmse'][a]:9.4g} | {b['rmse_refit_heldout'][a]:9.4g} | {b['table_rms'][a]:9.4g}"
                    f"  ({100 * b['rmse'][a] / max(b['table_rms'][a], 1e-300):.1f}% of the table; depends most "
                    f"on {w['depends_most_on']} (binned R2 {w['binned_r2']:.2f}); heat map over "
                    f"({', '.join(w['heatmap'])}))")

        lines = summary_head(self, f"table {self.source} ({self.settings['rows']} rows)", not self.ranking,
                             "wrench RMSE (nominal | own parameters refitted, held out | table RMS)", axis_line)
        if not self.ranking:
            return "\n".join(lines)
        lines.append(f"candidates (held-out explained fraction; permutation null, {self.settings['permutations']} "
                     f"shuffles):")
        for k, r in enumerate(self.ranking, 1):
            tag = "SIGNIFICANT" if r["significant"] else "-"
            lines.append(f"  {k:2d}. {r['effect']:<15} {r['status']:<8} {r['explained_fraction']:7.3f}  threshold "
                         f"{r['null_threshold']:.3f}  {tag}")
        lines.append("not applicable to a wrench table: " + ", ".join(NOT_APPLICABLE))
        lines.append(f"verdict: {self.message}")
        return "\n".join(lines)


@single_threaded
def diagnose_table(model, table, *, folds: int = FOLDS, permutations: int = PERMUTATIONS, seed: int = 0,
                   effects=TABLE_CANDIDATES, device=None) -> TableDiagnosis:
    """Diagnose ``model`` (HydroModel or model file) on a wrench table (path or DataFrame)."""
    from ..io.tables import read_wrench_table, validate_wrench_table
    from ..model import HydroModel, load_model
    if not isinstance(model, HydroModel):
        model = load_model(model)
    for e in effects:
        if e not in TABLE_CANDIDATES:
            raise InputError(f"effect '{e}' cannot be diagnosed on a wrench table (table candidates: "
                             f"{', '.join(TABLE_CANDIDATES)}; {e}: {NOT_APPLICABLE.get(e, 'not a candidate')})")
    if isinstance(table, pd.DataFrame):
        source = str(table.attrs.get("source", "<DataFrame>"))
        df = validate_wrench_table(table, source=source)
    else:
        source = str(table)
        df = read_wrench_table(table)
    nu = df[list(VELOCITY_COLUMNS)].to_numpy(np.float64)
    ref = df[list(WRENCH_COLUMNS)].to_numpy(np.float64)
    n = len(df)
    settings = {"rows": n, "folds": folds, "permutations": permutations, "seed": seed, "candidates": list(effects),
                "min_rows": MIN_ROWS}
    if n < MIN_ROWS:
        return TableDiagnosis(model, "too_short", f"too few rows to tell: {n} (need at least {MIN_ROWS})",
                              [], {"rows": n}, {}, settings, source=source)
    pred = model_table_wrench(model, nu, device)
    res = ref - pred
    scale = np.sqrt(np.mean(ref ** 2, axis=0))
    scale = np.maximum(scale, 1e-9 * max(float(scale.max()), 1e-300))
    groups = table_groups(model, nu, effects)
    nuisance = [groups.pop(k) for k in NUISANCE if k in groups and model.has(k)]
    for k in list(groups):
        if k not in effects:
            groups.pop(k)
    case = df["case"].astype(str).to_numpy() if "case" in df.columns else None
    scorer = Scorer(res, scale, None, fold_masks=_folds(n, folds, seed, case))
    rng = np.random.default_rng(seed + 1)
    null_scores: dict[str, list[float]] = {k: [] for k in groups}
    null_present: dict[str, list[float]] = {g.effect: [] for g in nuisance}
    for _ in range(permutations):
        perm = scorer.with_target(res[rng.permutation(n)])
        _, sc = round_one_scores(perm, nuisance, groups)
        for k, v in sc.items():
            null_scores[k].append(float(v))
        for k, v in present_shares(perm, nuisance, []).items():
            null_present[k].append(float(v))
    thr = {k: float(max(MIN_FRACTION, NULL_SCALE * max(v, default=0.0))) for k, v in null_scores.items()}
    pthr = {k: float(max(MIN_FRACTION, NULL_SCALE * max(v, default=0.0))) for k, v in null_present.items()}
    # in a table every candidate is allowed: rank-deficient groups get the minimum-norm estimate (e.g. equal
    # rotational added masses have no steady load, so only their differences are seen)
    cond = {k: scorer.condition([*nuisance, g]) for k, g in groups.items()}
    allowed = {k: bool(np.any(np.abs(g.X) > 0)) for k, g in groups.items()}
    for k, g in groups.items():
        if not cond[k] < CANDIDATE_COND_LIMIT and allowed[k]:
            g.notes.append(f"partly collinear (condition number {cond[k]:.3g}): minimum-norm estimate")
    sel = select_effects(scorer, nuisance, groups, thr, allowed)

    ranking = ranking_rows(scorer, nuisance, groups, sel, SimpleNamespace(thresholds=thr, present_thresholds=pthr),
                       allowed, cond)
    for r in ranking:
        r["notes"] = [x for x in r["notes"] if not x.startswith("inconclusive")]
    d = TableDiagnosis(model, "", "", ranking, {}, {}, settings, source=source, nu=nu, table=ref, residual=res,
                       scale=scale, selection=sel, groups=groups, nuisance=nuisance, scorer=scorer,
                       null={"permutations": permutations, "thresholds": thr, "present_thresholds": pthr,
                             "null_explained_fraction": null_scores, "null_present_share": null_present})
    _table_baseline(d, df)
    d.verdict, d.message = _table_verdict(d)
    return d


def _best_pair(nu: np.ndarray, r: np.ndarray, bins: int = 6) -> tuple[int, int]:
    best, pair = -1.0, (0, 1)
    var = float(np.var(r))
    if var <= 0:
        return pair
    for j, k in itertools.combinations(range(6), 2):
        if np.ptp(nu[:, j]) <= 0 or np.ptp(nu[:, k]) <= 0:
            continue
        ex = np.quantile(nu[:, j], np.linspace(0, 1, bins + 1))
        ey = np.quantile(nu[:, k], np.linspace(0, 1, bins + 1))
        ix = np.clip(np.searchsorted(ex, nu[:, j], side="right") - 1, 0, bins - 1)
        iy = np.clip(np.searchsorted(ey, nu[:, k], side="right") - 1, 0, bins - 1)
        cell = ix * bins + iy
        s = np.bincount(cell, r, bins * bins)
        c = np.bincount(cell, None, bins * bins)
        mean = np.where(c > 0, s / np.maximum(c, 1), 0.0)
        r2 = 1.0 - np.mean((r - mean[cell]) ** 2) / var
        if r2 > best:
            best, pair = r2, (j, k)
    return pair


def _table_baseline(d: TableDiagnosis, df: pd.DataFrame) -> None:
    sc, sel = d.scorer, d.selection
    scale = d.scale
    refit = sc.heldout(d.nuisance) * scale
    final = sc.heldout([*d.nuisance, *(d.groups[s] for s in sel.selected)]) * scale
    rms = lambda a: {k: float(v) for k, v in zip(WRENCH_AXES, np.sqrt(np.mean(a ** 2, axis=0)))}  # noqa: E731
    d.baseline = {"rows": len(df), "rmse": rms(d.residual), "rmse_refit_heldout": rms(refit),
                  "rmse_final_heldout": rms(final), "table_rms": dict(zip(WRENCH_AXES, map(float, scale))),
                  "units": dict(zip(WRENCH_AXES, ("N",) * 3 + ("N m",) * 3))}
    dep = dependence(d.nu, d.residual)
    per_axis = {}
    for i, a in enumerate(WRENCH_AXES):
        key = max(dep[a], key=dep[a].get)
        d.pairs[a] = _best_pair(d.nu, d.residual[:, i])
        per_axis[a] = {"rmse": d.baseline["rmse"][a], "depends_most_on": key, "binned_r2": float(dep[a][key]),
                       "heatmap": [AXES[d.pairs[a][0]], AXES[d.pairs[a][1]]]}
    where = {"per_axis": per_axis, "dependence_r2": dep}
    if "kind" in df.columns:
        kinds = df["kind"].astype(str).to_numpy()
        where["per_kind"] = per_group_rms(d.residual, kinds, sorted(set(kinds)))
    d.where = where


def _table_verdict(d: TableDiagnosis) -> tuple[str, str]:
    sig = [r for r in d.ranking if r["significant"]]
    missing = [r for r in sig if r["status"] == "missing" or r["selected_order"]]
    if missing:
        fr = ", ".join(format(r["explained_fraction"], ".2f") for r in missing)
        return "missing", (f"missing: {', '.join(r['effect'] for r in missing)} (held-out explained fraction {fr}); "
                           f"add the first with --add {missing[0]['effect']}")
    if sig:
        return "parameters", (f"the parameters of {', '.join(r['effect'] for r in sig)} look wrong; refit with "
                              f"--add {sig[0]['effect']}")
    rel = max(d.baseline["rmse"][a] / d.baseline["table_rms"][a] for a in WRENCH_AXES)
    if rel <= CLEAN_RELATIVE:
        return "clean", (f"the model reproduces the table (largest relative RMSE {rel:.2%}): nothing is missing")
    return "unexplained", (f"the model's wrench is off (largest relative RMSE {rel:.1%}) but no candidate explains the "
                           f"error beyond chance: a shape outside the vocabulary")


@single_threaded
def add_effect_table(d: TableDiagnosis, effect: str, refit: bool = True):
    """Add (or refit) ``effect`` with the table's weighted least squares; returns (new model, report dict)."""
    from ..model import HydroModel
    from .add import resolve_effect
    from .null import apply_nuisance

    if effect == "best":
        if d.best is None:
            raise InputError(f"--add best: the diagnosis found no significant effect to add ({d.message})")
        effect = d.best
    elif effect in NOT_APPLICABLE:
        raise InputError(f"--add {effect}: {NOT_APPLICABLE[effect]}")
    else:
        resolve_effect(effect)
    nuis = [g for g in d.nuisance if g.effect != effect] if refit else []
    if effect in d.groups:
        g = d.groups[effect]
    else:
        g = next(h for h in d.nuisance if h.effect == effect)
    coef, cov, _ = d.scorer.fit([*nuis, g])
    model = apply_nuisance(d.model, nuis, coef[:sum(h.size for h in nuis)])
    vals = g.values(coef[sum(h.size for h in nuis):])
    if not model.has(effect):
        model = model.with_effect(effect)
    e = model.effect(effect)
    name = g.param_key
    p = e.param(name)
    vals = np.clip(vals, p.lo, p.hi).reshape(p.shape)
    if effect == "linear_drag":
        e.set("d_pos", vals)
        e.set("d_neg", vals)
    else:
        e.set(name, vals)
    model = HydroModel(model.vehicle, model.effects, d.model.path, d.model.description)
    scale = d.scale
    after_res = d.scorer.heldout([*nuis, g]) * scale
    rms = lambda a: {k: float(v) for k, v in zip(WRENCH_AXES, np.sqrt(np.mean(a ** 2, axis=0)))}  # noqa: E731
    before = {"rmse": d.baseline["rmse"]}
    after = {"rmse": rms(after_res)}
    nb = float(np.sqrt(np.mean((d.residual / scale) ** 2)))
    na = float(np.sqrt(np.mean((after_res / scale) ** 2)))
    before["relative_error_norm"], after["relative_error_norm"] = nb, na
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))[sum(h.size for h in nuis):]
    report = {"effect": effect, "status": g.status, "params": {name: vals.tolist()},
              "estimates": [{"name": lab, "value": float(v), "se": float(s)}
                            for lab, v, s in zip(g.labels, vals.reshape(-1), se)] if g.size <= 12 else [],
              "heldout": {"before": before, "after": after, "ratio": na / nb if nb > 0 else None},
              "refit": [h.effect for h in nuis]}
    return model, report
