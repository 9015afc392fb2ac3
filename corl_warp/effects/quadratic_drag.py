"""``quadratic_drag``: tau_i = -c_i |nu_r,i| nu_r,i on the velocity relative to the water (body frame)."""

from __future__ import annotations

import numpy as np
import warp as wp

from .arrays import matrix_rows
from .base import Effect, Param, register
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, relative_twist

__all__ = ["QuadraticDrag", "eval_quadratic_drag", "quadratic_drag_regressors"]


@wp.kernel
def quadratic_drag_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6):
    c: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ic = i % c.shape[0]
    f = wp.vec3(0.0)
    t = wp.vec3(0.0)
    for k in range(3):
        f[k] = -c[ic, k] * wp.abs(v[k]) * v[k]
        t[k] = -c[ic, k + 3] * wp.abs(w[k]) * w[k]
    add_body_wrench(body_f, i, q, f, t)


def eval_quadratic_drag(state, params, c: wp.array, body_f: wp.array) -> None:
    """Add the quadratic drag with coefficients ``c`` (W, 6) [N s^2/m^2, N m s^2/rad^2] on the
    velocity relative to ``params.current`` to ``body_f``."""
    wp.launch(quadratic_drag_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, params.current, c],
              outputs=[body_f], device=body_f.device)


def quadratic_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) body wrench per unit c_i: -|nu_r,i| nu_r,i on axis i."""
    out = np.zeros((len(m.nu_r), 6, 6))
    out[:, np.arange(6), np.arange(6)] = -np.abs(m.nu_r) * m.nu_r
    return out


@register
class QuadraticDrag(Effect):
    """tau_i = -c_i |nu_r,i| nu_r,i."""

    name = "quadratic_drag"
    role = "hydrodynamic"
    params = (Param("c", (6,), "N s^2/m^2, N m s^2/rad^2", "quadratic drag per axis", lo=0.0),)
    fit = FitSpec(("c",), default=0.0, scale=1.0, regressor=quadratic_drag_regressors)

    def bind(self, sim):
        super().bind(sim)
        self._c = matrix_rows(self.world_values("c", sim.num_worlds), sim.device)

    def apply(self, model, state, params):
        eval_quadratic_drag(state, params, self._c, state.body_f)
