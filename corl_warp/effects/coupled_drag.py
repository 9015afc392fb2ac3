"""``coupled_drag``: tau = -C phi(nu_r), phi the 21 products nu_r,i nu_r,j (i <= j) of the velocity
relative to the water (body frame), in the order (0,0), (0,1), ..., (0,5), (1,1), ..., (5,5)
(:data:`COUPLED_PAIRS`)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .arrays import matrix_rows
from .base import Effect, Param, register
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, relative_twist

__all__ = ["CoupledDrag", "COUPLED_PAIRS", "eval_coupled_drag", "coupled_drag_regressors"]

COUPLED_PAIRS = [(i, j) for i in range(6) for j in range(i, 6)]


@wp.func
def twist_component(v: wp.vec3, w: wp.vec3, k: int):
    if k < 3:
        return v[k]
    return w[k - 3]


@wp.kernel
def coupled_drag_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6 * 21), row-major C[axis, pair]:
    C: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ic = i % C.shape[0]
    tau = wp.spatial_vector()
    p = int(0)
    for a in range(6):
        na = twist_component(v, w, a)
        for b in range(a, 6):
            phi = na * twist_component(v, w, b)
            for k in range(6):
                tau[k] = tau[k] - C[ic, k * 21 + p] * phi
            p += 1
    add_body_wrench(body_f, i, q, wp.spatial_top(tau), wp.spatial_bottom(tau))


def eval_coupled_drag(state, params, C: wp.array, body_f: wp.array) -> None:
    """Add the coupled drag with coefficients ``C`` (W, 6 * 21) [SI] on the velocity relative to
    ``params.current`` to ``body_f``."""
    wp.launch(coupled_drag_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, params.current, C],
              outputs=[body_f], device=body_f.device)


def coupled_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 126, 6) body wrench per unit C[k, p] (index k * 21 + p): -phi_p(nu_r) on axis k."""
    n = len(m.nu_r)
    phi = np.stack([m.nu_r[:, i] * m.nu_r[:, j] for i, j in COUPLED_PAIRS], axis=1)  # (n, 21)
    out = np.zeros((n, 6, 21, 6))
    for k in range(6):
        out[:, k, :, k] = -phi
    return out.reshape(n, 126, 6)


@register
class CoupledDrag(Effect):
    """tau = -C phi(nu_r): 6 x 21 coefficients on the pairwise velocity products."""

    name = "coupled_drag"
    role = "hydrodynamic"
    params = (Param("C", (6, 21), "SI", "coefficients on phi = (nu_i nu_j, i <= j)"),)
    fit = FitSpec(("C",), default=0.0, scale=1.0, regressor=coupled_drag_regressors)

    def bind(self, sim):
        super().bind(sim)
        self._C = matrix_rows(self.world_values("C", sim.num_worlds), sim.device)

    def apply(self, model, state, params):
        eval_coupled_drag(state, params, self._C, state.body_f)
