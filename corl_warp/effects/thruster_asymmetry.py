"""``thruster_asymmetry``: reverse thrust is k_rev times the nominal reverse curve.

The thruster kernel (:mod:`corl_warp.simulator.thrusters`) reads k_rev from
:class:`~corl_warp.effects.params.ThrusterParams`, which this effect writes.
"""

from __future__ import annotations

from .base import Effect, Param, register

__all__ = ["ThrusterAsymmetry"]


@register
class ThrusterAsymmetry(Effect):
    """Reverse thrust is k_rev times the nominal reverse curve."""

    name = "thruster_asymmetry"
    role = "config"
    params = (Param("k_rev", (), "-", "reverse-thrust factor", lo=0.0),)

    def defaults(self, vehicle):
        return {"k_rev": 1.0}

    def bind(self, sim):
        super().bind(sim)
        sim.thruster_params.set_k_rev(self.world_values("k_rev", sim.num_worlds))
