"""Conversions between Newton's state and the vehicle state of the specs.

Vehicle state row (13 floats): COM position x, y, z [m, world]; quaternion qx, qy, qz, qw
(world-from-body); body-frame velocities u, v, w [m/s], p, q, r [rad/s].
"""

from __future__ import annotations

import warp as wp

__all__ = ["eval_read_states", "eval_write_states", "STATE_WIDTH"]

STATE_WIDTH = 13


@wp.kernel
def read_state_kernel(
    # Model:
    body_com: wp.array[wp.vec3],
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    # Out (N, 13):
    out: wp.array2d[float],
):
    i = wp.tid()
    q = body_q[i]
    rot = wp.transform_get_rotation(q)
    x = wp.transform_get_translation(q) + wp.quat_rotate(rot, body_com[i])
    v = wp.quat_rotate_inv(rot, wp.spatial_top(body_qd[i]))
    w = wp.quat_rotate_inv(rot, wp.spatial_bottom(body_qd[i]))
    for k in range(3):
        out[i, k] = x[k]
        out[i, 7 + k] = v[k]
        out[i, 10 + k] = w[k]
    for k in range(4):
        out[i, 3 + k] = rot[k]


@wp.kernel
def write_state_kernel(
    # Model:
    body_com: wp.array[wp.vec3],
    # In (N, 13) and mask (N,), 1 = write this world:
    src: wp.array2d[float],
    mask: wp.array[wp.int32],
    # Out:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    thrust: wp.array2d[float],
    bad_step: wp.array[int],
    bad_code: wp.array[int],
):
    i = wp.tid()
    if mask[i] == 0:
        return
    rot = wp.normalize(wp.quat(src[i, 3], src[i, 4], src[i, 5], src[i, 6]))
    x = wp.vec3(src[i, 0], src[i, 1], src[i, 2])
    v = wp.vec3(src[i, 7], src[i, 8], src[i, 9])
    w = wp.vec3(src[i, 10], src[i, 11], src[i, 12])
    body_q[i] = wp.transform(x - wp.quat_rotate(rot, body_com[i]), rot)
    body_qd[i] = wp.spatial_vector(wp.quat_rotate(rot, v), wp.quat_rotate(rot, w))
    for j in range(thrust.shape[1]):
        thrust[i, j] = 0.0
    bad_step[i] = -1
    bad_code[i] = 0


def eval_read_states(model, state, out: wp.array) -> None:
    """Vehicle state rows (N, 13) of Newton's ``state`` (COM from ``model``) into ``out``."""
    wp.launch(read_state_kernel, dim=len(state.body_q), inputs=[model.body_com, state.body_q, state.body_qd],
              outputs=[out], device=out.device)


def eval_write_states(model, src: wp.array, mask: wp.array, state, control, bad_step: wp.array,
                      bad_code: wp.array) -> None:
    """Write the rows of ``src`` (N, 13) where ``mask`` (N,) is 1 into Newton's ``state``; zero
    those worlds' thrust state (``control.thrust``) and health flags."""
    wp.launch(write_state_kernel, dim=len(state.body_q), inputs=[model.body_com, src, mask],
              outputs=[state.body_q, state.body_qd, control.thrust, bad_step, bad_code], device=src.device)
