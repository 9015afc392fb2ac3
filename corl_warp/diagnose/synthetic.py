"""Synthetic hidden-effect cases: simulator logs of a "true" model that has one effect the nominal lacks.

Used by the tests and by benchmarks/diagnosis_confusion.py, and useful to check the diagnosis on a
vehicle of one's own: the truth is the nominal plus one effect; the logs are excitation trials
(:func:`corl_warp.sysid.trials.excitation_trials`: random step sequences and multisines of the
body wrench with coasting segments) with realistic sensor noise (5 mm, 5 mm/s, 3 mrad/s, 2 mrad).

The base model (:data:`BASE`) is the reference AUV with linear and quadratic drag and added mass.
For ``quadratic_drag`` and ``added_mass`` the nominal is the base without that effect; for the
others it is the base, and the truth is the base plus the effect at :data:`HIDDEN`'s values.
"""

from __future__ import annotations

import numpy as np

from ..effects.coupled_drag import COUPLED_PAIRS

__all__ = ["D", "C", "M_A", "COUPLED", "BASE", "HIDDEN", "CASES", "scaled", "case_models", "hidden_effect_case"]

D = [20.0, 35.0, 65.0, 1.5, 3.0, 2.5]  # [N s/m, N m s/rad] linear drag
C = [40.0, 70.0, 140.0, 1.0, 2.5, 3.0]  # [N s^2/m^2, N m s^2/rad^2] quadratic drag
M_A = [8.0, 15.0, 25.0, 0.2, 0.5, 0.5]  # [kg, kg m^2] added mass


def _coupled() -> np.ndarray:
    """Cross-flow coupling a diagonal model misses: induced drag on surge from sway and heave, a Munk-like
    yaw moment from u v, pitch from u w, and lift-like sway/heave forces from u r and u q."""
    k = {p: i for i, p in enumerate(COUPLED_PAIRS)}
    Cc = np.zeros((6, 21))
    Cc[0, k[(1, 1)]] = 30.0
    Cc[0, k[(2, 2)]] = 40.0
    Cc[5, k[(0, 1)]] = 8.0
    Cc[4, k[(0, 2)]] = -10.0
    Cc[1, k[(0, 5)]] = 15.0
    Cc[2, k[(0, 4)]] = -15.0
    return Cc


COUPLED = _coupled()
BASE = [("buoyancy", {}), ("linear_drag", {"d": D}), ("quadratic_drag", {"c": C}), ("added_mass", {"m_a": M_A})]
HIDDEN = {
    "quadratic_drag": {"c": C},
    "added_mass": {"m_a": M_A},
    "current": {"v_c": [0.2, -0.1, 0.05]},
    "net_buoyancy": {"delta_B": 3.0},
    "cob_offset": {"delta_r": [0.004, -0.002, 0.0]},
    "thruster_lag": {"tau_lag": 0.15},
    "thruster_asymmetry": {"k_rev": 0.8},
    "coupled_drag": {"C": COUPLED.tolist()},
}
CASES = (*HIDDEN, "none")


def scaled(effect: str, scale: float) -> dict:
    """The hidden effect's parameters with its size scaled (k_rev: its departure from 1)."""
    out = {}
    for k, v in HIDDEN[effect].items():
        v = np.asarray(v, dtype=np.float64)
        out[k] = (1.0 - (1.0 - v) * scale if effect == "thruster_asymmetry" else v * scale).tolist()
    return out


def case_models(effect: str, scale: float = 1.0):
    """(nominal, truth) HydroModels of a case (``effect`` in :data:`CASES`); ``scale`` sizes the hidden effect
    (for quadratic_drag and added_mass, the truth's coefficients)."""
    from ..model import model_from_effects

    if effect not in CASES:
        raise ValueError(f"unknown case '{effect}' (cases: {', '.join(CASES)})")
    if effect in ("quadratic_drag", "added_mass"):
        truth = [(n, scaled(n, scale) if n == effect else v) for n, v in BASE]
        return model_from_effects([e for e in BASE if e[0] != effect]), model_from_effects(truth)
    truth = BASE + ([(effect, scaled(effect, scale))] if effect != "none" else [])
    return model_from_effects(BASE), model_from_effects(truth)


def hidden_effect_case(effect: str, seed: int = 0, n_trials: int = 4, duration: float = 30.0, kind: str = "mixed",
                       noise="realistic", scale: float = 1.0, device=None):
    """(nominal, truth, trials): the case's models and its excitation trials (as
    :class:`~corl_warp.sysid.replay.Trial` objects, ready for :func:`~.logs.diagnose_logs`)."""
    from ..sysid.replay import load_trials
    from ..sysid.trials import excitation_trials

    nominal, truth = case_models(effect, scale)
    logs = excitation_trials(truth, n_trials=n_trials, duration=duration, kind=kind, seed=seed, noise=noise,
                             device=device)
    return nominal, truth, load_trials([logs["excitation"]], truth.vehicle.num_thrusters)
