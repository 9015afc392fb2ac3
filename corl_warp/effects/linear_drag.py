"""Diagonal and coupled drag on the velocity relative to the water, nu_r (body frame).

- ``linear_drag``: tau_i = -d_i nu_r,i, with d_pos when nu_r,i > 0 and d_neg otherwise.
- ``quadratic_drag``: tau_i = -c_i |nu_r,i| nu_r,i.
- ``coupled_drag``: tau = -C phi(nu_r), phi the 21 products nu_r,i nu_r,j (i <= j) in the
  order (0,0), (0,1), ..., (0,5), (1,1), ..., (5,5).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..effects import Effect, Param, register
from ..errors import InputError
from .arrays import matrix_rows
from .frames import add_body_wrench, relative_twist

__all__ = ["LinearDrag", "QuadraticDrag", "CoupledDrag", "COUPLED_PAIRS"]

COUPLED_PAIRS = [(i, j) for i in range(6) for j in range(i, 6)]


@wp.func
def twist_component(v: wp.vec3, w: wp.vec3, k: int):
    if k < 3:
        return v[k]
    return w[k - 3]


@wp.kernel
def linear_drag_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6):
    d_pos: wp.array2d[float],
    d_neg: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ip = i % d_pos.shape[0]
    ineg = i % d_neg.shape[0]
    f = wp.vec3(0.0)
    t = wp.vec3(0.0)
    for k in range(3):
        dv = wp.where(v[k] > 0.0, d_pos[ip, k], d_neg[ineg, k])
        dw = wp.where(w[k] > 0.0, d_pos[ip, k + 3], d_neg[ineg, k + 3])
        f[k] = -dv * v[k]
        t[k] = -dw * w[k]
    add_body_wrench(body_f, i, q, f, t)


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


class _DragEffect(Effect):
    role = "hydrodynamic"
    kernel = None
    array_params: tuple[str, ...] = ()

    def bind(self, sim):
        super().bind(sim)
        self._arrays = [matrix_rows(self.world_values(n, sim.num_worlds), sim.device) for n in self.array_params]

    def apply(self, sim, state):
        wp.launch(self.kernel, dim=sim.num_worlds, inputs=[state.body_q, state.body_qd, sim.current, *self._arrays],
                  outputs=[state.body_f], device=sim.device)


@register
class LinearDrag(_DragEffect):
    """tau_i = -d_i nu_r,i; give ``d`` (both directions) or ``d_pos`` and ``d_neg``."""

    name = "linear_drag"
    params = (
        Param("d", (6,), "N s/m, N m s/rad", "linear drag per axis, both directions", lo=0.0),
        Param("d_pos", (6,), "N s/m, N m s/rad", "linear drag per axis for nu_r,i > 0", lo=0.0),
        Param("d_neg", (6,), "N s/m, N m s/rad", "linear drag per axis for nu_r,i <= 0", lo=0.0),
    )
    kernel = linear_drag_kernel
    array_params = ("d_pos", "d_neg")

    def _resolve_alternatives(self, given):
        if "d" in given and ("d_pos" in given or "d_neg" in given):
            raise InputError(f"{self.where}: give either 'd' or 'd_pos' and 'd_neg', not both")
        if ("d_pos" in given) != ("d_neg" in given):
            raise InputError(f"{self.where}: 'd_pos' and 'd_neg' go together")
        if "d" in given:
            given = dict(given)
            given["d_pos"] = given["d_neg"] = self._validate(self.param("d"), given.pop("d"))
        return given

    def defaults(self, vehicle):
        return {"d_pos": np.zeros(6), "d_neg": np.zeros(6)}

    def to_toml_values(self):
        out = super().to_toml_values()
        if np.array_equal(self.values["d_pos"], self.values["d_neg"]):
            return {"d": out["d_pos"]}
        return out

    def set(self, name, value):
        if name == "d":
            super().set("d_pos", value)
            super().set("d_neg", value)
        else:
            super().set(name, value)


@register
class QuadraticDrag(_DragEffect):
    """tau_i = -c_i |nu_r,i| nu_r,i."""

    name = "quadratic_drag"
    params = (Param("c", (6,), "N s^2/m^2, N m s^2/rad^2", "quadratic drag per axis", lo=0.0),)
    kernel = quadratic_drag_kernel
    array_params = ("c",)

    def defaults(self, vehicle):
        return {"c": np.zeros(6)}


@register
class CoupledDrag(_DragEffect):
    """tau = -C phi(nu_r): 6 x 21 coefficients on the pairwise velocity products."""

    name = "coupled_drag"
    params = (Param("C", (6, 21), "SI", "coefficients on phi = (nu_i nu_j, i <= j)"),)
    kernel = coupled_drag_kernel
    array_params = ("C",)

    def defaults(self, vehicle):
        return {"C": np.zeros((6, 21))}
