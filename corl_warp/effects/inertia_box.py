"""MuJoCo's equivalent-inertia-box fluid model, on the velocity relative to the water.

The body is replaced by the box with its mass m and principal inertia (I0, I1, I2):
side b_i = sqrt(max(eps, I_j + I_k - I_i) * 6 / m). With d = (b0 + b1 + b2) / 3:
  viscous:   f = -3 pi d mu v,                     g = -pi d^3 mu w
  quadratic: f_i -= 0.5 rho b_j b_k |v_i| v_i,     g_i -= rho b_i (b_j^4 + b_k^4) |w_i| w_i / 64
(MuJoCo engine_passive.c, mj_inertiaBoxFluidModel). Principal axes are taken as the body axes
(diagonal inertia), which is how the vehicle USD describes them.
"""

from __future__ import annotations

import warp as wp

from .arrays import float_rows
from .base import WATER_PARAMS, Effect, register
from .frames import add_body_wrench, relative_twist

__all__ = ["InertiaBox", "box_sides", "eval_inertia_box"]

MJ_MINVAL = 1.0e-15


@wp.func
def box_sides(mass: float, inertia: wp.mat33):
    i0 = inertia[0, 0]
    i1 = inertia[1, 1]
    i2 = inertia[2, 2]
    s = 6.0 / mass
    return wp.vec3(
        wp.sqrt(wp.max(MJ_MINVAL, i1 + i2 - i0) * s),
        wp.sqrt(wp.max(MJ_MINVAL, i0 + i2 - i1) * s),
        wp.sqrt(wp.max(MJ_MINVAL, i0 + i1 - i2) * s),
    )


@wp.func
def inertia_box_wrench(v: wp.vec3, w: wp.vec3, b: wp.vec3, rho: float, mu: float):
    d = (b[0] + b[1] + b[2]) / 3.0
    f = v * (-3.0 * wp.pi * d * mu)
    g = w * (-wp.pi * d * d * d * mu)
    f[0] = f[0] - 0.5 * rho * b[1] * b[2] * wp.abs(v[0]) * v[0]
    f[1] = f[1] - 0.5 * rho * b[0] * b[2] * wp.abs(v[1]) * v[1]
    f[2] = f[2] - 0.5 * rho * b[0] * b[1] * wp.abs(v[2]) * v[2]
    b4 = wp.vec3(b[0] * b[0] * b[0] * b[0], b[1] * b[1] * b[1] * b[1], b[2] * b[2] * b[2] * b[2])
    g[0] = g[0] - rho * b[0] * (b4[1] + b4[2]) / 64.0 * wp.abs(w[0]) * w[0]
    g[1] = g[1] - rho * b[1] * (b4[0] + b4[2]) / 64.0 * wp.abs(w[1]) * w[1]
    g[2] = g[2] - rho * b[2] * (b4[0] + b4[1]) / 64.0 * wp.abs(w[2]) * w[2]
    return f, g


@wp.kernel
def inertia_box_kernel(
    # Model:
    body_mass: wp.array[float],
    body_inertia: wp.array[wp.mat33],
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters:
    rho: wp.array[float],
    mu: wp.array[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    b = box_sides(body_mass[i], body_inertia[i])
    f, g = inertia_box_wrench(v, w, b, rho[i % rho.shape[0]], mu[i % mu.shape[0]])
    add_body_wrench(body_f, i, q, f, g)


def eval_inertia_box(model, state, params, rho: wp.array, mu: wp.array, body_f: wp.array) -> None:
    """Add the inertia-box fluid wrench of each body (mass and inertia from Newton's ``model``) in
    water of density ``rho`` [kg/m^3] (W,) and viscosity ``mu`` [Pa s] (W,) moving at
    ``params.current`` to ``body_f``."""
    wp.launch(inertia_box_kernel, dim=len(state.body_q),
              inputs=[model.body_mass, model.body_inertia, state.body_q, state.body_qd, params.current, rho, mu],
              outputs=[body_f], device=body_f.device)


@register
class InertiaBox(Effect):
    """MuJoCo's equivalent inertia box (viscous + quadratic), numerically identical to MuJoCo's."""

    name = "inertia_box"
    role = "hydrodynamic"
    params = WATER_PARAMS

    def defaults(self, vehicle):
        return {"rho": vehicle.water_density, "mu": vehicle.water_viscosity}

    def bind(self, sim):
        super().bind(sim)
        self._rho = float_rows(self.world_values("rho", sim.num_worlds), sim.device)
        self._mu = float_rows(self.world_values("mu", sim.num_worlds), sim.device)

    def apply(self, model, state, params):
        eval_inertia_box(model, state, params, self._rho, self._mu, state.body_f)
