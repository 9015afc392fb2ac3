"""The fittable effects and their regressors, as the fit and the diagnosis use them.

Each effect declares how it is fitted on its class (``Effect.fit``, a
:class:`~corl_warp.effects.fitting.FitSpec`: parameters, neutral default, scale, regressor for a
linear effect; docs/spec/effects.md); :data:`FIT_SPECS`, :data:`LINEAR_EFFECTS` and
:data:`NONLINEAR_EFFECTS` are read from the registry (:data:`corl_warp.effects.EFFECTS`), not
stated again. Linear:

- ``linear_drag`` d (or d_pos, d_neg): tau_i = -d_i nu_r,i (d_pos where nu_r,i > 0, d_neg elsewhere);
- ``quadratic_drag`` c: tau_i = -c_i |nu_r,i| nu_r,i;
- ``coupled_drag`` C (6 x 21): tau = -C phi(nu_r), phi the products nu_r,i nu_r,j (i <= j);
- ``net_buoyancy`` delta_B: the force R^T (0, 0, delta_B);
- ``cob_offset`` delta_r: the moment delta_r x R^T (0, 0, rho g V), linear in delta_r;
- ``added_mass`` m_a: M_A = diag(m_a) enters M_A nu_dot and C_A(nu_r) nu_r, both linear in m_a;
- ``thruster_asymmetry`` k_rev: reverse thrust is k_rev times the nominal reverse curve, and the
  thrust lag is a linear filter of its target, so the thrust is linear in k_rev.

Nonlinear (fitted by multiple shooting, or by variable projection in the diagnosis):
``current`` v_c (it shifts the relative velocity inside drag and C_A) and ``thruster_lag``
tau_lag (inside the exponential of the lag).

Both the weak-form fit (:mod:`corl_warp.sysid.fit`) and the diagnosis (:mod:`corl_warp.diagnose`)
take their columns from the regressors (integrated by :class:`~corl_warp.sysid.weakform.WeakForm`,
or row by row for a wrench table), at a :class:`~corl_warp.effects.fitting.Motion`
(:func:`motion_at`).
"""

from __future__ import annotations

import numpy as np

from ..effects import EFFECTS
from ..effects.fitting import FitSpec, Motion, relative_velocity
from ..errors import InputError
from ..rotations import quat_to_matrix
from .replay import AXES

__all__ = [
    "FIT_SPECS",
    "LINEAR_EFFECTS",
    "NONLINEAR_EFFECTS",
    "motion_at",
    "thruster_gains",
    "value_key",
    "param_array",
    "param_label",
    "param_labels",
    "effect_regressors",
]

#: each fittable effect's :class:`~corl_warp.effects.fitting.FitSpec`, as its class declares it
FIT_SPECS: dict[str, FitSpec] = {name: cls.fit for name, cls in EFFECTS.items() if cls.fit is not None}
#: the effects whose equations of motion are linear in their coefficients, and the others
LINEAR_EFFECTS = tuple(name for name, s in FIT_SPECS.items() if s.linear)
NONLINEAR_EFFECTS = tuple(name for name, s in FIT_SPECS.items() if not s.linear)


# --------------------------------------------------------------------------- the motion

def motion_at(model, states: np.ndarray, cmd: np.ndarray | None = None, R: np.ndarray | None = None) -> Motion:
    """The :class:`~corl_warp.effects.fitting.Motion` of states (n, 13) (x y z, qx qy qz qw,
    u v w p q r) under ``model``'s current, reverse-thrust factor and thruster gains; ``R`` the
    states' rotations when already computed."""
    R = quat_to_matrix(states[:, 3:7]) if R is None else R
    nu = states[:, 7:13]
    return Motion(model.vehicle, nu, relative_velocity(nu, R, param_array(model, "current", "v_c")), R, cmd,
                  float(param_array(model, "thruster_asymmetry", "k_rev")), thruster_gains(model))


def thruster_gains(model) -> np.ndarray | None:
    """(T,) the model's ``thruster_gain`` gains, or None when it has none (every gain 1)."""
    if not model.has("thruster_gain"):
        return None
    return param_array(model, "thruster_gain", "gain")


# --------------------------------------------------------------------------- parameters

def value_key(effect: str, param: str) -> str:
    """The key of ``effect.param`` in ``Effect.values`` (:meth:`FitSpec.value_key
    <corl_warp.effects.fitting.FitSpec.value_key>`): ``linear_drag.d`` (both directions) is stored
    as ``d_pos`` (equal to ``d_neg``); every other parameter under its own name."""
    spec = FIT_SPECS.get(effect)
    return param if spec is None else spec.value_key(param)


def param_array(model, effect: str, param: str | None = None, default=None) -> np.ndarray:
    """``model``'s value of ``effect.param`` (float64, in the parameter's shape; row 0 of per-world
    values), or, when the model lacks the effect, ``default`` (None: the effect's neutral value,
    :attr:`~corl_warp.effects.fitting.FitSpec.default`). ``param`` None: the effect's default parameter. Scalars come back
    as 0-d arrays (``float(...)`` them)."""
    param = FIT_SPECS[effect].params[0] if param is None else param
    key = value_key(effect, param)
    e = model.effect(effect)
    if e is not None and key in e.values:
        return np.asarray(e.values[key], dtype=np.float64)[0]
    if default is not None:
        return np.asarray(default, dtype=np.float64)
    return np.full(EFFECTS[effect].param(key).shape_for(model.vehicle), FIT_SPECS[effect].default, dtype=np.float64)


def param_label(effect: str, param: str, idx: tuple, shape: tuple) -> str:
    """Name of one scalar coefficient: ``net_buoyancy.delta_B``, ``linear_drag.d[u]`` (6 axes),
    ``cob_offset.delta_r[x]`` (3 components), ``coupled_drag.C[2,5]``, ``thruster_gain.gain[3]``
    (a per-thruster parameter: the thruster's index)."""
    if not shape:
        return f"{effect}.{param}"
    if EFFECTS[effect].param(param).per_thruster:
        return f"{effect}.{param}[{idx[0]}]"
    if shape == (6,):
        return f"{effect}.{param}[{AXES[idx[0]]}]"
    if shape == (3,):
        return f"{effect}.{param}[{'xyz'[idx[0]]}]"
    return f"{effect}.{param}[{','.join(map(str, idx))}]"


def param_labels(effect: str, param: str, shape: tuple | None = None, vehicle=None) -> list[str]:
    """:func:`param_label` of every scalar of ``effect.param`` (of ``shape``; None: the parameter's
    shape on ``vehicle``, or its declared shape), in ``numpy.ndindex`` order."""
    if shape is None:
        p = EFFECTS[effect].param(param)
        shape = p.shape_for(vehicle) if vehicle is not None else p.shape
    return [param_label(effect, param, idx, shape) for idx in (np.ndindex(*shape) if shape else [()])]


# --------------------------------------------------------------------------- regressors

def effect_regressors(effect: str, param: str, motion: Motion) -> np.ndarray:
    """(n, P, k) regressors of ``effect.param`` at ``motion`` (see
    :class:`~corl_warp.effects.fitting.FitSpec`); raises
    :class:`InputError` for an effect or parameter that is not linear."""
    spec = FIT_SPECS.get(effect)
    if spec is None or spec.regressor is None or param not in spec.params:
        raise InputError(f"'{effect}.{param}' has no linear form (linear effects: {', '.join(LINEAR_EFFECTS)})")
    return spec.regressor(param, motion)
