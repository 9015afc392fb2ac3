"""Diagnose a model on trajectory logs: where it fails, and which effect of the vocabulary is missing.

Pipeline (docs/diagnosis.md, "How it decides"):

1. the weak-form residual y of the model on every window (:mod:`corl_warp.sysid.weakform`), each axis divided by
   its noise level, measured by re-running the residual on the log with extra white noise at
   the estimated sensor levels (noise injection: y is nearly linear in the measurement noise);
2. one group of columns per candidate effect (:mod:`.candidates`); the model's own drag and
   added-mass parameters refitted as nuisance columns;
3. blocked cross-validated forward selection with backward pruning (:mod:`.select`), each
   candidate's explained fraction of the held-out residual energy compared with its null
   threshold from a parametric bootstrap of the refitted model (:mod:`.null`);
4. the report: per-axis baseline errors, where the residual is large (:mod:`.where`), the
   ranking, and a verdict: ``missing`` (effects found), ``parameters`` (a present effect's
   parameters look wrong), ``clean`` (the model explains the data to within the noise),
   ``unexplained`` (residual above the noise that no candidate explains) or ``too_short``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import InputError, SimulationDiverged
from ..io.logs import DEFAULT_MAX_GAP
from ..sysid.replay import AXES, WRENCH_AXES, Trial, load_trials
from .candidates import NUISANCE, VOCABULARY, Group, build_groups
from ..sysid.stats import noise_levels
from ..sysid.weakform import WeakForm
from .defaults import FOLDS, HORIZON, NULL_REPLICATES, WINDOW
from .null import NullCalibration, apply_nuisance, calibrate
from .select import CANDIDATE_COND_LIMIT, Scorer, Selection, select_effects
from ._threads import single_threaded
from .unexplained import find_unexplained
from .weak import attitude_noise, perturb_states
from .where import MANOEUVRES, dependence, manoeuvres, per_group_rms

__all__ = ["MIN_WINDOWS", "GAIN_OFF", "gains_off", "Diagnosis", "LogDiagnosis", "diagnose_logs", "noise_weights", "ranking_rows",
           "summary_head"]

MIN_WINDOWS = 20  # fewer weak-form windows than this (about 10 s of data): too short to tell
INCONCLUSIVE = 0.5  # a null threshold above this: the data cannot tell for that candidate
GAIN_OFF = 0.05  # a thruster gain this far from 1 (and beyond 3 standard errors) is named as off
CLEAN_MARGIN = 1.15  # residual/noise ratio within this factor of the null's largest: "within the noise"
NOISE_SEED = 20240611
_UNITS = ("N",) * 3 + ("N m",) * 3
_VUNITS = ("m/s",) * 3 + ("rad/s",) * 3


def noise_weights(wf: WeakForm, model, sigma_nu: np.ndarray, sigma_att: float, seed: int = NOISE_SEED,
                  y: np.ndarray | None = None, device=None) -> np.ndarray:
    """(6,) noise level of each axis of the weak-form residual [N s, N m s], by noise injection."""
    y = wf.residual(model, device=device) if y is None else y
    rng = np.random.default_rng(seed)
    yn = wf.residual(model, perturb_states(wf.states, rng, sigma_nu, sigma_att), device)
    s = np.sqrt(np.mean((yn - y) ** 2, axis=0))
    return np.maximum(s, 1e-9 * max(float(s.max()), 1e-300))


@dataclass
class Diagnosis:
    """What a diagnosis finds, on logs or a table: the ``verdict`` (``missing``, ``parameters``, ``clean``,
    ``unexplained``, ``too_short``) and its ``message``, the ``ranking`` of the candidates (report.json's
    rows), the ``baseline`` errors, ``where`` the model fails, and the ``settings``."""

    model: object
    verdict: str
    message: str
    ranking: list[dict]
    baseline: dict
    where: dict
    settings: dict

    @property
    def significant(self) -> list[str]:
        return [r["effect"] for r in self.ranking if r["significant"]]

    @property
    def best(self) -> str | None:
        """The one ``--add best`` adds: the first significant missing effect of the ranking, else the first
        significant present one (its parameters look wrong), or None."""
        missing = [r["effect"] for r in self.ranking if r["significant"] and r["status"] == "missing"]
        s = missing or self.significant
        return s[0] if s else None


@dataclass
class LogDiagnosis(Diagnosis):
    """The outcome of :func:`diagnose_logs` (``to_json`` is report.json's body)."""

    trials: list[Trial] = field(default_factory=list)
    wf: WeakForm | None = None
    y: np.ndarray | None = None
    sigma: np.ndarray | None = None
    classes: np.ndarray | None = None
    selection: Selection | None = None
    null: NullCalibration | None = None
    groups: dict = field(default_factory=dict)
    nuisance: list = field(default_factory=list)
    replay: object = None
    heldout: dict = field(default_factory=dict)  # (Nw, 6) held-out window-mean residuals [N, N m]
    #: what the significant effects leave, structured and far above the noise (:mod:`.unexplained`); {}: nothing
    unexplained: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        m = self.model
        return {"kind": "logs", "model": str(m.path) if m.path else "", "model_effects": m.effect_names,
                "logs": list(dict.fromkeys(tr.source for tr in self.trials)), "verdict": self.verdict,
                "message": self.message, "ranking": self.ranking, "unexplained": self.unexplained,
                "baseline": self.baseline, "where": self.where,
                "selection": _selection_json(self.selection), "null": self.null.to_json() if self.null else None,
                "settings": self.settings}

    def summary(self) -> str:
        return _summary(self)


def _selection_json(sel: Selection | None):
    if sel is None:
        return None
    return {"selected": sel.selected, "energy_nominal": sel.energy_nominal, "energy_refit": sel.energy_refit,
            "energy_final": sel.energy_final, "history": sel.history}


def _rms(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.nanmean(a ** 2, axis=0))


def _axis_dict(values, axes=WRENCH_AXES) -> dict:
    return {a: (None if v is None or not np.isfinite(v) else float(v)) for a, v in zip(axes, values)}


@single_threaded
def diagnose_logs(model, logs: Sequence | None = None, *, window: float = WINDOW, folds: int = FOLDS,
                  replicates: int = NULL_REPLICATES, seed: int = 0, horizon: float | None = HORIZON,
                  effects: Sequence[str] = VOCABULARY, device=None, max_gap: float = DEFAULT_MAX_GAP,
                  trials: Sequence[Trial] | None = None, velocity_errors: bool = True) -> LogDiagnosis:
    """Diagnose ``model`` (HydroModel or model file) on ``logs`` (paths or DataFrames) or ``trials``.

    ``window`` [s] weak-form window; ``folds`` cross-validation blocks per trial; ``replicates``
    null replicates; ``horizon`` [s] of the velocity errors (replay); ``effects`` the candidates.
    """
    from ..model import HydroModel, load_model

    if not isinstance(model, HydroModel):
        model = load_model(model)
    for e in effects:
        if e not in VOCABULARY:
            raise InputError(f"unknown candidate effect '{e}' (candidates: {', '.join(VOCABULARY)})")
    if trials is None:
        if not logs:
            raise InputError("no logs given")
        trials = load_trials(logs, model.vehicle.num_thrusters, max_gap,
                             vehicle_name=f"vehicle {model.vehicle.path.name}")
    trials = list(trials)
    duration = float(sum(tr.t[-1] - tr.t[0] for tr in trials))
    settings = {"window": window, "folds": folds, "replicates": replicates, "seed": seed, "horizon": horizon,
                "candidates": list(effects), "min_windows": MIN_WINDOWS}
    try:
        wf = WeakForm(trials, window)
        n_windows = wf.num_windows
    except InputError:
        wf, n_windows = None, 0
    settings.update(windows=n_windows, duration=duration, trials=len(trials))
    if n_windows < MIN_WINDOWS:
        msg = (f"too short to tell: {duration:.1f} s of data in {len(trials)} trial(s) give {n_windows} windows of "
               f"{window:g} s; the diagnosis needs at least {MIN_WINDOWS} (about {MIN_WINDOWS * window / 2:.0f} s)")
        return LogDiagnosis(model, "too_short", msg, [], {"windows": n_windows, "duration": duration}, {},
                            settings, trials=trials, wf=wf)

    sigma_nu, sigma_att = noise_levels(trials), attitude_noise(trials)
    y = wf.residual(model, device=device)
    sigma = noise_weights(wf, model, sigma_nu, sigma_att, y=y, device=device)
    groups = build_groups(wf, model, effects=tuple(dict.fromkeys([*NUISANCE, *effects])), device=device,
                          sigma_att=sigma_att)
    nuisance = [groups.pop(n) for n in NUISANCE if n in groups and model.has(n)]
    for n in NUISANCE:  # a nuisance effect the model lacks is a candidate only if asked for
        if n in groups and n not in effects:
            groups.pop(n)
    scorer = Scorer(y, sigma, wf.win, folds)
    coef_n, _, _ = scorer.fit(nuisance)
    null_model = apply_nuisance(model, nuisance, coef_n)
    null = calibrate(wf, null_model, sigma, sigma_nu, sigma_att, replicates, seed, device, tuple(groups) +
                     tuple(g.effect for g in nuisance), folds)
    allowed, cond = {}, {}
    for name, g in groups.items():
        cond[name] = scorer.condition([*nuisance, g]) if not g.nonlinear else float("nan")
        blocked = any(n.startswith(("not identifiable", "no reverse", "the model has no", "no terms selected"))
                      for n in g.notes)
        allowed[name] = not blocked and (g.nonlinear or name == "coupled_drag" or cond[name] < CANDIDATE_COND_LIMIT)
    sel = select_effects(scorer, nuisance, groups, null.thresholds, allowed)
    for name, g in groups.items():
        if g.nonlinear:
            cond[name] = scorer.condition([*nuisance, g])
            if name not in sel.selected and not (cond[name] < CANDIDATE_COND_LIMIT):
                allowed[name] = False
    classes = manoeuvres(wf, model.vehicle)
    ranking = ranking_rows(scorer, nuisance, groups, sel, null, allowed, cond)
    diag = LogDiagnosis(model, "", "", ranking, {}, {}, settings, trials=trials, wf=wf, y=y, sigma=sigma,
                        classes=classes, selection=sel, null=null, groups=groups, nuisance=nuisance)
    _baseline_and_where(diag, scorer, sigma_nu, sigma_att, horizon, device, velocity_errors)
    _within_noise(diag)
    diag.unexplained = find_unexplained(diag, scorer)
    _outside_vocabulary(diag)
    diag.verdict, diag.message = _verdict(diag)
    caveats = [f"{r['effect']}: {n}" for r in diag.ranking for n in r["notes"]
               if n.startswith(("not identifiable", "no known force", "no reverse", "the model has no", "no roll"))]
    if caveats:
        diag.message += " (cannot tell from these data: " + "; ".join(caveats) + ")"
    return diag


def _within_noise(diag: LogDiagnosis) -> None:
    """A present effect whose refit is detectable while the residual is already at the noise level of the
    null replicates: its parameters are fine for practical purposes; it is not flagged (only noted)."""
    null_max = max(diag.null.noise_ratio) if diag.null.noise_ratio else 1.0
    if diag.baseline["residual_to_noise_nominal"] > CLEAN_MARGIN * null_max:
        return
    _unflag_present(diag, "more of the held-out residual, but the residual is already at the noise level: optional")


def _outside_vocabulary(diag: LogDiagnosis) -> None:
    """With a residual outside the vocabulary and no missing effect, a present effect whose refit takes part of
    it is not flagged: its parameters moved towards the unexplained shape, not to a value the data support."""
    if not diag.unexplained or any(r["significant"] and r["status"] == "missing" for r in diag.ranking):
        return
    _unflag_present(diag, "of the held-out residual, but a residual outside the vocabulary remains (see "
                    "unexplained): not claimed")


def _unflag_present(diag: LogDiagnosis, why: str) -> None:
    """Every significant present effect made not significant, with the note 'a refit removes X% <why>'."""
    for r in diag.ranking:
        if r["significant"] and r["status"] == "present":
            r["significant"] = False
            r["selected_order"] = None
            r["notes"] = [n.replace("; they look wrong", "") for n in r["notes"]]
            r["notes"].append(f"a refit removes {r['explained_fraction']:.0%} {why}")
    _sort_ranking(diag.ranking)


def _estimates(g: Group, coef: np.ndarray, cov: np.ndarray) -> tuple[dict, list[dict]]:
    from ..effects import EFFECTS

    vals = g.values(coef)
    p = EFFECTS[g.effect].param(g.param_key)
    vals = np.clip(vals, p.lo, p.hi)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0)) if cov.size else np.full(len(vals), np.nan)
    if g.param == "d_pos+d_neg":
        params = {"d_pos": vals[:6].tolist(), "d_neg": vals[6:].tolist()}
    elif g.effect == "coupled_drag":
        params = {"C": vals.reshape(6, 21).tolist()}
    elif g.effect == "polynomial_drag":
        params = {"c": vals.reshape(6, -1).tolist()}
    elif len(vals) == 1:
        params = {g.param: float(vals[0])}
    else:
        params = {g.param: vals.tolist()}
    est = [{"name": lab, "value": float(v), "se": float(s), "ci95": [float(v - 1.96 * s), float(v + 1.96 * s)]}
           for lab, v, s in zip(g.labels, vals, se)]
    return params, est


def _fit_group(scorer: Scorer, context: list[Group], g: Group):
    coef, cov, _ = scorer.fit([*context, g])
    k = sum(h.size for h in context)
    return coef[k:k + g.size], cov[k:k + g.size, k:k + g.size]


def gains_off(estimates: list[dict]) -> list[dict]:
    """The thrusters whose estimated ``thruster_gain`` departs from 1 by more than :data:`GAIN_OFF` and
    3 standard errors: ``[{thruster (index, as in the log's cmdK), gain, se}]``, worst first."""
    out = []
    for j, e in enumerate(estimates):
        se = e["se"] if np.isfinite(e["se"]) else 0.0
        if abs(e["value"] - 1.0) > max(GAIN_OFF, 3.0 * se):
            out.append({"thruster": j, "gain": e["value"], "se": e["se"]})
    return sorted(out, key=lambda o: -abs(o["gain"] - 1.0))


def ranking_rows(scorer, nuisance, groups, sel: Selection, null: NullCalibration, allowed, cond) -> list[dict]:
    """The ranking (report.json's rows): every candidate group with its held-out explained fraction given
    the selection, estimates and notes, then the nuisance effects with their unique shares; selected
    effects first, in selection order. ``null`` has ``thresholds`` and ``present_thresholds``."""
    selected = [groups[s] for s in sel.selected]
    rows = []
    for name, g in groups.items():
        context = [*nuisance, *(h for h in selected if h is not g)]
        coef, cov = _fit_group(scorer, context, g)
        params, est = _estimates(g, coef, cov)
        thr = null.thresholds.get(name, 0.0)
        notes = list(g.notes)
        if not allowed.get(name, True) and not any(n.startswith(("not identifiable", "no terms selected"))
                                                   for n in notes):
            notes.append(f"not identifiable from these data (condition number {cond.get(name, float('inf')):.3g} "
                         f"with the model's own parameters)")
        if thr > INCONCLUSIVE:
            notes.append(f"inconclusive: noise alone explains up to {thr / 1.5:.0%} with this candidate")
        if name == "thruster_gain":
            off = gains_off(est)
            if off:
                notes.append("; ".join(f"thruster {o['thruster']}: gain {o['gain']:.2f}" for o in off))
        rows.append({"effect": name, "status": g.status,
                     "explained_fraction": float(np.clip(sel.conditional.get(name, 0.0), 0.0, 1.0)),
                     "explained_fraction_alone": float(np.clip(sel.alone.get(name, 0.0), 0.0, 1.0)),
                     "significant": name in sel.selected, "null_threshold": thr,
                     "selected_order": sel.selected.index(name) + 1 if name in sel.selected else None,
                     "identifiable": bool(allowed.get(name, True)), "condition_number": _finite(cond.get(name)),
                     "params": params, "estimates": est if g.size <= 12 else [], "notes": notes})
    coef_all, cov_all, _ = scorer.fit([*nuisance, *selected])
    k = 0
    for g in nuisance:
        share = float(sel.present.get(g.effect, 0.0))
        thr = null.present_thresholds.get(g.effect, 0.0)
        params, est = _estimates(g, coef_all[k:k + g.size], cov_all[k:k + g.size, k:k + g.size])
        k += g.size
        sig = share > thr and share >= 0.05
        rows.append({"effect": g.effect, "status": "present", "explained_fraction": float(np.clip(share, 0.0, 1.0)),
                     "explained_fraction_alone": None, "significant": bool(sig), "null_threshold": thr,
                     "selected_order": None, "identifiable": True, "condition_number": None, "params": params,
                     "estimates": est, "notes": ["the model's own parameters, refitted as nuisance"
                                                 + ("; they look wrong" if sig else "")]})
    # selected effects in selection order, then other significant ones, then the rest by how close they come
    # to their null threshold
    _sort_ranking(rows)
    return rows


def _sort_ranking(rows: list[dict]) -> None:
    rows.sort(key=lambda r: (0 if r["selected_order"] else (1 if r["significant"] else 2), r["selected_order"] or 0,
                             -r["explained_fraction"] / max(r["null_threshold"], 1e-12)))


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _baseline_and_where(diag: LogDiagnosis, scorer: Scorer, sigma_nu, sigma_att, horizon, device, velocity_errors):
    wf, y, sigma = diag.wf, diag.y, diag.sigma
    sel = diag.selection
    to_force = sigma[None, :] / wf.phi_int[:, None]
    nominal = y / wf.phi_int[:, None]
    refit = scorer.heldout(diag.nuisance) * to_force
    selected = [diag.groups[s] for s in sel.selected]
    final = scorer.heldout([*diag.nuisance, *selected]) * to_force
    diag.heldout = {"nominal": nominal, "refit": refit, "final": final}
    noise = sigma / np.mean(wf.phi_int)
    n_eq = scorer.num_equations
    base = {
        "windows": wf.num_windows, "duration": diag.settings["duration"], "window": wf.window,
        "residual_rms": _axis_dict(_rms(nominal)), "residual_rms_refit_heldout": _axis_dict(_rms(refit)),
        "residual_rms_final_heldout": _axis_dict(_rms(final)), "noise_rms": _axis_dict(noise),
        "residual_to_noise_nominal": math.sqrt(sel.energy_nominal / n_eq),
        "residual_to_noise": math.sqrt(sel.energy_refit / n_eq),
        "residual_to_noise_final": math.sqrt(sel.energy_final / n_eq),
        "null_residual_to_noise": diag.null.noise_ratio,
        "velocity_noise": _axis_dict(sigma_nu, AXES), "attitude_noise": float(sigma_att),
        "units": {"residual": dict(zip(WRENCH_AXES, _UNITS)), "velocity": dict(zip(AXES, _VUNITS))},
    }
    if velocity_errors:
        from ..sysid.replay import replay

        try:
            rr = replay(diag.model, None, horizon, trials=diag.trials, device=device)
            diag.replay = rr
            base["velocity_rmse"] = rr.velocity_rmse()
            base["horizon"] = horizon
        except SimulationDiverged as e:
            base["velocity_rmse"] = None
            base["velocity_error"] = str(e)
    diag.baseline = base
    vel = wf.window_velocity()
    dep = dependence(vel, nominal)
    per_trial = {}
    for i, tr in enumerate(diag.trials):
        m = wf.win.trial == i
        if m.any():
            per_trial[f"{tr.source}:{tr.trial}"] = {"windows": int(m.sum()),
                                                   **_axis_dict(_rms(nominal[m]))}
    worst = {}
    for j, a in enumerate(WRENCH_AXES):
        d = dep[a]
        key = max(d, key=d.get)
        cls = per_group_rms(nominal, diag.classes, MANOEUVRES)
        by = {c: v[a] for c, v in cls.items() if v[a] is not None and v["windows"] >= 3}
        worst[a] = {"rms": float(_rms(nominal)[j]), "to_noise": float(_rms(nominal)[j] / noise[j]),
                    "depends_most_on": key, "binned_r2": float(d[key]),
                    "worst_manoeuvre": max(by, key=by.get) if by else None}
    diag.where = {"per_axis": worst, "dependence_r2": dep, "per_trial": per_trial,
                  "per_manoeuvre": per_group_rms(nominal, diag.classes, MANOEUVRES),
                  "per_manoeuvre_refit_heldout": per_group_rms(refit, diag.classes, MANOEUVRES),
                  "manoeuvre_definition": {"coasting": "every command inside the dead band",
                                           "turning": "window-mean |(p, q, r)| >= 0.2 rad/s",
                                           "accelerating": "a command changes by > 0.05 within the window",
                                           "steady": "otherwise"}}


def _verdict(diag: LogDiagnosis) -> tuple[str, str]:
    null, base = diag.null, diag.baseline
    ratio = base["residual_to_noise"]
    null_max = max(null.noise_ratio) if null.noise_ratio else 1.0
    missing = [r for r in diag.ranking if r["significant"] and r["status"] == "missing"]
    wrong = [r for r in diag.ranking if r["significant"] and r["status"] == "present"]
    left = _unexplained_text(diag.unexplained)
    if missing:
        names = ", ".join(r["effect"] + (f" ({_gain_note(r)})" if _gain_note(r) else "") for r in missing)
        fr = ", ".join(format(r["explained_fraction"], ".2f") for r in missing)
        return "missing", (f"missing: {names} (held-out explained fraction {fr}); "
                           f"add the first with --add {missing[0]['effect']}"
                           + ("; beyond them a structured residual remains (see unexplained; it may be theirs, seen "
                              "through one another: diagnose again after adding)" if left else ""))
    if wrong:
        names = ", ".join(r["effect"] for r in wrong)
        fr = ", ".join(format(r["explained_fraction"], ".0%") for r in wrong)
        return "parameters", (f"nothing is missing, but the parameters of {names} look wrong (refitting them removes "
                              f"{fr} of the held-out residual); "
                              f"refit with --add {wrong[0]['effect']}")
    if left:
        return "unexplained", f"no vocabulary effect explains the residual: {left}"
    if all(r["null_threshold"] > INCONCLUSIVE for r in diag.ranking if r["status"] == "missing") and diag.ranking:
        return "too_short", ("too short to tell: noise alone explains more than half of the residual with every "
                             "candidate; record longer or more varied trials")
    if ratio <= CLEAN_MARGIN * null_max:
        return "clean", (f"the model explains these data to within the noise (residual/noise {ratio:.2f}, "
                         f"null replicates up to {null_max:.2f}): nothing is missing")
    return "unexplained", (f"the residual is {ratio:.1f}x the noise (null up to {null_max:.2f}) but no candidate "
                           f"effect explains it significantly: an effect outside the vocabulary, or a log problem "
                           f"(clock offset, sensor misalignment)")


def _unexplained_text(u: dict) -> str:
    """One sentence of the ``unexplained`` entry, or "" when it is empty."""
    if not u:
        return ""
    where = "; ".join(f"{a} {p['to_noise']:.1f}x noise, follows {p['correlates_with']} (binned R2 "
                      f"{p['binned_r2']:.2f}), largest when {p['regime']}" for a, p in u["per_axis"].items())
    text = (f"a structured residual outside the vocabulary remains ({u['residual_to_noise']:.1f}x the noise, null up "
            f"to {u['null_residual_to_noise']:.2f}: {where})")
    if u["terms"]:
        terms = ", ".join(f"{t['axis']}: {t['term']}" for t in u["terms"])
        text += (f"; sparse regression proposes {terms} (held-out explained fraction {u['explained_fraction']:.2f}); "
                 f"add them with --add polynomial_drag")
    else:
        text += "; no polynomial of the velocity explains it held out (look at the signal it follows)"
    return text


def _gain_note(row: dict) -> str:
    """The thrusters a ``thruster_gain`` row names as off ("thruster 3: gain 0.52; ..."), else ""."""
    if row["effect"] != "thruster_gain":
        return ""
    return next((n for n in row["notes"] if n.startswith("thruster ")), "")


def summary_head(diag, data: str, short: bool, where: str, axis_line) -> list[str]:
    """The first lines of a diagnosis' summary: the model and the ``data``; unless ``short`` (then the
    verdict follows), where it fails: the ``where`` heading and ``axis_line(j, axis, baseline, per_axis)``
    for every wrench axis."""
    m = diag.model
    lines = [f"diagnose: model {m.path.name if m.path else 'model'} ({', '.join(m.effect_names)}) on {data}"]
    if short:
        return lines + [f"verdict: {diag.message}"]
    lines.append(f"where it fails: {where}")
    return lines + [axis_line(j, a, diag.baseline, diag.where["per_axis"][a]) for j, a in enumerate(WRENCH_AXES)]


def _summary(d: LogDiagnosis) -> str:
    def axis_line(j, a, b, w):
        return (f"  {a}  {b['residual_rms'][a]:9.4g} | {b['residual_rms_refit_heldout'][a]:9.4g} | "
                f"{b['noise_rms'][a]:8.3g} {_UNITS[j]:<4} ({w['to_noise']:.1f}x noise; depends most on "
                f"{w['depends_most_on']}, binned R2 {w['binned_r2']:.2f}; worst when {w['worst_manoeuvre']})")

    short = d.verdict == "too_short" and not d.ranking
    lines = summary_head(d, f"{len(d.trials)} trial(s), {d.settings['duration']:.1f} s, "
                            f"{d.settings.get('windows', 0)} windows of {d.settings['window']:g} s", short,
                         "window-mean residual RMS (nominal | own parameters refitted, held out | noise)", axis_line)
    if short:
        return "\n".join(lines)
    b = d.baseline
    if b.get("velocity_rmse"):
        lines.append(f"velocity RMSE (horizon {b['horizon']:g} s): " + "  ".join(
            f"{a} {b['velocity_rmse'][a]:.4g}" for a in AXES) + "  [m/s, rad/s]")
    lines.append(f"candidates (held-out explained fraction of the residual variance; significance against "
                 f"{d.null.replicates} null replicates):")
    for k, r in enumerate(d.ranking, 1):
        tag = "SIGNIFICANT" if r["significant"] else "-"
        alone = "" if r["explained_fraction_alone"] is None else f" (alone {r['explained_fraction_alone']:.3f})"
        par = _short_params(r)
        lines.append(f"  {k:2d}. {r['effect']:<19} {r['status']:<8} {r['explained_fraction']:7.3f}{alone:<15} "
                     f"threshold {r['null_threshold']:.3f}  {tag:<11} {par}")
    u = d.unexplained
    if u:
        lines.append(f"unexplained (outside the vocabulary: structured, {u['residual_to_noise']:.1f}x the noise after "
                     f"the significant effects, null up to {u['null_residual_to_noise']:.2f}):")
        for a, p in u["per_axis"].items():
            lines.append(f"  {a}  {p['to_noise']:5.1f}x noise; follows {p['correlates_with']} (binned R2 "
                         f"{p['binned_r2']:.2f}); largest when {p['regime']}")
        if u["terms"]:
            lines.append(f"  proposed terms (tau_i = -c phi(nu_r); held-out explained fraction "
                         f"{u['explained_fraction']:.2f}): " + ", ".join(f"{t['axis']}: c = {t['coefficient']:.4g} x "
                                                                          f"{t['term']}" for t in u["terms"]))
    lines.append(f"verdict: {d.message}")
    return "\n".join(lines)


def _short_params(r: dict) -> str:
    if r["effect"] == "coupled_drag":
        C = np.asarray(r["params"]["C"])
        return f"C: {int(np.sum(np.abs(C) > 1e-9))} coefficients, max |C| {np.abs(C).max():.3g}"
    if r["effect"] == "polynomial_drag":
        c = np.asarray(r["params"]["c"])
        return f"c: {int(np.sum(np.abs(c) > 1e-12))} terms, max |c| {np.abs(c).max():.3g}"
    parts = []
    for k, v in r["params"].items():
        if isinstance(v, list):
            parts.append(f"{k} = [" + ", ".join(f"{x:.4g}" for x in v) + "]")
        else:
            parts.append(f"{k} = {v:.4g}")
    return "; ".join(parts)
