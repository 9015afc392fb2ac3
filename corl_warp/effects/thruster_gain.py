"""``thruster_gain``: each thruster's thrust is its gain g_j times the nominal curve.

One gain per thruster of the vehicle (any count): 1 nominal, between 0 and 1 a fouled or weak
thruster, 0 a failed one, < 0 one wired or mounted reversed. The thruster kernel
(:mod:`corl_warp.simulator.thrusters`) multiplies each thruster's target thrust by its gain, read
from :class:`~corl_warp.effects.params.ThrusterParams`, which this effect writes. The thrust is
linear in the gains (the lag is a linear filter of its target), so the effect has a regressor. A fit
frees the gains that depart from 1 (the thrusters a diagnosis named: a common scale on every thruster
is confounded with the drag and the inertia), or every gain when all are 1.
"""

from __future__ import annotations

import numpy as np

from ..thrust import thrust_curve
from .base import Effect, Param, register
from .fitting import FitSpec, Motion

__all__ = ["ThrusterGain", "thruster_gain_regressors", "GAIN_LIMIT"]

GAIN_LIMIT = 2.0  # [-] |gain| allowed (a reversed thruster is -1)


def thruster_gain_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, T, T) thrust [N] of each thruster per unit of each gain at the row's command: thruster j's
    nominal curve (with the model's reverse factor ``m.k_rev``) on the diagonal, held over the row's
    interval."""
    f = thrust_curve(m.vehicle, m.cmd, m.k_rev)  # (n, T)
    T = f.shape[1]
    out = np.zeros((len(f), T, T))
    out[:, np.arange(T), np.arange(T)] = f
    return out


def _active(effect: "ThrusterGain", param: str) -> np.ndarray:
    """The gains a fit frees: those that depart from 1 (the thrusters a diagnosis named), or every gain when
    all are 1 (a fit from scratch)."""
    g = np.asarray(effect.values["gain"][0], dtype=np.float64)
    off = g != 1.0
    return off if off.any() else np.ones_like(off)


@register
class ThrusterGain(Effect):
    """Thrust of thruster j is gain[j] times its nominal curve (one gain per thruster)."""

    name = "thruster_gain"
    role = "config"
    params = (Param("gain", (), "-", "thrust gain per thruster (1 nominal, 0 failed, < 0 reversed)",
                    lo=-GAIN_LIMIT, hi=GAIN_LIMIT, per_thruster=True),)
    fit = FitSpec(("gain",), default=1.0, scale=0.5, regressor=thruster_gain_regressors, enters="thrust",
                  active=_active)

    def bind(self, sim):
        super().bind(sim)
        sim.thruster_params.set_gain(self.world_values("gain", sim.num_worlds))
