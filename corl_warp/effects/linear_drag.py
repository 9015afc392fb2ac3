"""``linear_drag``: tau_i = -d_i nu_r,i on the velocity relative to the water nu_r (body frame),
with d_pos when nu_r,i > 0 and d_neg otherwise."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError
from .arrays import matrix_rows
from .base import Effect, Param, register
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, relative_twist

__all__ = ["LinearDrag", "eval_linear_drag", "linear_drag_regressors"]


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


def eval_linear_drag(state, params, d_pos: wp.array, d_neg: wp.array, body_f: wp.array) -> None:
    """Add the linear drag with coefficients ``d_pos``, ``d_neg`` (W, 6) [N s/m, N m s/rad] on the
    velocity relative to ``params.current`` to ``body_f``."""
    wp.launch(linear_drag_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, params.current,
                                                                 d_pos, d_neg], outputs=[body_f], device=body_f.device)


def linear_drag_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) body wrench per unit d_i (``d``), d_pos,i or d_neg,i: -nu_r,i on axis i, where it applies."""
    sel = {"d": np.ones_like(m.nu_r), "d_pos": m.nu_r > 0, "d_neg": m.nu_r <= 0}[param]
    out = np.zeros((len(m.nu_r), 6, 6))
    out[:, np.arange(6), np.arange(6)] = -m.nu_r * sel
    return out


@register
class LinearDrag(Effect):
    """tau_i = -d_i nu_r,i; give ``d`` (both directions) or ``d_pos`` and ``d_neg``."""

    name = "linear_drag"
    role = "hydrodynamic"
    params = (
        Param("d", (6,), "N s/m, N m s/rad", "linear drag per axis, both directions", lo=0.0),
        Param("d_pos", (6,), "N s/m, N m s/rad", "linear drag per axis for nu_r,i > 0", lo=0.0),
        Param("d_neg", (6,), "N s/m, N m s/rad", "linear drag per axis for nu_r,i <= 0", lo=0.0),
    )
    fit = FitSpec(("d", "d_pos", "d_neg"), default=0.0, scale=1.0, regressor=linear_drag_regressors,
                  stored_as={"d": "d_pos"})

    def _resolve_alternatives(self, given):
        if "d" in given and ("d_pos" in given or "d_neg" in given):
            raise InputError(f"{self.where}: give either 'd' or 'd_pos' and 'd_neg', not both")
        if ("d_pos" in given) != ("d_neg" in given):
            raise InputError(f"{self.where}: 'd_pos' and 'd_neg' go together")
        if "d" in given:
            given = dict(given)
            given["d_pos"] = given["d_neg"] = self._validate(self.param("d"), given.pop("d"))
        return given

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

    def bind(self, sim):
        super().bind(sim)
        self._d_pos, self._d_neg = (matrix_rows(self.world_values(n, sim.num_worlds), sim.device)
                                    for n in ("d_pos", "d_neg"))

    def apply(self, model, state, params):
        eval_linear_drag(state, params, self._d_pos, self._d_neg, state.body_f)
