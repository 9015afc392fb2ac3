"""Hydrostatic effects: buoyancy (with the restoring moment), net buoyancy, COB offset.

Weight (m g, world -z at the COM) is the simulator's own and is applied in
:mod:`corl_warp.kernels.dynamics`; Newton runs with zero gravity.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..effects import Effect, Param, register
from .arrays import float_rows, vec3_rows
from .frames import add_body_wrench, world_up_in_body

__all__ = ["Buoyancy", "NetBuoyancy", "CobOffset", "eval_buoyancy"]


# -- physics -------------------------------------------------------------------------------
@wp.func
def buoyancy_wrench(up_b: wp.vec3, lift: float, r_b: wp.vec3):
    """Body-frame force R^T (0, 0, lift) [N] acting at r_b [m] from the COM, and its moment."""
    f = up_b * lift
    return f, wp.cross(r_b, f)


# -- kernels -------------------------------------------------------------------------------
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


# -- launchers -----------------------------------------------------------------------------
def eval_buoyancy(body_q, volume, cob, rho_g: float, body_f, device=None):
    wp.launch(buoyancy_kernel, dim=body_q.shape[0], inputs=[body_q, volume, cob, rho_g], outputs=[body_f],
              device=device)


# -- effects -------------------------------------------------------------------------------
@register
class Buoyancy(Effect):
    """f = R^T (0, 0, rho g V) at the COB; moment r_b x f. rho, g from the vehicle's water."""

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
        self._volume = float_rows(self.world_values("volume", n), sim.device)
        self._cob = vec3_rows(self.world_values("cob", n), sim.device)
        self._rho_g = float(self.vehicle.water_density * self.vehicle.gravity)

    def apply(self, sim, state):
        eval_buoyancy(state.body_q, self._volume, self._cob, self._rho_g, state.body_f, device=sim.device)


@register
class NetBuoyancy(Effect):
    """f = R^T (0, 0, delta_B) at the COM: the vehicle is not exactly neutral."""

    name = "net_buoyancy"
    role = "hydrostatic"
    params = (Param("delta_B", (), "N", "net upward force (buoyancy minus weight) not in the model"),)

    def defaults(self, vehicle):
        return {"delta_B": 0.0}

    def bind(self, sim):
        super().bind(sim)
        self._db = float_rows(self.world_values("delta_B", sim.num_worlds), sim.device)

    def apply(self, sim, state):
        wp.launch(net_buoyancy_kernel, dim=sim.num_worlds, inputs=[state.body_q, self._db], outputs=[state.body_f],
                  device=sim.device)


@register
class CobOffset(Effect):
    """Moment delta_r x R^T (0, 0, rho g V): the COB is not where the model says."""

    name = "cob_offset"
    role = "hydrostatic"
    params = (Param("delta_r", (3,), "m", "COB displacement, body frame"),)

    def defaults(self, vehicle):
        return {"delta_r": np.zeros(3)}

    def bind(self, sim):
        super().bind(sim)
        self._dr = vec3_rows(self.world_values("delta_r", sim.num_worlds), sim.device)
        self._lift = float(self.vehicle.water_density * self.vehicle.gravity * self.vehicle.volume)

    def apply(self, sim, state):
        wp.launch(cob_offset_kernel, dim=sim.num_worlds, inputs=[state.body_q, self._dr, self._lift],
                  outputs=[state.body_f], device=sim.device)
