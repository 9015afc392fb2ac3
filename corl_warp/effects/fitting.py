"""How an effect is fitted: :class:`FitSpec`, declared on the effect class as ``fit``, and the
:class:`Motion` its regressor reads.

An effect is *linear* when the model's equations of motion (docs/spec/effects.md, body frame,
about the COM)

    (M_RB + M_A) nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r = tau(x, nu_r, cmd)

are linear in its coefficients: its contribution is then a *regressor*, a function of the
measured motion only, times the coefficients. A linear effect's module defines its regressor
(numpy, next to its kernel); the weak-form fit and the diagnosis (:mod:`corl_warp.sysid`,
:mod:`corl_warp.diagnose`) take their columns from it. Nonlinear effects (``current``,
``thruster_lag``) declare a :class:`FitSpec` without one.

Regressors have one signature, ``regressor(param, motion) -> (n, P, k)``: per row of
``motion`` and per scalar coefficient of ``param`` (P of them, in ``numpy.ndindex`` order of the
parameter's shape), the quantity the coefficient multiplies; :attr:`FitSpec.enters` says which
quantity that is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["FitSpec", "Motion", "relative_velocity"]


@dataclass(frozen=True)
class Motion:
    """What the regressors are functions of, at n rows: ``nu`` (n, 6) body velocity [m/s, rad/s]
    (COM linear velocity and angular velocity, body frame); ``nu_r`` (n, 6) the velocity relative
    to the water (v - R^T v_c, w); ``R`` (n, 3, 3) world-from-body rotations; ``cmd`` (n, T)
    thruster commands in [-1, 1], each held to the next row, or None; ``vehicle`` the
    :class:`~corl_warp.vehicle.Vehicle` (water, volume, thrusters); ``k_rev`` and ``gain`` (T,) the
    model's reverse-thrust factor and thruster gains (None: 1), which the thrust regressors of the
    other thruster effect scale by."""

    vehicle: object
    nu: np.ndarray
    nu_r: np.ndarray
    R: np.ndarray
    cmd: np.ndarray | None = None
    k_rev: float = 1.0
    gain: np.ndarray | None = None


def relative_velocity(nu: np.ndarray, R: np.ndarray, v_c) -> np.ndarray:
    """(n, 6) nu_r = (v - R^T v_c, w) for body velocities ``nu`` (n, 6), rotations ``R`` (n, 3, 3)
    and a world-frame current ``v_c`` (3,) [m/s] (None: no current)."""
    nu_r = np.array(nu, dtype=np.float64, copy=True)
    if v_c is not None:
        nu_r[:, :3] -= np.einsum("nji,j->ni", R, np.asarray(v_c, dtype=np.float64).reshape(3))
    return nu_r


@dataclass(frozen=True)
class FitSpec:
    """How one effect is fitted.

    ``params``: its fittable parameters (the first is the one ``--free EFFECT`` means);
    ``default``: the neutral value of every coefficient (the effect then adds nothing; the value a
    diagnosis measures a missing effect from); ``scale``: the coefficients' typical magnitude in
    their units (finite-difference steps, starting values off a bound, the optimiser's x_scale);
    ``regressor``: ``(param, Motion) -> (n, P, k)`` for a linear effect, None for a nonlinear one;
    ``enters``: what the regressor is, ``"wrench"`` (k = 6, the body wrench [N, N m] about the
    COM), ``"inertia"`` (added mass: k = 6, the C_A part; the weak form adds the inertia part) or
    ``"thrust"`` (k = T, thrust [N] per thruster at the row's command, through the allocation
    matrix and the lag); ``stored_as``: fittable parameters kept in ``Effect.values`` under
    another key (``linear_drag.d`` as ``d_pos``, equal to ``d_neg``); ``active``: which coefficients
    are fitted."""

    params: tuple[str, ...]
    default: float
    scale: float
    regressor: Callable[[str, Motion], np.ndarray] | None = None
    enters: str = "wrench"
    stored_as: dict[str, str] = field(default_factory=dict)
    #: ``(effect, param) -> bool array`` of the parameter's shape: the coefficients a fit frees (the others
    #: keep their values; ``polynomial_drag``'s selected terms), None: all
    active: Callable | None = None

    @property
    def linear(self) -> bool:
        """The equations of motion are linear in the coefficients (the effect has a regressor)."""
        return self.regressor is not None

    def value_key(self, param: str) -> str:
        """The key of ``param`` in ``Effect.values``."""
        return self.stored_as.get(param, param)
