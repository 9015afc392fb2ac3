"""``thruster_lag``: each thrust follows its commanded value through a first-order lag.

T' = (T_cmd - T) / tau_lag, integrated exactly over each substep by the thruster kernel
(:mod:`corl_warp.simulator.thrusters`); the effect writes tau_lag into
:class:`~corl_warp.effects.params.ThrusterParams`.
"""

from __future__ import annotations

from .base import Effect, Param, register
from .fitting import FitSpec

__all__ = ["ThrusterLag"]


@register
class ThrusterLag(Effect):
    """Each thrust follows its commanded value through a first-order lag of time constant tau_lag."""

    name = "thruster_lag"
    role = "config"
    params = (Param("tau_lag", (), "s", "thrust time constant", lo=0.0),)
    fit = FitSpec(("tau_lag",), default=0.0, scale=0.05)  # nonlinear: inside the lag's exponential

    def bind(self, sim):
        super().bind(sim)
        sim.thruster_params.set_tau_lag(self.world_values("tau_lag", sim.num_worlds))
