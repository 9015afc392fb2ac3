"""Held-out scoring of candidate effects and their selection (docs/diagnosis.md, "How it decides", 3).

The weak-form residual y (Nw windows x 6 axes) is divided per axis by its noise level
sigma (so every equation has unit noise variance). Groups of columns are fitted by least
squares; their score is the reduction of the *held-out* residual energy under blocked
cross-validation within trials: each trial's windows are cut into ``folds`` contiguous blocks;
block k of trial i is in the test set of fold (k + i) mod ``folds`` (rotated, so that the starts
of all trials, e.g. the fast ends of coast-downs, are not held out together), and the windows
next to a test block (which overlap it by half a window) are left out of that fold's training set. Leave-one-trial-out is not used: with
single-axis trials it extrapolates the nuisance refit badly.

Selection: the present model's own parameters (:data:`.candidates.NUISANCE`) are always
refitted, unpenalised. Forward selection then adds, one at a time, the candidate that removes
the largest share of the remaining held-out energy, if that share exceeds the candidate's
null threshold (:mod:`.null`), is at least :data:`ADD_MIN_REMAINING` of the remaining and
:data:`ADD_MIN_INITIAL` of the initial energy. A candidate within :data:`TIE` of the best with
fewer parameters is preferred (parsimony: e.g. ``added_mass`` over ``coupled_drag``, whose
products contain the steady Munk term). Backward pruning then drops a selected effect whose
unique share has fallen below :data:`DROP_MIN_INITIAL` of the initial energy (a proxy kept by
greedy selection alone).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..sysid.weakform import Windows
from .candidates import Group, fit_nonlinear
from .defaults import FOLDS

__all__ = ["CANDIDATE_COND_LIMIT", "MAX_CHOSEN", "choose_columns", "ADD_MIN_REMAINING", "ADD_MIN_INITIAL", "DROP_MIN_INITIAL", "TIE", "make_folds",
           "Scorer", "Selection", "select_effects", "round_one_scores"]

#: condition number of the column-scaled design [nuisance, candidate] above which the candidate's columns
#: are numerically rank-deficient given the nuisance: on logs it is not selected (not identifiable from
#: the data), on a wrench table its estimate is the minimum-norm one. Scores are held-out predictions,
#: which tolerate a far worse conditioning than reported parameter values (the fit's ESTIMATE_COND_LIMIT).
CANDIDATE_COND_LIMIT = 1.0e6
ADD_MIN_REMAINING = 0.05  # a selected effect removes at least this share of the remaining held-out energy
ADD_MIN_INITIAL = 0.01  # ... and at least this share of the initial (nuisance-refit) energy
DROP_MIN_INITIAL = 0.01  # unique share below which a selected effect is pruned
TIE = 0.02  # scores within this of the best: prefer the group with fewer parameters
MAX_EFFECTS = 4


def make_folds(win: Windows, folds: int = FOLDS) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) boolean window masks of blocked cross-validation within trials."""
    n = len(win)
    fold = np.zeros(n, dtype=np.int64)
    for i in np.unique(win.trial):
        idx = np.flatnonzero(win.trial == i)
        m = len(idx)
        block = np.minimum((win.k[idx] * folds) // max(m, 1), folds - 1)
        fold[idx] = (block + i) % folds  # rotated per trial: the trials' starts do not all share one fold
    out = []
    for f in range(folds):
        test = fold == f
        if not test.any():
            continue
        near = np.zeros(n, dtype=bool)
        same = np.r_[win.trial[1:] == win.trial[:-1], False]
        near[:-1] |= test[1:] & same[:-1]
        near[1:] |= test[:-1] & same[:-1]
        train = ~test & ~near
        if train.sum() == 0:
            continue
        out.append((train, test))
    return out


class Scorer:
    """Weighted least squares and blocked cross-validation on the residual ``y`` (Nw, 6)."""

    def __init__(self, y: np.ndarray, sigma: np.ndarray, win: Windows | None, folds: int = FOLDS,
                 fold_masks: list[tuple[np.ndarray, np.ndarray]] | None = None):
        self.y = np.asarray(y, dtype=np.float64)
        self.sigma = np.asarray(sigma, dtype=np.float64)
        self.w = 1.0 / self.sigma
        self.win = win
        self.folds = fold_masks if fold_masks is not None else make_folds(win, folds)
        self.blocks = np.zeros(len(self.y), dtype=np.int64)
        trial = win.trial if win is not None else np.zeros(len(self.y), dtype=np.int64)
        for f, (_, test) in enumerate(self.folds):
            self.blocks[test] = trial[test] * 1000 + f
        self.num_equations = self.y.size
        self._gram: dict = {}

    def with_target(self, y: np.ndarray) -> "Scorer":
        """The same design and folds for another residual (the Gram matrices are shared)."""
        other = Scorer.__new__(Scorer)
        other.__dict__.update(self.__dict__)
        other.y = np.asarray(y, dtype=np.float64)
        return other

    def weighted_design(self, groups: Sequence[Group]) -> tuple[np.ndarray, np.ndarray]:
        """(target (Nw, 6), columns (Nw, 6, P)) of ``groups`` in noise units: the residual less the groups'
        fixed parts, and their columns, each axis divided by its noise level."""
        return self._design(groups)

    def _design(self, groups: Sequence[Group]) -> tuple[np.ndarray, np.ndarray]:
        target = self.y.copy()
        cols = []
        for g in groups:
            if g.offset is not None:
                target = target - g.offset
            cols.append(g.X)
        X = np.concatenate(cols, axis=2) if cols else np.zeros(self.y.shape + (0,))
        return target * self.w, X * self.w[None, :, None]

    @staticmethod
    def _bounds(groups: Sequence[Group]) -> tuple[np.ndarray, np.ndarray]:
        if not groups:
            return np.zeros(0), np.zeros(0)
        lo, hi = zip(*(g.delta_bounds() for g in groups))
        return np.concatenate(lo), np.concatenate(hi)

    def heldout(self, groups: Sequence[Group]) -> np.ndarray:
        """(Nw, 6) weighted held-out residuals: each window predicted by the fit on its fold's training set."""
        z, X = self._design(groups)
        out = np.full_like(z, np.nan)
        if X.shape[2] == 0:
            return z
        P = X.shape[2]
        # Gram matrices per set of column arrays, by identity: the entry keeps the arrays themselves, so
        # that an id cannot be reused by a new array (with other columns) while the entry exists
        key = tuple(id(g.X) for g in groups)
        cached = self._gram.get(key)
        if cached is None or cached[0] != X.shape:
            cached = (X.shape, [None] * len(self.folds), tuple(g.X for g in groups))
        lo, hi = self._bounds(groups)
        for f, (train, test) in enumerate(self.folds):
            A = X[train].reshape(-1, P)
            if cached[1][f] is None:
                G = A.T @ A
                cached[1][f] = (G, _pinv_factor(G))
            G, factor = cached[1][f]
            beta = _bounded(G, A.T @ z[train].reshape(-1), factor, lo, hi)
            out[test] = z[test] - X[test] @ beta
        if not any(g.nonlinear for g in groups):
            self._gram[key] = cached
        return out

    def energy(self, groups: Sequence[Group]) -> float:
        """Held-out weighted residual energy (sum of squares over every window and axis)."""
        r = self.heldout(groups)
        return float(np.nansum(r ** 2))

    def fit(self, groups: Sequence[Group]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full-data fit: (coefficients (P,), cluster-robust covariance (P, P), weighted residual (Nw, 6))."""
        from ..sysid.stats import robust_cov

        z, X = self._design(groups)
        P = X.shape[2]
        if P == 0:
            return np.zeros(0), np.zeros((0, 0)), z
        A = X.reshape(-1, P)
        G = A.T @ A
        lo, hi = self._bounds(groups)
        beta = _bounded(G, A.T @ z.reshape(-1), _pinv_factor(G), lo, hi)
        r = z.reshape(-1) - A @ beta
        cov, _ = robust_cov(A, r, np.repeat(self.blocks, 6))
        return beta, cov, r.reshape(z.shape)

    def condition(self, groups: Sequence[Group]) -> float:
        """Condition number of the column-scaled weighted design."""
        _, X = self._design(groups)
        if X.shape[2] == 0:
            return 1.0
        A = X.reshape(-1, X.shape[2])
        A = A[:, np.any(A != 0.0, axis=0)]  # columns set to zero on purpose (unforced axes) do not count
        if A.shape[1] == 0:
            return float("inf")
        G = A.T @ A
        d = np.sqrt(np.diag(G))
        if np.any(d <= 1e-12 * max(d.max(), 1e-300)):
            return float("inf")
        lam = np.linalg.eigvalsh(G / np.outer(d, d))
        return float(np.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else float("inf")


def _pinv_factor(G: np.ndarray, rcond: float = 1e-12):
    """Factor of the pseudo-inverse of a Gram matrix, columns scaled to unit norm (eigenvalues below
    ``rcond`` of the largest dropped: the minimum-norm least-squares solution)."""
    diag = np.diag(G).copy()
    live = diag > 1e-24 * max(float(diag.max(initial=0.0)), 1e-300)  # all-zero columns get coefficient 0
    d = np.sqrt(diag[live])
    lam, V = np.linalg.eigh(G[np.ix_(live, live)] / np.outer(d, d))
    keep = lam > rcond * max(lam[-1], 1e-300) if len(lam) else np.zeros(0, dtype=bool)
    return live, d, V[:, keep], lam[keep]


def _apply(factor, b: np.ndarray) -> np.ndarray:
    live, d, V, lam = factor
    out = np.zeros(len(live))
    if len(d):
        out[live] = (V @ ((V.T @ (b[live] / d)) / lam)) / d
    return out


def _bounded(G: np.ndarray, b: np.ndarray, factor, lo: np.ndarray, hi: np.ndarray, iters: int = 8) -> np.ndarray:
    """Least squares G x = b within lo <= x <= hi: the unconstrained solution, then (active set) the
    violating coefficients clamped at their bound and the others solved again, until none violates."""
    x = _apply(factor, b)
    fixed = np.zeros(len(x), dtype=bool)
    for _ in range(iters):
        tol = 1e-9 * (1.0 + np.abs(x))
        viol = ~fixed & ((x < lo - tol) | (x > hi + tol))
        if not viol.any():
            break
        fixed |= viol
        x = np.where(fixed, np.clip(x, lo, hi), x)
        free = ~fixed
        if not free.any():
            break
        rhs = b[free] - G[np.ix_(free, fixed)] @ x[fixed]
        x[free] = _solve_pd(G[np.ix_(free, free)], rhs)
    return x


def _solve_pd(G: np.ndarray, b: np.ndarray) -> np.ndarray:
    """G x = b for a Gram matrix by Cholesky on the unit-diagonal scaling, with a tiny ridge (1e-10) for
    nearly collinear columns; the pseudo-inverse when that fails. (Faster than :func:`_solve` in the
    active-set loop.)"""
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    diag = np.diag(G).copy()
    live = diag > 1e-24 * max(float(diag.max(initial=0.0)), 1e-300)
    out = np.zeros(len(b))
    if not live.any():
        return out
    d = np.sqrt(diag[live])
    Gs = G[np.ix_(live, live)] / np.outer(d, d)
    Gs[np.diag_indices_from(Gs)] += 1e-10
    try:
        out[live] = cho_solve(cho_factor(Gs, check_finite=False), b[live] / d, check_finite=False) / d
    except LinAlgError:
        return _solve(G, b)
    return out


def _solve(G: np.ndarray, b: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Least-squares coefficients from the normal equations G beta = b (see :func:`_pinv_factor`)."""
    return _apply(_pinv_factor(G, rcond), b)


MAX_CHOSEN = 0.5  # a column-by-column group takes at most this share of its columns (thrusters)


def choose_columns(group: Group, scorer: Scorer, context: Sequence[Group]) -> None:
    """For a group whose columns are chosen one by one (:attr:`Group.X_all`, the thrusters of
    ``thruster_gain``): forward selection of columns by held-out energy given ``context``, each removing at
    least :data:`ADD_MIN_REMAINING` of what remains, at most :data:`MAX_CHOSEN` of them; ``group.X`` then has
    the chosen columns and zeros elsewhere. A fault on one or a few thrusters is found as such, and a common
    scale on every thruster (which drag, inertia or a lag also explain) cannot be built from them."""
    X_all = group.X_all
    P = X_all.shape[2]
    chosen: list[int] = []
    e_cur = scorer.energy(list(context))
    best_X = np.zeros_like(X_all)
    while len(chosen) < max(1, int(MAX_CHOSEN * P)):
        trials = {}
        for j in range(P):
            if j in chosen or not np.any(X_all[:, :, j]):
                continue
            X = np.zeros_like(X_all)
            X[:, :, chosen + [j]] = X_all[:, :, chosen + [j]]
            group.X = X
            trials[j] = (scorer.energy([*context, group]), X)
        if not trials:
            break
        j = min(trials, key=lambda k: trials[k][0])
        e, X = trials[j]
        if e_cur - e < ADD_MIN_REMAINING * e_cur:
            break
        chosen.append(j)
        e_cur, best_X = e, X
    group.X = best_X


def _refit(group: Group, scorer: Scorer, context: Sequence[Group]) -> None:
    if group.X_all is not None:
        choose_columns(group, scorer, context)
    if group.nonlinear:
        target = scorer.y.copy()
        for g in context:
            if g.offset is not None:
                target = target - g.offset
        others = np.concatenate([g.X for g in context], axis=2) if context else np.zeros(scorer.y.shape + (0,))
        fit_nonlinear(group, target, others, scorer.w)


def _plausible(g: Group, scorer: Scorer, context: Sequence[Group]) -> bool:
    """The group's estimate given ``context`` passes its own check (:attr:`Group.check`); a failed check
    is noted on the group once."""
    if g.check is None:
        return True
    coef, _, _ = scorer.fit([*context, g])
    reason = g.check(coef[-g.size:])
    if reason and reason not in g.notes:
        g.notes.append(reason)
    return reason is None


@dataclass
class Selection:
    """The outcome of :func:`select_effects`: energies are held-out and weighted (unit noise)."""

    selected: list[str]
    energy_nominal: float  # the model as given, nothing fitted
    energy_refit: float  # the model's own parameters refitted (the initial energy of the selection)
    energy_final: float
    alone: dict[str, float]  # round-1 held-out explained fraction of each candidate (alone, with the nuisance)
    conditional: dict[str, float]  # fraction given the final selection (unique share for selected ones)
    present: dict[str, float]  # unique share of each present nuisance effect's refit given the selection
    history: list[dict] = field(default_factory=list)
    condition: dict[str, float] = field(default_factory=dict)


def round_one_scores(scorer: Scorer, nuisance: Sequence[Group], candidates: dict[str, Group]) -> tuple[float, dict]:
    """(nuisance-refit energy, {candidate: held-out explained fraction alone with the nuisance})."""
    base = scorer.energy(nuisance)
    out = {}
    for name, g in candidates.items():
        _refit(g, scorer, nuisance)
        out[name] = (base - scorer.energy([*nuisance, g])) / max(base, 1e-300)
    return base, out


def present_shares(scorer: Scorer, nuisance: Sequence[Group], selected: Sequence[Group]) -> dict[str, float]:
    """Unique held-out share of each nuisance group's refit: (E without it - E with it) / E without it."""
    full = scorer.energy([*nuisance, *selected])
    out = {}
    for g in nuisance:
        rest = [h for h in nuisance if h is not g]
        without = scorer.energy([*rest, *selected])
        out[g.effect] = (without - full) / max(without, 1e-300)
    return out


def select_effects(scorer: Scorer, nuisance: Sequence[Group], candidates: dict[str, Group],
                   thresholds: dict[str, float], allowed: dict[str, bool]) -> Selection:
    """Forward selection with backward pruning (see the module docstring)."""
    e_nominal = float(np.sum((scorer.y * scorer.w) ** 2))
    e_refit = scorer.energy(nuisance)
    chosen: list[str] = []
    e_cur = e_refit
    alone: dict[str, float] = {}
    history = []
    while len(chosen) < MAX_EFFECTS:
        ctx = [*nuisance, *(candidates[c] for c in chosen)]
        scores, energies = {}, {}
        for name, g in candidates.items():
            if name in chosen:
                continue
            _refit(g, scorer, ctx)
            energies[name] = scorer.energy([*ctx, g])
            scores[name] = (e_cur - energies[name]) / max(e_cur, 1e-300)
        if not chosen:
            alone = dict(scores)
        eligible = [n for n in scores if allowed.get(n, True) and _plausible(candidates[n], scorer, ctx)]
        if not eligible:
            break
        top = max(scores[n] for n in eligible)
        near = [n for n in eligible if scores[n] >= top - TIE]
        best = min(near, key=lambda n: (candidates[n].size, -scores[n]))
        gain = e_cur - energies[best]
        ok = (scores[best] > thresholds.get(best, 0.0) and gain >= ADD_MIN_REMAINING * e_cur
              and gain >= ADD_MIN_INITIAL * e_refit)
        history.append({"round": len(chosen) + 1, "best": best, "fraction": scores[best],
                        "threshold": thresholds.get(best, 0.0), "accepted": bool(ok),
                        "scores": {k: float(v) for k, v in scores.items()}})
        if not ok:
            break
        chosen.append(best)
        e_cur = energies[best]
    # backward pruning by unique share
    while len(chosen) > 1:
        ctx_all = [*nuisance, *(candidates[c] for c in chosen)]
        for c in chosen:
            _refit(candidates[c], scorer, [g for g in ctx_all if g is not candidates[c]])
        e_all = scorer.energy(ctx_all)
        shares = {}
        for c in chosen:
            rest = [g for g in ctx_all if g is not candidates[c]]
            shares[c] = (scorer.energy(rest) - e_all) / max(e_refit, 1e-300)
        worst = min(shares, key=shares.get)
        if shares[worst] >= DROP_MIN_INITIAL:
            break
        history.append({"pruned": worst, "unique_share": float(shares[worst])})
        chosen.remove(worst)
    # final conditional fractions
    sel = [candidates[c] for c in chosen]
    for g in sel:
        _refit(g, scorer, [*nuisance, *(h for h in sel if h is not g)])
    e_final = scorer.energy([*nuisance, *sel])
    conditional = {}
    for name, g in candidates.items():
        if name in chosen:
            rest = [*nuisance, *(h for h in sel if h is not g)]
            e_without = scorer.energy(rest)
            conditional[name] = (e_without - e_final) / max(e_without, 1e-300)
        else:
            _refit(g, scorer, [*nuisance, *sel])
            conditional[name] = (e_final - scorer.energy([*nuisance, *sel, g])) / max(e_final, 1e-300)
    for g in sel:  # leave the selected groups linearised in the final context
        _refit(g, scorer, [*nuisance, *(h for h in sel if h is not g)])
    present = present_shares(scorer, nuisance, sel)
    cond = {name: scorer.condition([*nuisance, g]) for name, g in candidates.items()}
    return Selection(chosen, e_nominal, e_refit, e_final, alone, conditional, present, history, cond)
