"""``buoyancy``: the buoyant force rho g V, world-vertical, at the centre of buoyancy.

Weight (m g, world -z at the COM) is the simulator's own and is applied with the added-mass
fold (:mod:`corl_warp.simulator.dynamics`); Newton runs with zero gravity.
"""

from __future__ import annotations

import warp as wp

from .arrays import float_rows, vec3_rows
from .base import Effect, Param, register
from .frames import add_body_wrench, world_up_in_body

__all__ = ["Buoyancy", "eval_buoyancy", "buoyancy_wrench"]


# -- physics -------------------------------------------------------------------------------
@wp.func
def buoyancy_wrench(up_b: wp.vec3, lift: float, r_b: wp.vec3):
    """Body-frame force R^T (0, 0, lift) [N] acting at r_b [m] from the COM, and its moment."""
    f = up_b * lift
    return f, wp.cross(r_b, f)


# -- kernel --------------------------------------------------------------------------------
@wp.kernel
def buoyancy_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    # Parameters (per world, row 0 broadcasts):
    volume: wp.array[float],
    cob: wp.array[wp.vec3],
    rho_g: float,
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    f, t = buoyancy_wrench(world_up_in_body(q), rho_g * volume[i % volume.shape[0]], cob[i % cob.shape[0]])
    add_body_wrench(body_f, i, q, f, t)


# -- launcher ------------------------------------------------------------------------------
def eval_buoyancy(state, volume: wp.array, cob: wp.array, rho_g: float, body_f: wp.array) -> None:
    """Add the buoyancy of displaced volume ``volume`` [m^3] (W,) at ``cob`` [m, body frame, from
    the COM] (W,) with ``rho_g`` [N/m^3] to ``body_f``."""
    wp.launch(buoyancy_kernel, dim=len(state.body_q), inputs=[state.body_q, volume, cob, rho_g], outputs=[body_f],
              device=body_f.device)


# -- effect --------------------------------------------------------------------------------
@register
class Buoyancy(Effect):
    """f = R^T (0, 0, rho g V) at the COB; moment r_b x f. rho, g from the vehicle's water.

    Once bound, ``volume_array`` (W,) [m^3] and ``cob_array`` (W,) vec3 [m, body frame, from the
    COM] are the device arrays the kernel reads (W = 1 or one row per world); writing into them
    in place (domain randomisation) keeps a captured CUDA graph valid.
    """

    name = "buoyancy"
    role = "hydrostatic"
    params = (
        Param("volume", (), "m^3", "displaced volume V", lo=0.0),
        Param("cob", (3,), "m", "centre of buoyancy relative to the COM, body frame r_b"),
    )

    def defaults(self, vehicle):
        return {"volume": vehicle.volume, "cob": vehicle.cob_from_com}

    def bind(self, sim):
        super().bind(sim)
        n = sim.num_worlds
        self.volume_array = float_rows(self.world_values("volume", n), sim.device)
        self.cob_array = vec3_rows(self.world_values("cob", n), sim.device)
        self._rho_g = float(self.vehicle.water_density * self.vehicle.gravity)

    def apply(self, model, state, params):
        eval_buoyancy(state, self.volume_array, self.cob_array, self._rho_g, state.body_f)
