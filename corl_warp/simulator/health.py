"""Detect worlds whose state became non-finite or left the physical range."""

from __future__ import annotations

import warp as wp

__all__ = ["health_kernel", "advance_counter_kernel", "BAD_NONFINITE", "BAD_SPEED", "BAD_POSITION"]

BAD_NONFINITE = 1
BAD_SPEED = 2
BAD_POSITION = 3


@wp.func
def finite3(v: wp.vec3):
    return wp.isfinite(v[0]) and wp.isfinite(v[1]) and wp.isfinite(v[2])


@wp.kernel
def health_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    step: wp.array[int],
    max_speed: float,
    max_rate: float,
    max_distance: float,
    # Out: first bad step per world (-1 when healthy) and why
    bad_step: wp.array[int],
    bad_code: wp.array[int],
):
    i = wp.tid()
    if bad_step[i] >= 0:
        return
    q = body_q[i]
    p = wp.transform_get_translation(q)
    r = wp.transform_get_rotation(q)
    v = wp.spatial_top(body_qd[i])
    w = wp.spatial_bottom(body_qd[i])
    code = int(0)
    if not (finite3(p) and finite3(v) and finite3(w) and wp.isfinite(r[0]) and wp.isfinite(r[1])
            and wp.isfinite(r[2]) and wp.isfinite(r[3])):
        code = BAD_NONFINITE
    elif wp.length(v) > max_speed or wp.length(w) > max_rate:
        code = BAD_SPEED
    elif wp.length(p) > max_distance:
        code = BAD_POSITION
    if code != 0:
        bad_step[i] = step[0]
        bad_code[i] = code


@wp.kernel
def advance_counter_kernel(step: wp.array[int]):
    step[0] = step[0] + 1
