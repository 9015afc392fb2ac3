"""What the significant effects leave: a residual still structured and far above the noise, where it
lies, and terms proposed for it by sparse regression (docs/diagnosis.md, "Outside the vocabulary").

After the selection (:mod:`.select`), the held-out residual of the model with its own parameters
refitted and the selected effects added is compared with the noise: per axis, in units of the
residual's noise level, against :data:`MARGIN` times the null replicates' largest residual/noise
ratio (what the simulator's own discretisation and the noise leave). Where it is above, the report
says

- which axes (``axes``, with their residual/noise ratio);
- where: the signal each axis' residual depends on most (binned R^2 against the window-mean body
  velocities, the speed, the position relative to the trial's start, the depth, roll, pitch and
  heading) and the manoeuvre in which it is largest (``per_axis``);
- proposed terms: a sparse regression (PySINDy's sequentially thresholded least squares, ``STLSQ``)
  on those axes (and the others above :data:`PROPOSE_MARGIN` times the null) over a library of candidate terms, the 18 monomials of the relative velocity of
  :data:`~corl_warp.effects.polynomial_drag.POLY_TERMS` (x, x|x|, x^3 of u, v, w, p, q, r) on each
  wrench axis, integrated by the weak form exactly like a vocabulary effect's columns, after the
  columns of the model's own parameters and the selected effects are projected out (so a term the
  model already has, e.g. x|x| on its own axis with quadratic drag present, is not proposed again),
  first with each axis' own velocity component only (a drag law; kept when it explains at least
  :data:`OWN_ENOUGH` held out), else over the whole library;
  their held-out explained fraction under the same cross-validation as every candidate
  (``explained_fraction``) and their coefficients, as ``polynomial_drag`` would take them
  (``--add polynomial_drag`` adds them; :func:`proposal_values`). Terms that explain less than
  :data:`PROPOSAL_MIN` held out are not proposed (``terms`` empty; ``rejected_proposal`` keeps them):
  the residual is then structured in something else than the velocity (the signal of ``per_axis``).

The entry is raised only when the residual is structured: some signal explains at least
:data:`STRUCTURE_R2` of an axis' residual, or the proposed terms at least :data:`PROPOSAL_MIN` of
it held out. It names no vocabulary effect: the proposal is a polynomial of the velocity, whatever
the cause (a tether, wall effects, a drag law outside the vocabulary, a log problem).
"""

from __future__ import annotations

import math

import numpy as np

from ..effects.polynomial_drag import POLY_TERMS, poly_features
from ..sysid.replay import WRENCH_AXES
from .candidates import Group
from .where import MANOEUVRES, binned_r2

__all__ = ["MARGIN", "PROPOSE_MARGIN", "STRUCTURE_R2", "PROPOSAL_MIN", "STLSQ_NOISE", "STLSQ_RELATIVE", "find_unexplained",
           "proposal_values"]

MARGIN = 1.5  # an axis' held-out residual/noise above this times the null's largest: far above the noise
OWN_ENOUGH = 0.5  # the own-axis terms explaining this share held out are proposed without cross terms
FULL_GAIN = 0.05  # ... else the whole library's terms, when they explain this much more held out
PROPOSE_MARGIN = 1.15  # terms are proposed on the axes above this times the null's largest (not only the far ones)
STRUCTURE_R2 = 0.2  # binned R^2 of an axis' residual against a signal from which it is "structured"
PROPOSAL_MIN = 0.1  # held-out share of the residual the proposed terms must explain to count as structure
STLSQ_NOISE = 4.0  # STLSQ threshold: a term's unit-norm coefficient at least this many noise units ...
STLSQ_RELATIVE = 0.1  # ... and this share of the largest least-squares coefficient
MAX_TERMS = 12  # at most this many terms proposed (the largest)
SPAN_MIN = 0.05  # a library column keeping less than this share of its norm off the model's columns: not new


def _signals(wf) -> dict[str, np.ndarray]:
    """Window means of the signals a residual may depend on."""
    vel = wf.window_velocity()
    out = {a: vel[:, j] for j, a in enumerate(("u", "v", "w", "p", "q", "r"))}
    out["speed"] = np.linalg.norm(vel[:, :3], axis=1)
    pos = wf.states[:, :3].copy()
    for i in range(len(wf.trials)):  # relative to each trial's start
        sl = slice(wf.offsets[i], wf.offsets[i + 1])
        pos[sl] -= pos[wf.offsets[i]]
    mp = wf.mean(pos)
    for j, a in enumerate(("x", "y", "z")):
        out[f"position {a}"] = mp[:, j]
    out["depth"] = -wf.mean(wf.states[:, 2:3])[:, 0]
    R = wf.R
    att = np.stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]), -np.arcsin(np.clip(R[:, 2, 0], -1, 1)),
                    np.arctan2(R[:, 1, 0], R[:, 0, 0])], axis=1)
    ma = wf.mean(att)
    for j, a in enumerate(("roll", "pitch", "heading")):
        out[a] = ma[:, j]
    return out


def _stlsq(A: np.ndarray, b: np.ndarray, threshold: float) -> np.ndarray:
    """Sparse coefficients of b ~ A x by PySINDy's STLSQ (columns of A at unit norm)."""
    from pysindy.optimizers import STLSQ

    import warnings

    opt = STLSQ(threshold=threshold, alpha=1e-6, max_iter=20)
    with warnings.catch_warnings():  # "eliminated all coefficients" is an answer here: nothing to propose
        warnings.simplefilter("ignore", UserWarning)
        opt.fit(A, b.reshape(-1, 1))
    return np.asarray(opt.coef_, dtype=np.float64).reshape(-1)


def find_unexplained(diag, scorer) -> dict:
    """The ``unexplained`` entry of report.json (see the module docstring), or {} when nothing is left."""
    wf, null = diag.wf, diag.null
    design = [*diag.nuisance, *(diag.groups[s] for s in diag.selection.selected)]
    null_max = max(null.noise_ratio) if null.noise_ratio else 1.0
    held = scorer.heldout(design)  # (Nw, 6) in noise units
    ratio = np.sqrt(np.nanmean(held ** 2, axis=0))
    limit = MARGIN * null_max
    axes = [j for j in range(6) if ratio[j] > limit]
    if not axes:
        return {}
    # where: the signal each axis' residual follows, the manoeuvre where it is largest
    signals = _signals(wf)
    per_axis = {}
    best_r2 = 0.0
    for j in axes:
        r2 = {k: binned_r2(x, held[:, j])[0] for k, x in signals.items()}
        key = max(r2, key=r2.get)
        best_r2 = max(best_r2, r2[key])
        rms = {c: float(np.sqrt(np.mean(held[diag.classes == c, j] ** 2))) for c in MANOEUVRES
               if np.sum(diag.classes == c) >= 3}
        per_axis[WRENCH_AXES[j]] = {"to_noise": float(ratio[j]), "correlates_with": key, "binned_r2": float(r2[key]),
                                    "regime": max(rms, key=rms.get) if rms else None,
                                    "dependence_r2": {k: float(v) for k, v in r2.items()}}
    near = [j for j in range(6) if ratio[j] > PROPOSE_MARGIN * null_max]  # axes the terms may act on
    # each axis' own velocity first (a drag law), the whole library when that does not do
    terms, frac, group = _propose(diag, scorer, design, near, own=True)
    if frac < OWN_ENOUGH:
        full = _propose(diag, scorer, design, near, own=False)
        if full[1] > frac + FULL_GAIN:
            terms, frac, group = full
    structured = best_r2 >= STRUCTURE_R2 or frac >= PROPOSAL_MIN
    if not structured:
        return {}
    best_fit = None
    if frac < PROPOSAL_MIN:  # the library does not predict it held out: propose nothing
        best_fit = {"terms": terms, "explained_fraction": float(frac)}
        terms = []
    return {"axes": [WRENCH_AXES[j] for j in axes], "residual_to_noise": float(math.sqrt(np.nanmean(held ** 2))),
            "null_residual_to_noise": float(null_max), "margin": MARGIN, "per_axis": per_axis,
            "terms": terms, "explained_fraction": float(frac) if terms else 0.0, "rejected_proposal": best_fit,
            "method": "PySINDy STLSQ over the weak-form columns of the polynomial library, the model's own and the "
                      "selected effects' columns projected out; explained fraction held out (blocked CV)",
            "library": list(POLY_TERMS), "add": "--add polynomial_drag" if terms else None}


def _propose(diag, scorer, design, axes, own: bool = False) -> tuple[list[dict], float, Group | None]:
    """(terms, held-out explained fraction, their group) of the sparse regression, terms on ``axes`` only
    (with ``own``: each axis' terms of its own velocity component only)."""
    wf = diag.wf
    motion = wf.motion(diag.model)
    cols = wf.integrate(-poly_features(motion.nu_r))  # (Nw, K) per unit coefficient, on any one axis
    K = cols.shape[1]
    Nw = wf.num_windows
    z, D = scorer.weighted_design(design)  # weighted target and design (Nw, 6), (Nw, 6, P)
    coef, _, r = scorer.fit(design)
    A = np.zeros((Nw, 6, 6 * K))
    for a in range(6):
        A[:, a, a * K:(a + 1) * K] = cols * scorer.w[a]
    A = A.reshape(Nw * 6, 6 * K)
    Dm = D.reshape(Nw * 6, -1)
    if Dm.shape[1]:
        Q, Rr = np.linalg.qr(Dm)
        keep = np.abs(np.diag(Rr)) > 1e-10 * max(np.abs(np.diag(Rr)).max(), 1e-300)
        Q = Q[:, keep]
        Ap = A - Q @ (Q.T @ A)
        rp = r.reshape(-1) - Q @ (Q.T @ r.reshape(-1))
    else:
        Ap, rp = A, r.reshape(-1)
    n0 = np.linalg.norm(A, axis=0)
    n1 = np.linalg.norm(Ap, axis=0)
    on_axes = np.zeros(6 * K, dtype=bool)
    for a in axes:
        if own:
            on_axes[a * K + 3 * a:a * K + 3 * a + 3] = True
        else:
            on_axes[a * K:(a + 1) * K] = True
    new = on_axes & (n0 > 0) & (n1 > SPAN_MIN * np.maximum(n0, 1e-300))
    if not new.any():
        return [], 0.0, None
    An = Ap[:, new] / n1[new]
    beta_ls, *_ = np.linalg.lstsq(An, rp, rcond=None)
    thr = max(STLSQ_NOISE, STLSQ_RELATIVE * float(np.abs(beta_ls).max()))
    beta = _stlsq(An, rp, thr)
    idx = np.flatnonzero(new)[np.abs(beta) > 0]
    if len(idx) > MAX_TERMS:
        idx = idx[np.argsort(-np.abs(beta[np.abs(beta) > 0]))[:MAX_TERMS]]
    if len(idx) == 0:
        return [], 0.0, None
    X = np.zeros((Nw, 6, len(idx)))
    labels = []
    for s, q in enumerate(idx):
        a, k = divmod(int(q), K)
        X[:, a, s] = cols[:, k]
        labels.append(f"polynomial_drag.c[{WRENCH_AXES[a]},{POLY_TERMS[k]}]")
    g = Group("polynomial_drag", "missing", "c", labels, np.zeros(len(idx)), X)
    e_final = scorer.energy(design)
    frac = max(0.0, (e_final - scorer.energy([*design, g])) / max(e_final, 1e-300))
    c_all, cov, _ = scorer.fit([*design, g])
    P = sum(h.size for h in design)
    c_g = c_all[P:]
    se = np.sqrt(np.maximum(np.diag(cov)[P:], 0.0))
    terms = []
    for s, q in enumerate(idx):
        a, k = divmod(int(q), K)
        terms.append({"axis": WRENCH_AXES[a], "term": POLY_TERMS[k], "row": a, "column": k,
                      "coefficient": float(c_g[s]), "se": float(se[s])})
    terms.sort(key=lambda t: (t["row"], t["column"]))
    return terms, frac, g


def proposal_values(unexplained: dict, model=None) -> dict:
    """``polynomial_drag`` parameters (``c``, ``mask``, 6 x 18) of the proposed terms, joined to the terms of
    ``model``'s own polynomial_drag when it has one."""
    c = np.zeros((6, len(POLY_TERMS)))
    mask = np.zeros_like(c)
    e = model.effect("polynomial_drag") if model is not None else None
    if e is not None:
        c = np.array(e.values["c"][0], dtype=np.float64)
        mask = np.array(e.values["mask"][0], dtype=np.float64)
    for t in unexplained.get("terms", []):
        c[t["row"], t["column"]] = t["coefficient"]
        mask[t["row"], t["column"]] = 1.0
    return {"c": c.tolist(), "mask": mask.tolist()}
