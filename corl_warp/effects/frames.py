"""Frame helpers shared by the effect kernels.

Newton's state (docs/spec/vehicle.md): ``body_q`` = body ORIGIN pose (p, quat xyzw),
``body_qd`` = (COM linear velocity, angular velocity), both world frame; ``body_f`` =
(force, torque about the COM), world frame. Hydrodynamics are computed in the body frame and
rotated into the world frame once, at the end of each kernel.
"""

from __future__ import annotations

import warp as wp

__all__ = ["relative_twist", "add_body_wrench", "world_up_in_body"]


@wp.func
def relative_twist(body_q: wp.transform, body_qd: wp.spatial_vector, v_current: wp.vec3):
    """Body-frame (v_r, w): COM velocity relative to the water [m/s] (current ``v_current``
    given in the world frame) and angular velocity [rad/s]."""
    rot = wp.transform_get_rotation(body_q)
    v = wp.quat_rotate_inv(rot, wp.spatial_top(body_qd) - v_current)
    w = wp.quat_rotate_inv(rot, wp.spatial_bottom(body_qd))
    return v, w


@wp.func
def world_up_in_body(body_q: wp.transform):
    """World +z expressed in the body frame, R^T e_z."""
    return wp.quat_rotate_inv(wp.transform_get_rotation(body_q), wp.vec3(0.0, 0.0, 1.0))


@wp.func
def add_body_wrench(body_f: wp.array[wp.spatial_vector], i: int, body_q: wp.transform, f_b: wp.vec3, t_b: wp.vec3):
    """Rotate a body-frame wrench (force [N], moment about the COM [N m]) to the world frame and add it."""
    rot = wp.transform_get_rotation(body_q)
    body_f[i] = body_f[i] + wp.spatial_vector(wp.quat_rotate(rot, f_b), wp.quat_rotate(rot, t_b))
