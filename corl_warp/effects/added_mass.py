"""``added_mass``: the diagonal added mass M_A = diag(A11, A22), folded into the equations of motion.

The effect writes M_A into :class:`~corl_warp.effects.params.HydroParams`; the dynamics
(:mod:`corl_warp.simulator.dynamics`) fold it in exactly. This module holds the physics the
fold and the wrench tables share: Fossen's C_A(nu_r) nu_r with M_A = diag(A11, A22) is
(w x A11 v_r, v_r x A11 v_r + w x A22 w), and its steady-motion load -C_A(nu_r) nu_r (the Munk
moment), which :meth:`Simulator.hydro_wrench` adds to a wrench table.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .base import Effect, Param, register
from .fitting import FitSpec, Motion
from .frames import relative_twist

__all__ = ["AddedMass", "added_mass_coriolis", "eval_added_mass_load", "added_mass_regressors"]


@wp.func
def added_mass_coriolis(vr: wp.vec3, w: wp.vec3, a11: wp.vec3, a22: wp.vec3):
    """C_A(nu_r) nu_r, body frame: (force [N], moment [N m])."""
    av = wp.cw_mul(a11, vr)
    aw = wp.cw_mul(a22, w)
    return wp.cross(w, av), wp.cross(vr, av) + wp.cross(w, aw)


@wp.kernel
def added_mass_load_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters (W, 6):
    added_mass: wp.array2d[float],
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    vr, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    ia = i % added_mass.shape[0]
    a11 = wp.vec3(added_mass[ia, 0], added_mass[ia, 1], added_mass[ia, 2])
    a22 = wp.vec3(added_mass[ia, 3], added_mass[ia, 4], added_mass[ia, 5])
    f, t = added_mass_coriolis(vr, w, a11, a22)
    rot = wp.transform_get_rotation(q)
    body_f[i] = body_f[i] - wp.spatial_vector(wp.quat_rotate(rot, f), wp.quat_rotate(rot, t))


def eval_added_mass_load(state, params, body_f: wp.array) -> None:
    """Add the steady-motion load of added mass, -C_A(nu_r) nu_r (``params.added_mass``,
    ``params.current``), to ``body_f``: the hydrodynamic wrench of a wrench table, not a step term."""
    wp.launch(added_mass_load_kernel, dim=len(state.body_q),
              inputs=[state.body_q, state.body_qd, params.current, params.added_mass], outputs=[body_f],
              device=body_f.device)


def added_mass_regressors(param: str, m: Motion) -> np.ndarray:
    """(n, 6, 6) C_A(e_m) nu_r per unit added mass m_a,m [kg, kg m^2] on axis m (the Coriolis part;
    the inertia part e_m nu_dot,m is the weak form's, :meth:`~corl_warp.sysid.weakform.WeakForm.linear_columns`)."""
    n = len(m.nu)
    vr, w = m.nu_r[:, :3], m.nu[:, 3:]
    out = np.zeros((n, 6, 6))
    for k in range(3):
        a = np.zeros((n, 3))
        a[:, k] = vr[:, k]
        out[:, k, :3] = np.cross(w, a)
        out[:, k, 3:] = np.cross(vr, a)
        b = np.zeros((n, 3))
        b[:, k] = w[:, k]
        out[:, k + 3, 3:] = np.cross(w, b)
    return out


@register
class AddedMass(Effect):
    """M_A = diag(m_a), folded into the equations of motion (see module docstring)."""

    name = "added_mass"
    role = "config"
    params = (Param("m_a", (6,), "kg, kg m^2", "diagonal added mass", lo=0.0),)
    fit = FitSpec(("m_a",), default=0.0, scale=0.1, regressor=added_mass_regressors, enters="inertia")

    def bind(self, sim):
        super().bind(sim)
        sim.hydro_params.set_added_mass(self.world_values("m_a", sim.num_worlds))
