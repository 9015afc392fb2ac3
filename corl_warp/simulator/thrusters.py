"""Thrusters: geometry, dead band, thrust curve, optional first-order lag, reverse asymmetry and gains.

The curve of docs/spec/vehicle.md (:mod:`corl_warp.thrust` is its numpy twin); the lag, the
reverse factor and the per-thruster gains are the ``thruster_lag``, ``thruster_asymmetry`` and
``thruster_gain`` effects, which write
:class:`~corl_warp.effects.params.ThrusterParams`.

Command a in [-1, 1] (clipped here). With dead band d and s = (|a| - d) / (1 - d):
thrust = max_forward * s^e for a > d, -k_rev * max_reverse * s^e for a < -d, else 0, times the
thruster's gain g_j (``thruster_gain``: 1 nominal, 0 failed, < 0 reversed).
With ``thruster_lag`` (tau > 0) the thrust follows that value through T' = (T_cmd - T) / tau,
integrated exactly over each substep: T += (T_cmd - T) (1 - exp(-dt / tau)).
Thrust acts along the thruster's direction at its position; the moment is about the COM.
"""

from __future__ import annotations

import warp as wp

from ..effects.frames import add_body_wrench

__all__ = ["eval_thrusters", "thrust_curve"]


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
    gain: wp.array2d[float],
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
    ig = i % gain.shape[0]
    alpha = float(1.0)
    if tau > 0.0:
        alpha = 1.0 - wp.exp(-dt / tau)
    f = wp.vec3(0.0)
    t = wp.vec3(0.0)
    for j in range(t_pos.shape[0]):
        a = wp.clamp(commands[i, j], -1.0, 1.0)
        target = gain[ig, j] * thrust_curve(a, t_dead_band[j], t_max_fwd[j], kr * t_max_rev[j], t_exponent[j])
        value = thrust[i, j] + (target - thrust[i, j]) * alpha
        thrust[i, j] = value
        fj = t_dir[j] * value
        f += fj
        t += wp.cross(t_pos[j] - com, fj)
    add_body_wrench(body_f, i, body_q[i], f, t)


def eval_thrusters(model, state, thrusters, control, dt: float, body_f: wp.array) -> None:
    """Advance ``control.thrust`` (N, T) [N] towards the thrust of ``control.commands`` (N, T) over
    ``dt`` [s] and add the thrusters' wrench to ``body_f``: geometry and per-world k_rev, tau_lag, gain
    from ``thrusters`` (:class:`~corl_warp.effects.params.ThrusterParams`), COM from Newton's ``model``."""
    th = thrusters
    wp.launch(thruster_kernel, dim=len(state.body_q),
              inputs=[model.body_com, th.pos, th.dir, th.dead_band, th.max_fwd, th.max_rev, th.exponent, th.k_rev,
                      th.tau_lag, th.gain, state.body_q, control.commands, dt],
              outputs=[control.thrust, body_f], device=body_f.device)
