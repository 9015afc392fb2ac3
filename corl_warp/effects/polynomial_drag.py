"""``polynomial_drag``: selected monomial terms of the relative velocity, with a coefficient per axis.

tau_i = -sum_k c[i, k] phi_k(nu_r) over the library :data:`POLY_TERMS` of each velocity component x
(u, v, w, p, q, r, relative to the water): x, x|x| and x^3, 18 terms in all. ``mask`` (6 x 18, 0 or 1)
says which coefficients are fitted (the terms a diagnosis proposed for a residual outside the
vocabulary, docs/diagnosis.md); the wrench uses ``c`` alone (a coefficient outside the mask is 0
unless given). A model file names the terms through ``c`` and ``mask`` rows; :data:`POLY_TERMS`
gives the column order.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError
from .arrays import matrix_rows
from .base import Effect, Param, register
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, relative_twist

__all__ = ["POLY_COMPONENTS", "POLY_POWERS", "POLY_TERMS", "PolynomialDrag", "eval_polynomial_drag",
           "poly_features", "polynomial_drag_regressors"]

POLY_COMPONENTS = ("u", "v", "w", "p", "q", "r")
POLY_POWERS = ("{x}", "{x}|{x}|", "{x}^3")  # per component, in this order
#: the 18 library terms, component-major: u, u|u|, u^3, v, v|v|, ...
POLY_TERMS = tuple(p.format(x=c) for c in POLY_COMPONENTS for p in POLY_POWERS)
K = len(POLY_TERMS)


def poly_features(nu_r: np.ndarray) -> np.ndarray:
    """(n, 18) the library terms :data:`POLY_TERMS` of relative velocities ``nu_r`` (n, 6)."""
    x = np.asarray(nu_r, dtype=np.float64)
    out = np.empty((len(x), 6, 3))
    out[:, :, 0] = x
    out[:, :, 1] = x * np.abs(x)
    out[:, :, 2] = x ** 3
    return out.reshape(len(x), K)


@wp.kernel
def polynomial_drag_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6 * 18), row-major (axis, term):
    c: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ic = i % c.shape[0]
    tau = wp.spatial_vector()
    for j in range(6):
        x = float(0.0)
        if j < 3:
            x = v[j]
        else:
            x = w[j - 3]
        ax = wp.abs(x)
        for a in range(6):
            base = a * 18 + j * 3
            tau[a] = tau[a] - (c[ic, base] * x + c[ic, base + 1] * x * ax + c[ic, base + 2] * x * x * x)
    add_body_wrench(body_f, i, q, wp.vec3(tau[0], tau[1], tau[2]), wp.vec3(tau[3], tau[4], tau[5]))


def eval_polynomial_drag(state, params, c: wp.array, body_f: wp.array) -> None:
    """Add the polynomial drag with coefficients ``c`` (W, 6 * 18) on the velocity relative to
    ``params.current`` to ``body_f``."""
    wp.launch(polynomial_drag_kernel, dim=len(state.body_q),
              inputs=[state.body_q, state.body_qd, params.current, c], outputs=[body_f], device=body_f.device)


def polynomial_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6 * 18, 6) body wrench per unit c[i, k]: -phi_k(nu_r) on axis i."""
    phi = poly_features(m.nu_r)  # (n, K)
    out = np.zeros((len(phi), 6, K, 6))
    for a in range(6):
        out[:, a, :, a] = -phi
    return out.reshape(len(phi), 6 * K, 6)


def _active(effect: "PolynomialDrag", param: str) -> np.ndarray:
    return np.asarray(effect.values["mask"][0], dtype=bool)


@register
class PolynomialDrag(Effect):
    """tau_i = -sum_k c[i, k] phi_k(nu_r) over the 18 terms of :data:`POLY_TERMS`; ``mask`` the fitted ones."""

    name = "polynomial_drag"
    role = "hydrodynamic"
    params = (
        Param("c", (6, K), "SI", "coefficient of each library term (columns POLY_TERMS) on each wrench axis"),
        Param("mask", (6, K), "-", "1 where the coefficient is fitted (the selected terms), else 0", lo=0.0, hi=1.0),
    )
    fit = FitSpec(("c",), default=0.0, scale=1.0, regressor=polynomial_drag_regressors, active=_active)

    def defaults(self, vehicle):
        return {"c": np.zeros((6, K)), "mask": np.zeros((6, K))}

    def _resolve_alternatives(self, given):
        given = dict(given)
        if "mask" not in given and "c" in given:  # the terms given are the selected ones
            c = np.asarray(given["c"], dtype=np.float64)
            if c.shape[-2:] == (6, K):
                given["mask"] = (c != 0).astype(np.float64)
        if "mask" in given:
            m = np.asarray(given["mask"], dtype=np.float64)
            if not np.all((m == 0) | (m == 1)):
                raise InputError(f"{self.where}: parameter 'mask' must be 0 or 1 everywhere")
        return given

    def bind(self, sim):
        super().bind(sim)
        c = self.world_values("c", sim.num_worlds).reshape(-1, 6 * K)
        self._c = matrix_rows(c, sim.device)

    def apply(self, model, state, params):
        eval_polynomial_drag(state, params, self._c, state.body_f)
