"""``cob_offset``: the restoring moment of a centre of buoyancy displaced by delta_r."""

from __future__ import annotations

import numpy as np
import warp as wp

from .arrays import vec3_rows
from .base import Effect, Param, register
from .buoyancy import buoyancy_wrench
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, world_up_in_body

__all__ = ["CobOffset", "eval_cob_offset", "cob_offset_regressors"]


@wp.kernel
def cob_offset_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    # Parameters:
    delta_r: wp.array[wp.vec3],
    lift: float,
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    f, t = buoyancy_wrench(world_up_in_body(q), lift, delta_r[i % delta_r.shape[0]])
    add_body_wrench(body_f, i, q, wp.vec3(0.0), t)


def eval_cob_offset(state, delta_r: wp.array, lift: float, body_f: wp.array) -> None:
    """Add the moment delta_r x R^T (0, 0, lift) [N m] (``delta_r`` [m, body frame] (W,),
    ``lift`` = rho g V [N]) to ``body_f``."""
    wp.launch(cob_offset_kernel, dim=len(state.body_q), inputs=[state.body_q, delta_r, lift], outputs=[body_f],
              device=body_f.device)


def cob_offset_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 3, 6) body wrench per unit delta_r_k [m]: the moment e_k x R^T (0, 0, rho g V)."""
    v = m.vehicle
    up = v.water_density * v.gravity * v.volume * m.R[:, 2, :]
    out = np.zeros((len(m.R), 3, 6))
    for k in range(3):
        out[:, k, 3:] = np.cross(np.eye(3)[k], up)
    return out


@register
class CobOffset(Effect):
    """Moment delta_r x R^T (0, 0, rho g V): the COB is not where the model says."""

    name = "cob_offset"
    role = "hydrostatic"
    params = (Param("delta_r", (3,), "m", "COB displacement, body frame"),)
    fit = FitSpec(("delta_r",), default=0.0, scale=0.005, regressor=cob_offset_regressors)

    def bind(self, sim):
        super().bind(sim)
        self._dr = vec3_rows(self.world_values("delta_r", sim.num_worlds), sim.device)
        self._lift = float(self.vehicle.water_density * self.vehicle.gravity * self.vehicle.volume)

    def apply(self, model, state, params):
        eval_cob_offset(state, self._dr, self._lift, state.body_f)
