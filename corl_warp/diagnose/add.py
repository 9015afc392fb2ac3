"""Add an effect to a model, fit it, and measure the held-out error before and after.

Held-out split (the documented choice): each trial is cut into :data:`ADD_BLOCKS` contiguous
blocks of equal duration; the even blocks (0, 2, ...) are the training set and the odd ones the
test set, so both cover the whole of every trial. The effect is fitted on the training blocks
with :func:`corl_warp.sysid.fit.fit_model`, the model's own drag and added-mass parameters and its
other linear effects refitted with it (``refit=True``):

- a linear effect (:data:`~corl_warp.sysid.regressors.LINEAR_EFFECTS`: linear_drag, quadratic_drag,
  coupled_drag, added_mass, net_buoyancy, cob_offset, thruster_asymmetry) together with those
  parameters by weak-form least squares; where the model already has a current or a thruster lag,
  those are then refitted by multiple shooting and the linear ones once more;
- current or thruster_lag (with the model's other effect of these two) by multiple shooting,
  starting from the diagnosis' estimate, then the drag and added-mass parameters by weak-form
  least squares with the new effect in place;
- when the model then has a current or a thruster lag, all of these together by multiple shooting
  from the estimates so far (at most :data:`JOINT_MAX` coefficients; coupled and polynomial drag
  keep their weak-form values): fitting the two sets in turn stops short of the joint optimum
  when they are correlated (a lag and the added mass both delay the response); then, by the weak
  form the diagnosis scores the model by, a current once more (variable projection,
  :func:`weak_form_nonlinear`) and the linear ones once more. The shooting estimate of a current,
  from noisy starts of 2 s windows, scatters 3-4x more than the weak form's (errors of 0.5 vs
  0.15 mm/s on synthetic logs); left there, it made the next diagnosis find a spurious net
  buoyancy making up for its vertical error. A lag keeps its shooting estimate.

Errors on the test blocks, per axis: velocity RMSE of multiple-shooting predictions over
``horizon`` (:func:`corl_warp.sysid.replay.replay`) and RMS of the window-mean weak-form
residual wrench [N, N m]; both also as one number, the RMS over axes of each axis' error in
units of its noise level (velocity: the sensor noise; residual: the residual's noise level).
The model that is written is fitted the same way on all the data.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError, SimulationDiverged
from ..sysid.regressors import FIT_SPECS, NONLINEAR_EFFECTS, param_array
from ..sysid.replay import AXES, WRENCH_AXES, Trial
from ..sysid.stats import noise_levels
from ..sysid.weakform import WeakForm
from .candidates import NUISANCE, VOCABULARY
from .defaults import ADD_BLOCKS, HORIZON, WINDOW
from ._threads import single_threaded
from .weak import attitude_noise

__all__ = ["AddResult", "split_blocks", "fit_effect", "weak_form_nonlinear", "heldout_errors", "add_effect",
           "resolve_effect"]

MIN_BLOCK = 3.0  # [s] shorter blocks are dropped
JOINT_MAX = 40  # a final joint multiple-shooting fit of every free coefficient when there are at most this many
JOINT_EXCLUDED = ("coupled_drag", "polynomial_drag")  # many coefficients: kept at their weak-form estimates


def split_blocks(trials: Sequence[Trial], blocks: int = ADD_BLOCKS) -> tuple[list[Trial], list[list[tuple]]]:
    """Training sub-trials (the even blocks, named ``TRIAL#k``) and, per trial, the test intervals
    ``(t_lo, t_hi)`` [s] (the odd blocks; see the module docstring). Test errors are computed on the
    whole trials, restricted to those intervals, so that a thruster-lag state keeps its history."""
    train, test = [], []
    for tr in trials:
        edges = np.linspace(tr.t[0], tr.t[-1], blocks + 1)
        intervals = []
        for k in range(blocks):
            lo = int(np.searchsorted(tr.t, edges[k] - 1e-9))
            hi = int(np.searchsorted(tr.t, edges[k + 1] - 1e-9)) if k < blocks - 1 else len(tr.t)
            if hi - lo < 5 or tr.t[hi - 1] - tr.t[lo] < MIN_BLOCK:
                continue
            if k % 2 == 0:
                train.append(Trial(tr.source, f"{tr.trial}#{k}", tr.t[lo:hi], tr.states[lo:hi], tr.cmd[lo:hi],
                                   tr.rows[lo:hi]))
            else:
                intervals.append((float(edges[k]), float(edges[k + 1])))
        test.append(intervals)
    if not train or not any(test):
        raise InputError(f"too short to hold data out: every trial must give blocks of at least {MIN_BLOCK:g} s "
                         f"({blocks} blocks per trial)")
    return train, test


def _in_intervals(t: np.ndarray, intervals) -> np.ndarray:
    m = np.zeros(len(t), dtype=bool)
    for lo, hi in intervals:
        m |= (t >= lo) & (t <= hi)
    return m


def resolve_effect(effect: str, diagnosis=None) -> str:
    """``best`` -> the diagnosis' first significant effect (nothing significant but terms proposed for an
    unexplained residual: ``polynomial_drag``); otherwise check the vocabulary name."""
    proposed = bool(getattr(diagnosis, "unexplained", None) and diagnosis.unexplained.get("terms"))
    if effect == "best" and diagnosis is not None and diagnosis.best is None and proposed:
        return "polynomial_drag"  # nothing in the vocabulary: the terms proposed for the unexplained residual
    if effect == "polynomial_drag" and not proposed and not (diagnosis is not None and diagnosis.model.has(effect)):
        raise InputError("--add polynomial_drag: the diagnosis proposes no terms (its report has no 'unexplained' "
                         "entry with terms)")
    if effect == "best":
        if diagnosis is None or diagnosis.best is None:
            raise InputError("--add best: the diagnosis found no significant effect to add "
                             f"({diagnosis.message if diagnosis is not None else 'no diagnosis'})")
        return diagnosis.best
    if effect not in VOCABULARY:
        raise InputError(f"--add {effect}: not a candidate effect (candidates: {', '.join(VOCABULARY)}, or best)")
    return effect


def _start_model(model, effect: str, diagnosis=None):
    """``model`` with ``effect`` added at the diagnosis' estimate (a starting value for the fit)."""
    if effect == "polynomial_drag" and diagnosis is not None and getattr(diagnosis, "unexplained", None) \
            and diagnosis.unexplained.get("terms"):
        from .unexplained import proposal_values

        return model.with_effect(effect, **proposal_values(diagnosis.unexplained, model))
    if diagnosis is None or model.has(effect):
        return model if model.has(effect) else model.with_effect(effect)
    for r in diagnosis.ranking:
        if r["effect"] == effect and r["status"] == "missing":
            params = dict(r["params"])
            if effect == "thruster_lag":
                params["tau_lag"] = max(float(params["tau_lag"]), 0.02)
            try:
                return model.with_effect(effect, **params)
            except InputError:
                break
    return model.with_effect(effect)


def fit_effect(model, trials: Sequence[Trial], effect: str, *, refit: bool = True, window: float = WINDOW,
               horizon: float | None = HORIZON, device=None, max_nfev: int = 40):
    """Fit ``effect`` (already in ``model``: its current values are the start) and, with ``refit``, the
    model's other fittable parameters (see the module docstring). Returns a FitResult."""
    from ..sysid.fit import fit_model

    nuis = [n for n in NUISANCE if model.has(n) and n != effect] if refit else []
    if refit:  # and the model's other linear effects (a gain, a net buoyancy, ... added before)
        nuis += [e.name for e in model.effects if e.name in FIT_SPECS and FIT_SPECS[e.name].linear
                 and e.name not in NUISANCE and e.name != effect and e.name in VOCABULARY]
    others = [n for n in NONLINEAR_EFFECTS if model.has(n) and n != effect] if refit else []
    spec = "linear_drag.d" if effect == "linear_drag" else effect
    weak = dict(window=window, horizon=horizon, device=device, trials=trials)
    shooting = dict(weak, max_nfev=max_nfev)
    stages = []
    if FIT_SPECS[effect].linear:
        stages.append(fit_model(model, None, [spec, *nuis], **weak))
        if others:
            stages.append(fit_model(stages[-1].model, None, others, **shooting))
            stages.append(fit_model(stages[-1].model, None, [spec, *nuis], **weak))
    else:
        stages.append(fit_model(model, None, [spec, *others], **shooting))
        if nuis:
            stages.append(fit_model(stages[-1].model, None, nuis, **weak))
    joint = [f for f in dict.fromkeys([spec, *nuis, *others]) if f not in JOINT_EXCLUDED]
    if len(stages) > 1 and _scalars(stages[-1].model, joint) <= JOINT_MAX:
        # nonlinear and linear parameters together: the stages above alternate between two correlated sets
        # (a lag and the added mass both delay the response) and stop short of the joint optimum
        stages.append(fit_model(stages[-1].model, None, joint, **shooting))
        # then the weak form, which the diagnosis scores the model by: a current by variable projection
        # (its shooting estimate, from noisy starts of 2 s windows, scatters 3-4x more), the linear ones
        # once more by least squares
        if "current" in joint:
            model_wf, se = weak_form_nonlinear(stages[-1].model, trials, ["current"], window=window, device=device)
            current = _current_params(stages[-1], model_wf, se["current"])
            stages.append(replace(stages[-1], model=model_wf, params=current, warnings=[], collinear=[],
                                  method="weak-form variable projection (current)"))
        lin = [f for f in dict.fromkeys([spec, *nuis]) if FIT_SPECS[f.partition(".")[0]].linear]
        if lin:
            stages.append(fit_model(stages[-1].model, None, lin, **weak))
    last = stages[-1]
    if len(stages) == 1:
        return last
    params = {}
    for st in stages:  # the last estimate of every parameter
        for prm in st.params:
            params[prm.name] = prm
    return replace(last, params=list(params.values()), method=", then ".join(st.method for st in stages),
                   warnings=[w for st in stages for w in st.warnings],
                   collinear=[c for st in stages for c in st.collinear],
                   settings=dict(last.settings, free=list(dict.fromkeys(f for st in stages
                                                                          for f in st.settings["free"]))))


def _current_params(shooting, model_wf, se: np.ndarray) -> list:
    """The current's FittedParams of the ``shooting`` fit, with the weak-form values of ``model_wf`` and
    standard errors ``se`` (95% interval +/- 1.96 se)."""
    from ..sysid.fit import Z95

    v = np.asarray(param_array(model_wf, "current", "v_c"), dtype=float).reshape(-1)
    old = [p for p in shooting.params if p.effect == "current"]
    return [replace(p, value=float(v[p.index[0]]), se=float(se[p.index[0]]),
                    ci_low=float(v[p.index[0]] - Z95 * se[p.index[0]]),
                    ci_high=float(v[p.index[0]] + Z95 * se[p.index[0]])) for p in old]


def weak_form_nonlinear(model, trials: Sequence[Trial], effects: Sequence[str], *, window: float = WINDOW,
                        device=None):
    """(``model`` with its nonlinear effects ``effects`` (current, thruster_lag) set to their weak-form
    estimates, {effect: standard errors}): each fitted by variable projection with the model's linear
    effects (drag, added mass and the other linear vocabulary effects it has) solved for at every step,
    from its present value, by the diagnosis' nonlinear estimator (:func:`.candidates.fit_nonlinear`);
    standard errors cluster-robust, of the linearisation there."""
    from .candidates import build_groups, fit_nonlinear
    from .logs import noise_weights
    from .select import Scorer

    effects = [e for e in effects if model.has(e) and e in NONLINEAR_EFFECTS]
    if not effects:
        return model, {}
    wf = WeakForm(list(trials), window)
    sigma_att = attitude_noise(trials)
    y = wf.residual(model, device=device)
    sigma = noise_weights(wf, model, noise_levels(trials), sigma_att, y=y, device=device)
    linear = [e.name for e in model.effects if e.name in VOCABULARY and FIT_SPECS[e.name].linear]
    groups = build_groups(wf, model, effects=tuple(dict.fromkeys([*linear, *effects])), device=device,
                          sigma_att=sigma_att)
    columns = np.concatenate([groups[n].X for n in linear], axis=2) if linear else np.zeros(y.shape + (0,))
    scorer = Scorer(y, sigma, wf.win)
    out, se = model, {}
    for name in effects:
        g = groups[name]
        theta, _ = fit_nonlinear(g, y, columns, 1.0 / sigma)  # leaves g linearised at theta
        _, cov, _ = scorer.fit([*(groups[n] for n in linear), g])
        se[name] = np.sqrt(np.maximum(np.diag(cov)[-g.size:], 0.0))
        par = FIT_SPECS[name].params[0]
        out = out.with_effect(name, **{par: np.reshape(theta, np.shape(param_array(model, name, par)))})
    return out, se


def _scalars(model, free: Sequence[str]) -> int:
    """The number of scalar coefficients of the free parameters (``EFFECT`` or ``EFFECT.PARAM``) on ``model``."""
    n = 0
    for f in free:
        eff, _, par = f.partition(".")
        n += int(np.size(param_array(model, eff, par or None)))
    return n


def _norm(errors: dict, scale: dict) -> float:
    vals = [(errors[a] / scale[a]) ** 2 for a in errors if errors[a] is not None and scale.get(a)]
    return float(math.sqrt(np.mean(vals))) if vals else float("nan")


def heldout_errors(model, trials: Sequence[Trial], test: list, horizon: float | None, window: float, noise: dict,
                   device=None) -> tuple[dict, object]:
    """Errors of ``model`` on the test intervals ``test`` (per trial, from :func:`split_blocks`) of
    ``trials`` (see the module docstring); and the replay (for plots)."""
    from ..sysid.replay import replay

    out: dict = {}
    rr = None
    try:
        rr = replay(model, None, horizon, trials=trials, device=device)
        rows = rr.rows
        keep = np.zeros(len(rows), dtype=bool)
        for i, tr in enumerate(trials):
            m = ((rows["source"] == tr.source) & (rows["trial"] == tr.trial)).to_numpy()
            keep[m] = _in_intervals(rows["t"].to_numpy()[m], test[i])
        keep &= ~rows["start"].to_numpy()
        err = rows.loc[keep, [f"{a}_pred" for a in AXES]].to_numpy() - rows.loc[keep, list(AXES)].to_numpy()
        out["velocity_rmse"] = {a: float(np.sqrt(np.nanmean(err[:, j] ** 2))) for j, a in enumerate(AXES)}
    except SimulationDiverged as e:
        out["velocity_rmse"] = None
        out["velocity_error"] = str(e)
    wf = WeakForm(trials, window)
    inside = np.zeros(wf.num_windows, dtype=bool)
    for i in range(len(trials)):
        m = wf.win.trial == i
        for lo, hi in test[i]:
            inside[m] |= (wf.win.t0[m] >= lo - 1e-9) & (wf.win.t1[m] <= hi + 1e-9)
    res = (wf.residual(model, device=device) / wf.phi_int[:, None])[inside]
    out["residual_rms"] = {a: float(v) for a, v in zip(WRENCH_AXES, np.sqrt(np.mean(res ** 2, axis=0)))}
    out["windows"] = int(inside.sum())
    out["velocity_error_norm"] = _norm(out["velocity_rmse"], noise["velocity"]) if out["velocity_rmse"] else None
    out["residual_error_norm"] = _norm(out["residual_rms"], noise["residual"])
    return out, rr


@dataclass
class AddResult:
    """An added (or refitted) effect: the fitted model, its fit, and held-out errors before and after."""

    effect: str
    status: str
    fit: object  # FitResult on all the data (its .model is the new model)
    train_fit: object
    before: dict
    after: dict
    noise: dict
    settings: dict
    path: Path | None = None
    replays: dict = field(default_factory=dict)

    @property
    def model(self):
        return self.fit.model

    def improvement(self, key: str = "residual_error_norm") -> float:
        """after / before of a normalised held-out error (below 0.5: the error was at least halved)."""
        b, a = self.before.get(key), self.after.get(key)
        return float(a / b) if a is not None and b else float("nan")

    def to_json(self) -> dict:
        return {"effect": self.effect, "status": self.status, "model_file": str(self.path) if self.path else None,
                "heldout": {"before": self.before, "after": self.after, "noise": self.noise,
                            "ratio_residual": self.improvement("residual_error_norm"),
                            "ratio_velocity": self.improvement("velocity_error_norm")},
                "fit": self.fit.to_json(), "train_fit": self.train_fit.to_json(), "settings": self.settings}

    def summary(self) -> str:
        lines = [f"add {self.effect} ({self.status}): {self.fit.method}"]
        for p in self.fit.params:
            if p.effect == self.effect and (p.identifiable or len(self.fit.params) < 12):
                lines.append(f"  {p.name:<28} {p.value:11.5g}  [{p.ci_low:.5g}, {p.ci_high:.5g}] {p.unit}")
        lines.append("held-out error (odd blocks of every trial), before -> after:")
        vb, va = self.before.get("velocity_rmse"), self.after.get("velocity_rmse")
        if vb and va:
            lines.append("  velocity RMSE  " + "  ".join(f"{a} {vb[a]:.4g}->{va[a]:.4g}" for a in AXES))
        rb, ra = self.before["residual_rms"], self.after["residual_rms"]
        lines.append("  residual RMS   " + "  ".join(f"{a} {rb[a]:.4g}->{ra[a]:.4g}" for a in WRENCH_AXES))
        vn_b = self.before.get("velocity_error_norm") or float("nan")
        vn_a = self.after.get("velocity_error_norm") or float("nan")
        lines.append(f"  in noise units: velocity {vn_b:.3g} -> {vn_a:.3g} "
                     f"(x{self.improvement('velocity_error_norm'):.3f}), residual "
                     f"{self.before['residual_error_norm']:.3g} -> {self.after['residual_error_norm']:.3g} "
                     f"(x{self.improvement('residual_error_norm'):.3f})")
        if self.path:
            lines.append(f"new model: {self.path} (run diagnose again on it)")
        for w in self.fit.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


@single_threaded
def add_effect(model, trials: Sequence[Trial], effect: str, diagnosis=None, *, refit: bool = True,
               window: float = WINDOW, horizon: float | None = HORIZON, blocks: int = ADD_BLOCKS, device=None,
               noise: dict | None = None) -> AddResult:
    """Add ``effect`` (a vocabulary name or ``best``) to ``model``, fit it on the training blocks, measure
    the held-out errors before and after, and fit it on all of ``trials`` (see the module docstring)."""
    from .logs import noise_weights

    effect = resolve_effect(effect, diagnosis)
    status = "present" if model.has(effect) else "missing"
    trials = list(trials)
    train, test = split_blocks(trials, blocks)
    if noise is None:
        wf_all = WeakForm(trials, window)
        s_nu, s_att = noise_levels(trials), attitude_noise(trials)
        sig = noise_weights(wf_all, model, s_nu, s_att, device=device) / np.mean(wf_all.phi_int)
        noise = {"velocity": dict(zip(AXES, map(float, s_nu))), "residual": dict(zip(WRENCH_AXES, map(float, sig)))}
    start = _start_model(model, effect, diagnosis)
    train_fit = fit_effect(start, train, effect, refit=refit, window=window, horizon=horizon, device=device)
    before, rb = heldout_errors(model, trials, test, horizon, window, noise, device)
    after, ra = heldout_errors(train_fit.model, trials, test, horizon, window, noise, device)
    full = fit_effect(start, trials, effect, refit=refit, window=window, horizon=horizon, device=device)
    settings = {"blocks": blocks, "train_blocks": len(train), "test_blocks": sum(len(x) for x in test), "refit": refit,
                "window": window, "horizon": horizon, "param": FIT_SPECS[effect].params[0]}
    return AddResult(effect, status, full, train_fit, before, after, noise, settings,
                     replays={"before": rb, "after": ra})


def write_model(result: AddResult, out_dir: Path, source_model) -> Path:
    """DIR/model_plus_<effect>.toml (and .fit.json beside it), atomically."""
    from ..io.atomic import atomic_write_text

    path = Path(out_dir) / f"model_plus_{result.effect}.toml"
    side = path.with_name(path.stem + ".fit.json")
    m = result.model
    src = source_model.path.name if source_model.path is not None else "model"
    fitted = ", ".join(dict.fromkeys(f"{p.effect}.{p.param}" for p in result.fit.params if p.identifiable))
    m.description = (f"{src} + {result.effect} (corl-warp diagnose --add {result.effect}); fitted: {fitted}; "
                     f"held-out residual error x{result.improvement():.3f}; estimates in {side.name}")
    body = dict(result.fit.to_json(), model=path.name, heldout=result.to_json()["heldout"])
    text = json.dumps(body, indent=2, default=_json_default) + "\n"
    m.to_toml(relative_to=path.resolve().parent)
    atomic_write_text(side, text)
    m.save(path)
    result.path = path
    return path


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
