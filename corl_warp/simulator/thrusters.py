"""Thrusters: geometry, dead band, thrust curve, optional first-order lag and reverse asymmetry.

Command a in [-1, 1] (clipped here). With dead band d and s = (|a| - d) / (1 - d):
thrust = max_forward * s^e for a > d, -k_rev * max_reverse * s^e for a < -d, else 0.
With ``thruster_lag`` (tau > 0) the thrust follows that value through T' = (T_cmd - T) / tau,
integrated exactly over each substep: T += (T_cmd - T) (1 - exp(-dt / tau)).
Thrust acts along the thruster's direction at its position; the moment is about the COM.
"""

from __future__ import annotations

import warp as wp

from ..effects import Effect, Param, register
from .frames import add_body_wrench

__all__ = ["ThrusterLag", "ThrusterAsymmetry", "eval_thrusters", "thrust_curve"]


@wp.func
def thrust_curve(a: float, dead_band: float, max_fwd: float, max_rev: float, exponent: float):
    """Thrust [N] for a command a (already clipped to [-1, 1])."""
    mag = wp.abs(a)
    if mag <= dead_band:
        return 0.0
    s = wp.pow((mag - dead_band) / (1.0 - dead_band), exponent)
    if a > 0.0:
        return max_fwd * s
    return -max_rev * s


@wp.kernel
def thruster_kernel(
    # Model:
    body_com: wp.array[wp.vec3],
    t_pos: wp.array[wp.vec3],
    t_dir: wp.array[wp.vec3],
    t_dead_band: wp.array[float],
    t_max_fwd: wp.array[float],
    t_max_rev: wp.array[float],
    t_exponent: wp.array[float],
    # Parameters (per world):
    k_rev: wp.array[float],
    tau_lag: wp.array[float],
    # State in:
    body_q: wp.array[wp.transform],
    commands: wp.array2d[float],
    dt: float,
    # State in/out:
    thrust: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    com = body_com[i]
    kr = k_rev[i % k_rev.shape[0]]
    tau = tau_lag[i % tau_lag.shape[0]]
    alpha = float(1.0)
    if tau > 0.0:
        alpha = 1.0 - wp.exp(-dt / tau)
    f = wp.vec3(0.0)
    t = wp.vec3(0.0)
    for j in range(t_pos.shape[0]):
        a = wp.clamp(commands[i, j], -1.0, 1.0)
        target = thrust_curve(a, t_dead_band[j], t_max_fwd[j], kr * t_max_rev[j], t_exponent[j])
        value = thrust[i, j] + (target - thrust[i, j]) * alpha
        thrust[i, j] = value
        fj = t_dir[j] * value
        f += fj
        t += wp.cross(t_pos[j] - com, fj)
    add_body_wrench(body_f, i, body_q[i], f, t)


def eval_thrusters(sim, state, dt: float) -> None:
    th = sim.thruster_arrays
    wp.launch(thruster_kernel, dim=sim.num_worlds,
              inputs=[sim.model.body_com, th["pos"], th["dir"], th["dead_band"], th["max_fwd"], th["max_rev"],
                      th["exponent"], sim.k_rev, sim.tau_lag, state.body_q, sim.commands, dt],
              outputs=[sim.thrust, state.body_f], device=sim.device)


@register
class ThrusterLag(Effect):
    """Each thrust follows its commanded value through a first-order lag of time constant tau_lag."""

    name = "thruster_lag"
    role = "config"
    params = (Param("tau_lag", (), "s", "thrust time constant", lo=0.0),)

    def defaults(self, vehicle):
        return {"tau_lag": 0.0}

    def bind(self, sim):
        super().bind(sim)
        sim.set_world_param("tau_lag", self.world_values("tau_lag", sim.num_worlds))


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
        sim.set_world_param("k_rev", self.world_values("k_rev", sim.num_worlds))
