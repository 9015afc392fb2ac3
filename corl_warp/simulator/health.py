"""Detect worlds whose state became non-finite or left the physical range."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import SimulationDiverged

__all__ = ["eval_health", "raise_if_diverged", "BAD_NONFINITE", "BAD_SPEED", "BAD_POSITION", "BAD_NAMES"]

BAD_NONFINITE = 1
BAD_SPEED = 2
BAD_POSITION = 3
BAD_NAMES = {BAD_NONFINITE: "non-finite state", BAD_SPEED: "speed out of range", BAD_POSITION: "position out of range"}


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


def eval_health(state, step_counter: wp.array, limits: tuple[float, float, float], bad_step: wp.array,
                bad_code: wp.array) -> None:
    """Flag worlds of ``state`` that are non-finite or beyond ``limits`` = (speed [m/s], rate
    [rad/s], distance [m]) with the step in ``step_counter`` (1,), then advance the counter."""
    dev = bad_step.device
    wp.launch(health_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, step_counter, *limits],
              outputs=[bad_step, bad_code], device=dev)
    wp.launch(advance_counter_kernel, dim=1, inputs=[step_counter], device=dev)


def raise_if_diverged(worlds: np.ndarray, steps: np.ndarray, codes: np.ndarray, dt: float,
                      limits: tuple[float, float, float]) -> None:
    """Raise :class:`SimulationDiverged` naming the first of the flagged ``worlds`` (with their
    first bad step and reason code), if any."""
    if not len(worlds):
        return
    first = int(np.argmin(steps))
    w, s, c = int(worlds[first]), int(steps[first]), int(codes[first])
    more = f" ({len(worlds)} worlds in all: {worlds[:10].tolist()}{'...' if len(worlds) > 10 else ''})" \
        if len(worlds) > 1 else ""
    raise SimulationDiverged(
        f"world {w} diverged at step {s} (t = {(s + 1) * dt:.3f} s): {BAD_NAMES[c]}{more}; "
        f"limits: speed {limits[0]} m/s, rate {limits[1]} rad/s, distance {limits[2]} m",
        worlds=worlds.tolist(), step=s, quantity=BAD_NAMES[c])
