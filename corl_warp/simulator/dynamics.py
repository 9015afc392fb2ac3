"""Rigid-body dynamics around Newton's integrator: weight, and added mass folded in exactly.

Newton runs with zero gravity; its rigid-body update turns the applied body-frame wrench
tau_app into M_RB nu' = tau_app - C_RB(nu) nu, with C_RB(nu) nu = (m w x v, w x I w).
This kernel runs after every other effect has added its wrench (tau_other, including the
weight added here) and replaces it by

    tau_app = C_RB(nu) nu + M_RB (M_RB + M_A)^-1 (tau_other - C_RB(nu) nu - C_A(nu_r) nu_r)

so that Newton's update yields exactly the acceleration of
(M_RB + M_A) nu' + C_RB(nu) nu + C_A(nu_r) nu_r = tau_other (shared/spec/effects.md).
No acceleration is ever differenced. Fossen's C_A(nu_r) nu_r with M_A = diag(A11, A22) is
(w x A11 v_r, v_r x A11 v_r + w x A22 w).
"""

from __future__ import annotations

import warp as wp

from ..effects import Effect, Param, register
from .frames import relative_twist

__all__ = ["AddedMass", "Current", "eval_dynamics", "added_mass_coriolis"]


@wp.func
def added_mass_coriolis(vr: wp.vec3, w: wp.vec3, a11: wp.vec3, a22: wp.vec3):
    """C_A(nu_r) nu_r, body frame: (force [N], moment [N m])."""
    av = wp.cw_mul(a11, vr)
    aw = wp.cw_mul(a22, w)
    return wp.cross(w, av), wp.cross(vr, av) + wp.cross(w, aw)


@wp.kernel
def dynamics_kernel(
    # Model:
    body_mass: wp.array[float],
    body_inertia: wp.array[wp.mat33],
    gravity: float,
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6):
    added_mass: wp.array2d[float],
    fold: int,
    # In/out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    m = body_mass[i]
    tau_w = body_f[i]
    f_w = wp.spatial_top(tau_w) + wp.vec3(0.0, 0.0, -m * gravity)
    t_w = wp.spatial_bottom(tau_w)
    if fold == 0:
        body_f[i] = wp.spatial_vector(f_w, t_w)
        return
    q = body_q[i]
    rot = wp.transform_get_rotation(q)
    inertia = body_inertia[i]
    v = wp.quat_rotate_inv(rot, wp.spatial_top(body_qd[i]))
    vr, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ia = i % added_mass.shape[0]
    a11 = wp.vec3(added_mass[ia, 0], added_mass[ia, 1], added_mass[ia, 2])
    a22 = wp.vec3(added_mass[ia, 3], added_mass[ia, 4], added_mass[ia, 5])
    crb_f = wp.cross(w, v) * m
    crb_t = wp.cross(w, inertia * w)
    ca_f, ca_t = added_mass_coriolis(vr, w, a11, a22)
    rhs_f = wp.quat_rotate_inv(rot, f_w) - crb_f - ca_f
    rhs_t = wp.quat_rotate_inv(rot, t_w) - crb_t - ca_t
    acc_f = wp.vec3(rhs_f[0] / (m + a11[0]), rhs_f[1] / (m + a11[1]), rhs_f[2] / (m + a11[2]))
    acc_t = wp.inverse(inertia + wp.diag(a22)) * rhs_t
    app_f = crb_f + acc_f * m
    app_t = crb_t + inertia * acc_t
    body_f[i] = wp.spatial_vector(wp.quat_rotate(rot, app_f), wp.quat_rotate(rot, app_t))


@wp.kernel
def added_mass_wrench_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    added_mass: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    """Steady-motion hydrodynamic load of added mass, -C_A(nu_r) nu_r (Munk moment), for wrench tables."""
    i = wp.tid()
    q = body_q[i]
    vr, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ia = i % added_mass.shape[0]
    a11 = wp.vec3(added_mass[ia, 0], added_mass[ia, 1], added_mass[ia, 2])
    a22 = wp.vec3(added_mass[ia, 3], added_mass[ia, 4], added_mass[ia, 5])
    f, t = added_mass_coriolis(vr, w, a11, a22)
    rot = wp.transform_get_rotation(q)
    body_f[i] = body_f[i] - wp.spatial_vector(wp.quat_rotate(rot, f), wp.quat_rotate(rot, t))


def eval_dynamics(sim, state) -> None:
    m = sim.model
    wp.launch(dynamics_kernel, dim=sim.num_worlds,
              inputs=[m.body_mass, m.body_inertia, sim.gravity, state.body_q, state.body_qd, sim.current,
                      sim.added_mass, int(sim.fold_added_mass)],
              outputs=[state.body_f], device=sim.device)


def eval_added_mass_wrench(sim, state) -> None:
    wp.launch(added_mass_wrench_kernel, dim=sim.num_worlds,
              inputs=[state.body_q, state.body_qd, sim.current, sim.added_mass], outputs=[state.body_f],
              device=sim.device)


@register
class AddedMass(Effect):
    """M_A = diag(m_a), folded into the equations of motion (see module docstring)."""

    name = "added_mass"
    role = "config"
    params = (Param("m_a", (6,), "kg, kg m^2", "diagonal added mass", lo=0.0),)

    def defaults(self, vehicle):
        return {"m_a": [0.0] * 6}

    def bind(self, sim):
        super().bind(sim)
        sim.set_world_param("added_mass", self.world_values("m_a", sim.num_worlds))


@register
class Current(Effect):
    """A uniform water current v_c (world frame): drag and added mass see nu_r = (v - R^T v_c, w)."""

    name = "current"
    role = "config"
    params = (Param("v_c", (3,), "m/s", "current velocity, world frame"),)

    def defaults(self, vehicle):
        return {"v_c": [0.0, 0.0, 0.0]}

    def bind(self, sim):
        super().bind(sim)
        sim.set_world_param("current", self.world_values("v_c", sim.num_worlds))
