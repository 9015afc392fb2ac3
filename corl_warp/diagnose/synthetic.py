"""Synthetic hidden-effect cases: logs of a "true" model that has one or more effects the nominal lacks.

Used by the tests and by benchmarks/diagnosis_confusion.py, and useful to check the diagnosis on a
vehicle of one's own: the truth is the nominal plus the hidden effect(s); the logs are excitation
trials (:func:`corl_warp.sysid.trials.excitation_trials`: random step sequences and multisines of
the body wrench with coasting segments) with realistic sensor noise (5 mm, 5 mm/s, 3 mrad/s, 2 mrad).

Two vehicles (:data:`VEHICLES`): ``"reference"``, the reference AUV with the base model :data:`BASE`
(linear and quadratic drag and added mass), and ``"bluerov2_heavy"``, the BlueROV2 Heavy with its
published model (:data:`~corl_warp.assets.BLUEROV2_HEAVY_MODEL`). For ``quadratic_drag`` and
``added_mass`` the nominal is the base without that effect; for the others it is the base, and the
truth is the base plus the effect at :func:`hidden_values` (:data:`HIDDEN` on the reference vehicle).
``thruster_gain`` hides one failed thruster (gain 0; ``thruster`` picks which). :func:`compound_case`
hides several at once. :func:`plant_case` flies the independent RK4 plant (:mod:`.plant`) instead of
the simulator: the base model itself ("clean", another integrator) or with a force outside the
vocabulary (:data:`OUT_OF_VOCABULARY`: a tether, a cubic drag).
"""

from __future__ import annotations

import numpy as np

from ..effects.coupled_drag import COUPLED_PAIRS

__all__ = ["D", "C", "M_A", "COUPLED", "BASE", "HIDDEN", "CASES", "VEHICLES", "FAILED_GAIN", "base_effects",
           "hidden_values", "scaled", "case_models", "hidden_effect_case", "compound_case", "OUT_OF_VOCABULARY",
           "out_of_vocabulary", "plant_case"]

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


#: the vehicles of the synthetic cases
VEHICLES = ("reference", "bluerov2_heavy")
FAILED_GAIN = 0.0  # the hidden thruster_gain: one thruster failed
# the BlueROV2 Heavy's hidden effects where the reference values do not suit a 13.5 kg vehicle
_BLUEROV_HIDDEN = {"net_buoyancy": {"delta_B": 1.5}, "coupled_drag": {"C": (0.3 * COUPLED).tolist()}}


def _vehicle(vehicle: str):
    if vehicle not in VEHICLES:
        raise ValueError(f"unknown vehicle '{vehicle}' (vehicles: {', '.join(VEHICLES)})")


def base_effects(vehicle: str = "reference") -> list[tuple[str, dict]]:
    """The base model's effects of ``vehicle``: :data:`BASE`, or the BlueROV2 Heavy's published model."""
    _vehicle(vehicle)
    if vehicle == "reference":
        return [(n, dict(v)) for n, v in BASE]
    from ..assets import BLUEROV2_HEAVY_MODEL
    from ..model import load_model

    return [(e.name, e.to_toml_values()) for e in load_model(BLUEROV2_HEAVY_MODEL).effects]


def _vehicle_path(vehicle: str):
    from ..assets import BLUEROV2_HEAVY, REFERENCE_VEHICLE

    return REFERENCE_VEHICLE if vehicle == "reference" else BLUEROV2_HEAVY


def hidden_values(effect: str, vehicle: str = "reference", thruster: int = 0) -> dict:
    """The hidden effect's parameters on ``vehicle``: :data:`HIDDEN` (the BlueROV2 Heavy: its own published
    quadratic drag and added mass, a smaller net buoyancy and coupling); ``thruster_gain``: thruster
    ``thruster`` failed (:data:`FAILED_GAIN`), the others 1."""
    _vehicle(vehicle)
    if effect == "thruster_gain":
        from ..vehicle import load_vehicle

        T = load_vehicle(_vehicle_path(vehicle)).num_thrusters
        if not 0 <= thruster < T:
            raise ValueError(f"thruster {thruster}: the {vehicle} vehicle has {T} thrusters")
        gain = [1.0] * T
        gain[thruster] = FAILED_GAIN
        return {"gain": gain}
    if effect not in HIDDEN:
        raise ValueError(f"unknown hidden effect '{effect}' (effects: {', '.join([*HIDDEN, 'thruster_gain'])})")
    if vehicle == "bluerov2_heavy":
        if effect in ("quadratic_drag", "added_mass"):
            return dict(next(v for n, v in base_effects(vehicle) if n == effect))
        if effect in _BLUEROV_HIDDEN:
            return dict(_BLUEROV_HIDDEN[effect])
    return dict(HIDDEN[effect])


def scaled(effect: str, scale: float, vehicle: str = "reference", thruster: int = 0) -> dict:
    """The hidden effect's parameters with its size scaled (k_rev and gains: their departure from 1)."""
    out = {}
    for k, v in hidden_values(effect, vehicle, thruster).items():
        v = np.asarray(v, dtype=np.float64)
        out[k] = (1.0 - (1.0 - v) * scale if effect in ("thruster_asymmetry", "thruster_gain") else v * scale).tolist()
    return out


def case_models(effect, scale: float = 1.0, vehicle: str = "reference", thruster: int = 0):
    """(nominal, truth) HydroModels of a case: ``effect`` in :data:`CASES` or ``thruster_gain``, or a
    sequence of them (a compound truth); ``scale`` sizes the hidden effect(s) (for quadratic_drag and
    added_mass, the truth's coefficients); ``thruster`` the failed one of ``thruster_gain``."""
    from ..model import model_from_effects

    effects = [effect] if isinstance(effect, str) else list(effect)
    for e in effects:
        if e not in CASES and e != "thruster_gain":
            raise ValueError(f"unknown case '{e}' (cases: {', '.join([*CASES, 'thruster_gain'])})")
    if "none" in effects and len(effects) > 1:
        raise ValueError("'none' is a case of its own")
    effects = [e for e in effects if e != "none"]
    base = base_effects(vehicle)
    structural = [e for e in effects if e in ("quadratic_drag", "added_mass")]
    truth = [(n, scaled(n, scale, vehicle) if n in structural else v) for n, v in base]
    truth += [(e, scaled(e, scale, vehicle, thruster)) for e in effects if e not in structural]
    nominal = [(n, v) for n, v in base if n not in structural]
    path = _vehicle_path(vehicle)
    return model_from_effects(nominal, vehicle=path), model_from_effects(truth, vehicle=path)


def hidden_effect_case(effect, seed: int = 0, n_trials: int = 4, duration: float = 30.0, kind: str = "mixed",
                       noise="realistic", scale: float = 1.0, device=None, vehicle: str = "reference",
                       thruster: int = 0):
    """(nominal, truth, trials): the case's models (:func:`case_models`) and its excitation trials (as
    :class:`~corl_warp.sysid.replay.Trial` objects, ready for :func:`~.logs.diagnose_logs`)."""
    from ..sysid.replay import load_trials
    from ..sysid.trials import excitation_trials

    nominal, truth = case_models(effect, scale, vehicle, thruster)
    logs = excitation_trials(truth, n_trials=n_trials, duration=duration, kind=kind, seed=seed, noise=noise,
                             device=device)
    return nominal, truth, load_trials([logs["excitation"]], truth.vehicle.num_thrusters)


def compound_case(effects, seed: int = 0, **kwargs):
    """:func:`hidden_effect_case` of several hidden effects at once (e.g. ``("current", "quadratic_drag",
    "thruster_lag")``)."""
    return hidden_effect_case(tuple(effects), seed, **kwargs)


#: truths outside the vocabulary (forces of :mod:`.plant`), by name, per vehicle
def out_of_vocabulary(name: str, vehicle: str = "reference"):
    """The extra wrench of an out-of-vocabulary truth: ``"tether"`` (a spring pulling towards a point 0.5 m
    to the side and below the trial's start) or ``"cubic_drag"`` (drag growing with the cube of the speed)."""
    from .plant import CubicDrag, Tether

    _vehicle(vehicle)
    if name == "tether":
        return Tether(k=8.0 if vehicle == "reference" else 4.0, anchor=(0.0, 0.5, -0.5))
    if name == "cubic_drag":
        return CubicDrag(k=(60.0, 100.0, 200.0, 2.0, 4.0, 4.0) if vehicle == "reference"
                         else (120.0, 180.0, 160.0, 1.0, 0.5, 1.2))
    raise ValueError(f"unknown out-of-vocabulary truth '{name}' (tether, cubic_drag)")


OUT_OF_VOCABULARY = ("tether", "cubic_drag")


def plant_case(case: str = "clean", seed: int = 0, n_trials: int = 4, duration: float = 30.0, kind: str = "mixed",
               noise="realistic", vehicle: str = "reference", step: float | None = None):
    """(nominal, trials) flown by the independent RK4 plant (:mod:`.plant`, not the simulator) under the
    excitation commands of the base model: ``case="clean"`` the base model itself (nothing is missing), or
    an :data:`OUT_OF_VOCABULARY` truth (the base plus that force)."""
    from ..sysid.replay import load_trials
    from ..sysid.trials import excitation_trials
    from .plant import STEP, rk4_logs

    nominal, _ = case_models("none", vehicle=vehicle)
    extra = () if case == "clean" else (out_of_vocabulary(case, vehicle),)
    cmds = excitation_trials(nominal, n_trials=n_trials, duration=duration, kind=kind, seed=seed, noise="none")
    log = rk4_logs(nominal, cmds["excitation"], extra, step=STEP if step is None else step, noise=noise,
                   seed=seed + 1000)
    return nominal, load_trials([log], nominal.vehicle.num_thrusters)
