"""Rigid-body dynamics around Newton's integrator: weight, and added mass folded in exactly.

Newton runs with zero gravity; its rigid-body update turns the applied body-frame wrench
tau_app into M_RB nu' = tau_app - C_RB(nu) nu, with C_RB(nu) nu = (m w x v, w x I w).
This kernel runs after every other effect has added its wrench (tau_other, including the
weight added here) and replaces it by

    tau_app = C_RB(nu) nu + M_RB (M_RB + M_A)^-1 (tau_other - C_RB(nu) nu - C_A(nu_r) nu_r)

so that Newton's update yields exactly the acceleration of
(M_RB + M_A) nu' + C_RB(nu) nu + C_A(nu_r) nu_r = tau_other (docs/spec/effects.md).
No acceleration is ever differenced. C_A(nu_r) nu_r is
:func:`corl_warp.effects.added_mass.added_mass_coriolis`.
"""

from __future__ import annotations

import warp as wp

from ..effects.added_mass import added_mass_coriolis
from ..effects.frames import relative_twist

__all__ = ["eval_dynamics"]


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


def eval_dynamics(model, state, params, gravity: float, body_f: wp.array) -> None:
    """Add the weight m ``gravity`` (world -z, at the COM) to ``body_f`` and, where
    ``params.fold_added_mass``, replace it by the wrench that folds ``params.added_mass`` into
    Newton's rigid-body update (module docstring). Call after every other term is in ``body_f``."""
    wp.launch(dynamics_kernel, dim=len(state.body_q),
              inputs=[model.body_mass, model.body_inertia, gravity, state.body_q, state.body_qd, params.current,
                      params.added_mass, int(params.fold_added_mass)],
              outputs=[body_f], device=body_f.device)
