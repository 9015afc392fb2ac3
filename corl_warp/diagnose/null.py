"""Significance against a null: a parametric bootstrap of "nothing is missing".

The nominal model with its own parameters refitted (the nuisance fit) is re-simulated under
the logged commands of every trial, from the trial's first measured state, on the replay grid
(:func:`corl_warp.sysid.replay.default_grid`: the log step when uniform, physics substep
<= 0.01 s), all replicates as parallel worlds of one Simulator. Each replicate gets white
sensor noise at the levels estimated from the measured log (body velocities from second
differences, attitude from the second differences of the rotation increments) and goes
through the same pipeline as the data: weak-form residual, candidate groups, blocked
cross-validation. Whatever a candidate "explains" there is noise, errors in the variables
(noisy attitude makes a spurious COB offset) or quadrature
artefacts. A candidate's threshold is :data:`NULL_SCALE` times the largest explained fraction
it reaches over the replicates, and at least :data:`MIN_FRACTION`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import SimulationDiverged
from ..sysid.replay import Trial, clone_model, default_grid
from ..sysid.weakform import WeakForm
from .candidates import NUISANCE, VOCABULARY, Group, build_groups
from .defaults import FOLDS, NULL_REPLICATES
from .select import Scorer, present_shares, round_one_scores
from .weak import perturb_states

__all__ = ["NULL_SCALE", "MIN_FRACTION", "NullCalibration", "apply_nuisance", "simulate_like",
           "calibrate"]

NULL_SCALE = 1.5  # threshold = this times the largest null explained fraction
MIN_FRACTION = 0.02  # the smallest threshold: an effect must explain at least 2% of the held-out residual


@dataclass
class NullCalibration:
    """Null explained fractions per candidate (one per replicate) and the thresholds drawn from them."""

    scores: dict[str, list[float]]
    present: dict[str, list[float]]
    noise_ratio: list[float]  # sqrt(held-out nuisance-refit energy / equations) per replicate
    thresholds: dict[str, float] = field(default_factory=dict)
    present_thresholds: dict[str, float] = field(default_factory=dict)
    replicates: int = 0
    dt: float = 0.0
    substeps: int = 0

    def to_json(self) -> dict:
        return {"replicates": self.replicates, "dt": self.dt, "substeps": self.substeps, "scale": NULL_SCALE,
                "min_fraction": MIN_FRACTION, "thresholds": self.thresholds,
                "present_thresholds": self.present_thresholds,
                "null_explained_fraction": self.scores, "null_present_share": self.present,
                "null_noise_ratio": self.noise_ratio}


def apply_nuisance(model, nuisance: Sequence[Group], coef: np.ndarray):
    """A copy of ``model`` with the nuisance groups' parameters set to base + coefficients (clipped to
    their allowed range)."""
    out = clone_model(model)
    k = 0
    for g in nuisance:
        vals = g.values(coef[k:k + g.size])
        k += g.size
        e = out.effect(g.effect)
        if g.param == "d_pos+d_neg":
            lo = e.param("d_pos").lo
            e.set("d_pos", np.maximum(vals[:6], lo))
            e.set("d_neg", np.maximum(vals[6:], lo))
            continue
        name = g.param_key
        p = e.param(name)
        vals = np.clip(vals, p.lo, p.hi).reshape(p.shape_for(out.vehicle))
        if g.param == "d":
            e.set("d_pos", vals)
            e.set("d_neg", vals)
        else:
            e.set(name, vals)
    return out


def simulate_like(model, trials: Sequence[Trial], replicates: int, device=None, dt: float | None = None,
                  substeps: int | None = None) -> tuple[np.ndarray, float, int]:
    """(replicates, n, 13) states of ``model`` run under every trial's logged commands from its first
    measured state, sampled at the log times (linear interpolation off the grid); and the grid (dt, substeps)."""
    from ..rollout import zoh_commands
    from ..simulator import Simulator

    dt, substeps = default_grid(trials, dt, substeps)
    steps = [int(np.ceil((tr.t[-1] - tr.t[0]) / dt - 1e-6)) for tr in trials]
    K = max(steps)
    N = len(trials)
    W = replicates * N
    T = model.vehicle.num_thrusters
    cmd = np.zeros((K, N, T), dtype=np.float32)
    for i, tr in enumerate(trials):
        grid = tr.t[0] + dt * np.arange(K)
        c = zoh_commands(tr.t, tr.cmd, grid)
        c[steps[i]:] = 0.0
        cmd[:, i] = c
    sim = Simulator(model, num_worlds=W, device=device, dt=dt, substeps=substeps, check_every=0)
    x0 = np.tile(np.stack([tr.states[0] for tr in trials]), (replicates, 1))
    sim.set_states(x0)
    traj = np.empty((K + 1, W, 13))
    traj[0] = sim.states()
    tiled = np.tile(cmd, (1, replicates, 1))
    with np.errstate(invalid="ignore"):
        for k in range(K):
            sim.set_commands(tiled[k])
            sim.step()
            traj[k + 1] = sim.states()
    out = np.empty((replicates, sum(len(tr.t) for tr in trials), 13))
    off = 0
    for i, tr in enumerate(trials):
        tau = (tr.t - tr.t[0]) / dt
        j0 = np.clip(np.floor(tau + 1e-6).astype(np.int64), 0, K - 1)
        a = np.clip(tau - j0, 0.0, 1.0)[:, None]
        for b in range(replicates):
            x = traj[:, b * N + i]
            s = (1 - a) * x[j0] + a * x[j0 + 1]
            s[:, 3:7] /= np.linalg.norm(s[:, 3:7], axis=1, keepdims=True)
            out[b, off:off + len(tr.t)] = s
        off += len(tr.t)
    if not np.all(np.isfinite(out)):
        raise SimulationDiverged("the nominal model diverged re-simulating the logged commands for the null "
                                 "calibration", worlds=[], step=-1, quantity="null replicate")
    return out, dt, substeps


def calibrate(wf: WeakForm, null_model, sigma: np.ndarray, sigma_nu: np.ndarray, sigma_att: float,
              replicates: int = NULL_REPLICATES, seed: int = 0, device=None, effects=VOCABULARY,
              folds: int | None = None) -> NullCalibration:
    """Run the parametric bootstrap (see the module docstring) and derive the thresholds."""
    rng = np.random.default_rng(seed)
    sims, dt, substeps = simulate_like(null_model, wf.trials, replicates, device)
    scores: dict[str, list[float]] = {}
    present: dict[str, list[float]] = {}
    ratios = []
    for b in range(replicates):
        states = perturb_states(sims[b], rng, sigma_nu, sigma_att)
        y = wf.residual(null_model, states, device)
        groups = build_groups(wf, null_model, states, effects, device, sigma_att)
        nuisance = [groups.pop(n) for n in NUISANCE if n in groups and null_model.has(n)]
        scorer = Scorer(y, sigma, wf.win, folds or FOLDS)
        base, sc = round_one_scores(scorer, nuisance, groups)
        ratios.append(float(np.sqrt(base / scorer.num_equations)))
        for k, v in sc.items():
            scores.setdefault(k, []).append(float(v))
        for k, v in present_shares(scorer, nuisance, []).items():
            present.setdefault(k, []).append(float(v))
    cal = NullCalibration(scores, present, ratios, replicates=replicates, dt=dt, substeps=substeps)
    cal.thresholds = {k: threshold(v) for k, v in scores.items()}
    cal.present_thresholds = {k: threshold(v) for k, v in present.items()}
    return cal


def threshold(null_scores: Sequence[float]) -> float:
    return float(max(MIN_FRACTION, NULL_SCALE * max(null_scores, default=0.0)))
