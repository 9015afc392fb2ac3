"""``thruster_asymmetry``: reverse thrust is k_rev times the nominal reverse curve.

The thruster kernel (:mod:`corl_warp.simulator.thrusters`) reads k_rev from
:class:`~corl_warp.effects.params.ThrusterParams`, which this effect writes.
"""

from __future__ import annotations

import numpy as np

from ..thrust import thrust_curve
from .base import Effect, Param, register
from .fitting import FitSpec, Motion

__all__ = ["ThrusterAsymmetry", "thruster_asymmetry_regressors"]


def thruster_asymmetry_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 1, T) thrust [N] of each thruster per unit k_rev at the row's command: the nominal
    reverse curve (times the thruster's gain, ``m.gain``) where the command is negative, else 0 (held
    over the row's interval). The thrust is linear in k_rev because the lag is a linear filter of its
    target."""
    return np.where(m.cmd < 0, thrust_curve(m.vehicle, m.cmd, 1.0, m.gain), 0.0)[:, None, :]


@register
class ThrusterAsymmetry(Effect):
    """Reverse thrust is k_rev times the nominal reverse curve."""

    name = "thruster_asymmetry"
    role = "config"
    params = (Param("k_rev", (), "-", "reverse-thrust factor", lo=0.0),)
    fit = FitSpec(("k_rev",), default=1.0, scale=0.5, regressor=thruster_asymmetry_regressors, enters="thrust")

    def bind(self, sim):
        super().bind(sim)
        sim.thruster_params.set_k_rev(self.world_values("k_rev", sim.num_worlds))
