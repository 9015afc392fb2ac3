"""``current``: a uniform water current v_c (world frame).

Drag and added mass see the velocity relative to the water, nu_r = (v - R^T v_c, w); the effect
writes v_c into :class:`~corl_warp.effects.params.HydroParams`, which those kernels read.
"""

from __future__ import annotations

from .base import Effect, Param, register
from .fitting import FitSpec

__all__ = ["Current"]


@register
class Current(Effect):
    """A uniform water current v_c (world frame): drag and added mass see nu_r = (v - R^T v_c, w)."""

    name = "current"
    role = "config"
    params = (Param("v_c", (3,), "m/s", "current velocity, world frame"),)
    fit = FitSpec(("v_c",), default=0.0, scale=0.05)  # nonlinear: it shifts nu_r inside drag and C_A

    def bind(self, sim):
        super().bind(sim)
        sim.hydro_params.set_current(self.world_values("v_c", sim.num_worlds))
