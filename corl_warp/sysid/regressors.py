"""The fittable effects: their fitting metadata and regressors, declared once (:data:`FIT_SPECS`).

An effect is *linear* when the model's equations of motion (docs/spec/effects.md, body frame,
about the COM)

    (M_RB + M_A) nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r = tau(x, nu_r, cmd)

are linear in its coefficients: its contribution is then a *regressor*, a function of the
measured motion only, times the coefficients. Both the weak-form fit
(:mod:`corl_warp.sysid.fit`) and the diagnosis (:mod:`corl_warp.diagnose`) take their columns
from these regressors (integrated by :class:`~corl_warp.sysid.weakform.WeakForm`, or row by
row for a wrench table). Linear:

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

Regressors have one signature, ``regressor(param, motion) -> (n, P, k)``: per row of
``motion`` (:class:`Motion`) and per scalar coefficient of ``param`` (P of them, in
``numpy.ndindex`` order of the parameter's shape), the quantity the coefficient multiplies;
:attr:`FitSpec.enters` says which quantity that is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InputError
from ..rotations import quat_to_matrix
from ..thrust import thrust_curve
from .replay import AXES

__all__ = [
    "FitSpec",
    "FIT_SPECS",
    "LINEAR_EFFECTS",
    "NONLINEAR_EFFECTS",
    "Motion",
    "relative_velocity",
    "motion_at",
    "value_key",
    "param_array",
    "param_label",
    "param_labels",
    "effect_regressors",
    "linear_drag_regressors",
    "quadratic_drag_regressors",
    "coupled_drag_regressors",
    "net_buoyancy_regressors",
    "cob_offset_regressors",
    "added_mass_regressors",
    "thruster_asymmetry_regressors",
]


# --------------------------------------------------------------------------- the motion

@dataclass(frozen=True)
class Motion:
    """What the regressors are functions of, at n rows: ``nu`` (n, 6) body velocity [m/s, rad/s]
    (COM linear velocity and angular velocity, body frame); ``nu_r`` (n, 6) the velocity relative
    to the water (v - R^T v_c, w); ``R`` (n, 3, 3) world-from-body rotations; ``cmd`` (n, T)
    thruster commands in [-1, 1], each held to the next row, or None; ``vehicle`` the
    :class:`~corl_warp.vehicle.Vehicle` (water, volume, thrusters)."""

    vehicle: object
    nu: np.ndarray
    nu_r: np.ndarray
    R: np.ndarray
    cmd: np.ndarray | None = None


def relative_velocity(nu: np.ndarray, R: np.ndarray, v_c) -> np.ndarray:
    """(n, 6) nu_r = (v - R^T v_c, w) for body velocities ``nu`` (n, 6), rotations ``R`` (n, 3, 3)
    and a world-frame current ``v_c`` (3,) [m/s] (None: no current)."""
    nu_r = np.array(nu, dtype=np.float64, copy=True)
    if v_c is not None:
        nu_r[:, :3] -= np.einsum("nji,j->ni", R, np.asarray(v_c, dtype=np.float64).reshape(3))
    return nu_r


def motion_at(model, states: np.ndarray, cmd: np.ndarray | None = None, R: np.ndarray | None = None) -> Motion:
    """The :class:`Motion` of states (n, 13) (x y z, qx qy qz qw, u v w p q r) under ``model``'s
    current; ``R`` the states' rotations when already computed."""
    R = quat_to_matrix(states[:, 3:7]) if R is None else R
    nu = states[:, 7:13]
    return Motion(model.vehicle, nu, relative_velocity(nu, R, param_array(model, "current", "v_c")), R, cmd)


# --------------------------------------------------------------------------- parameters

def value_key(effect: str, param: str) -> str:
    """The key of ``effect.param`` in ``Effect.values``: ``linear_drag.d`` (both directions) is
    stored as ``d_pos`` (equal to ``d_neg``); every other parameter under its own name."""
    return "d_pos" if (effect, param) == ("linear_drag", "d") else param


def param_array(model, effect: str, param: str | None = None, default=None) -> np.ndarray:
    """``model``'s value of ``effect.param`` (float64, in the parameter's shape; row 0 of per-world
    values), or, when the model lacks the effect, ``default`` (None: the effect's neutral value,
    :attr:`FitSpec.default`). ``param`` None: the effect's default parameter. Scalars come back
    as 0-d arrays (``float(...)`` them)."""
    param = FIT_SPECS[effect].params[0] if param is None else param
    key = value_key(effect, param)
    e = model.effect(effect)
    if e is not None and key in e.values:
        return np.asarray(e.values[key], dtype=np.float64)[0]
    if default is not None:
        return np.asarray(default, dtype=np.float64)
    from ..effects import EFFECTS

    return np.full(EFFECTS[effect].param(key).shape, FIT_SPECS[effect].default, dtype=np.float64)


def param_label(effect: str, param: str, idx: tuple, shape: tuple) -> str:
    """Name of one scalar coefficient: ``net_buoyancy.delta_B``, ``linear_drag.d[u]`` (6 axes),
    ``cob_offset.delta_r[x]`` (3 components), ``coupled_drag.C[2,5]``."""
    if not shape:
        return f"{effect}.{param}"
    if shape == (6,):
        return f"{effect}.{param}[{AXES[idx[0]]}]"
    if shape == (3,):
        return f"{effect}.{param}[{'xyz'[idx[0]]}]"
    return f"{effect}.{param}[{','.join(map(str, idx))}]"


def param_labels(effect: str, param: str, shape: tuple | None = None) -> list[str]:
    """:func:`param_label` of every scalar of ``effect.param`` (of ``shape``; None: the parameter's
    declared shape), in ``numpy.ndindex`` order."""
    if shape is None:
        from ..effects import EFFECTS

        shape = EFFECTS[effect].param(param).shape
    return [param_label(effect, param, idx, shape) for idx in (np.ndindex(*shape) if shape else [()])]


# --------------------------------------------------------------------------- regressors

def linear_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) body wrench per unit d_i (``d``), d_pos,i or d_neg,i: -nu_r,i on axis i, where it applies."""
    sel = {"d": np.ones_like(m.nu_r), "d_pos": m.nu_r > 0, "d_neg": m.nu_r <= 0}[param]
    out = np.zeros((len(m.nu_r), 6, 6))
    out[:, np.arange(6), np.arange(6)] = -m.nu_r * sel
    return out


def quadratic_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) body wrench per unit c_i: -|nu_r,i| nu_r,i on axis i."""
    out = np.zeros((len(m.nu_r), 6, 6))
    out[:, np.arange(6), np.arange(6)] = -np.abs(m.nu_r) * m.nu_r
    return out


def coupled_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 126, 6) body wrench per unit C[k, p] (index k * 21 + p): -phi_p(nu_r) on axis k."""
    from ..effects.coupled_drag import COUPLED_PAIRS

    n = len(m.nu_r)
    phi = np.stack([m.nu_r[:, i] * m.nu_r[:, j] for i, j in COUPLED_PAIRS], axis=1)  # (n, 21)
    out = np.zeros((n, 6, 21, 6))
    for k in range(6):
        out[:, k, :, k] = -phi
    return out.reshape(n, 126, 6)


def net_buoyancy_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 1, 6) body wrench per unit delta_B [N]: the force R^T e_z (world up in the body frame)."""
    out = np.zeros((len(m.R), 1, 6))
    out[:, 0, :3] = m.R[:, 2, :]  # R^T e_z is the third row of R
    return out


def cob_offset_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 3, 6) body wrench per unit delta_r_k [m]: the moment e_k x R^T (0, 0, rho g V)."""
    v = m.vehicle
    up = v.water_density * v.gravity * v.volume * m.R[:, 2, :]
    out = np.zeros((len(m.R), 3, 6))
    for k in range(3):
        out[:, k, 3:] = np.cross(np.eye(3)[k], up)
    return out


def added_mass_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) C_A(e_m) nu_r per unit added mass m_a,m [kg, kg m^2] on axis m (the Coriolis part;
    the inertia part e_m nu_dot,m is the weak form's, :meth:`~corl_warp.sysid.weakform.WeakForm.linear_columns`)."""
    n = len(m.nu)
    vr, w = m.nu_r[:, :3], m.nu[:, 3:]
    out = np.zeros((n, 6, 6))
    for k in range(3):
        a = np.zeros((n, 3))
        a[:, k] = vr[:, k]
        out[:, k, :3] = np.cross(w, a)
        out[:, k, 3:] = np.cross(vr, a)
        b = np.zeros((n, 3))
        b[:, k] = w[:, k]
        out[:, k + 3, 3:] = np.cross(w, b)
    return out


def thruster_asymmetry_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 1, T) thrust [N] of each thruster per unit k_rev at the row's command: the nominal
    reverse curve where the command is negative, else 0 (held over the row's interval)."""
    return np.where(m.cmd < 0, thrust_curve(m.vehicle, m.cmd, 1.0), 0.0)[:, None, :]


# --------------------------------------------------------------------------- the table

@dataclass(frozen=True)
class FitSpec:
    """How one effect is fitted.

    ``params``: its fittable parameters (the first is the one ``--free EFFECT`` means);
    ``default``: the neutral value of every coefficient (the effect then adds nothing; the value a
    diagnosis measures a missing effect from); ``scale``: the coefficients' typical magnitude in
    their units (finite-difference steps, starting values off a bound, the optimiser's x_scale);
    ``linear``: the equations of motion are linear in the coefficients (see the module docstring);
    ``regressor``: ``(param, Motion) -> (n, P, k)`` for a linear effect, else None; ``enters``: what
    the regressor is, ``"wrench"`` (k = 6, the body wrench [N, N m] about the COM), ``"inertia"``
    (added mass: k = 6, the C_A part; the weak form adds the inertia part) or ``"thrust"`` (k = T,
    thrust [N] per thruster at the row's command, through the allocation matrix and the lag)."""

    params: tuple[str, ...]
    default: float
    scale: float
    linear: bool
    regressor: Callable[[str, Motion], np.ndarray] | None = None
    enters: str = "wrench"


FIT_SPECS: dict[str, FitSpec] = {
    "linear_drag": FitSpec(("d", "d_pos", "d_neg"), 0.0, 1.0, True, linear_drag_regressors),
    "quadratic_drag": FitSpec(("c",), 0.0, 1.0, True, quadratic_drag_regressors),
    "coupled_drag": FitSpec(("C",), 0.0, 1.0, True, coupled_drag_regressors),
    "net_buoyancy": FitSpec(("delta_B",), 0.0, 1.0, True, net_buoyancy_regressors),
    "added_mass": FitSpec(("m_a",), 0.0, 0.1, True, added_mass_regressors, "inertia"),
    "cob_offset": FitSpec(("delta_r",), 0.0, 0.005, True, cob_offset_regressors),
    "thruster_asymmetry": FitSpec(("k_rev",), 1.0, 0.5, True, thruster_asymmetry_regressors, "thrust"),
    "current": FitSpec(("v_c",), 0.0, 0.05, False),
    "thruster_lag": FitSpec(("tau_lag",), 0.0, 0.05, False),
}
#: the effects whose equations of motion are linear in their coefficients, and the others
LINEAR_EFFECTS = tuple(name for name, s in FIT_SPECS.items() if s.linear)
NONLINEAR_EFFECTS = tuple(name for name, s in FIT_SPECS.items() if not s.linear)


def effect_regressors(effect: str, param: str, motion: Motion) -> np.ndarray:
    """(n, P, k) regressors of ``effect.param`` at ``motion`` (see :class:`FitSpec`); raises
    :class:`InputError` for an effect or parameter that is not linear."""
    spec = FIT_SPECS.get(effect)
    if spec is None or spec.regressor is None or param not in spec.params:
        raise InputError(f"'{effect}.{param}' has no linear form (linear effects: {', '.join(LINEAR_EFFECTS)})")
    return spec.regressor(param, motion)
