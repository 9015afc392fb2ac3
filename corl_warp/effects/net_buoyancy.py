"""``net_buoyancy``: a world-vertical force delta_B at the COM, for a vehicle not exactly neutral."""

from __future__ import annotations

import numpy as np
import warp as wp

from .arrays import float_rows
from .base import Effect, Param, register
from .buoyancy import buoyancy_wrench
from .fitting import FitSpec, Motion
from .frames import add_body_wrench, world_up_in_body

__all__ = ["NetBuoyancy", "eval_net_buoyancy", "net_buoyancy_regressors"]


@wp.kernel
def net_buoyancy_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    # Parameters:
    delta_b: wp.array[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    f, t = buoyancy_wrench(world_up_in_body(q), delta_b[i % delta_b.shape[0]], wp.vec3(0.0))
    add_body_wrench(body_f, i, q, f, t)


def eval_net_buoyancy(state, delta_b: wp.array, body_f: wp.array) -> None:
    """Add the net upward force ``delta_b`` [N] (W,) at the COM to ``body_f``."""
    wp.launch(net_buoyancy_kernel, dim=len(state.body_q), inputs=[state.body_q, delta_b], outputs=[body_f],
              device=body_f.device)


def net_buoyancy_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 1, 6) body wrench per unit delta_B [N]: the force R^T e_z (world up in the body frame)."""
    out = np.zeros((len(m.R), 1, 6))
    out[:, 0, :3] = m.R[:, 2, :]  # R^T e_z is the third row of R
    return out


@register
class NetBuoyancy(Effect):
    """f = R^T (0, 0, delta_B) at the COM: the vehicle is not exactly neutral."""

    name = "net_buoyancy"
    role = "hydrostatic"
    params = (Param("delta_B", (), "N", "net upward force (buoyancy minus weight) not in the model"),)
    fit = FitSpec(("delta_B",), default=0.0, scale=1.0, regressor=net_buoyancy_regressors)

    def bind(self, sim):
        super().bind(sim)
        self._db = float_rows(self.world_values("delta_B", sim.num_worlds), sim.device)

    def apply(self, model, state, params):
        eval_net_buoyancy(state, self._db, state.body_f)
