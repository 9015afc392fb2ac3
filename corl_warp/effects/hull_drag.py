"""``hull_drag``: a reference hydrodynamics integrated over the hull mesh (a model, not CFD).

It stands in for CFD when a user has none yet. Every hull triangle k (centroid r_k relative to
the COM, outward normal n_k, area A_k) sees its own velocity relative to the water,
u_k = v_r + w x r_k, so translation and rotation couple the way real flow does. With
u_n = u_k . n_k and u_t = u_k - u_n n_k:

- pressure, windward faces (u_n > 0):  dF = -1/2 rho c_p  u_n^2 A_k n_k    (stagnation pressure)
- base suction, leeward faces (u_n < 0): dF = +1/2 rho c_b u_n^2 A_k n_k   (separated wake)
- skin friction, every face:           dF = -1/2 rho c_f |u_t| u_t A_k
- moment about the COM:                dM = r_k x dF

plus the viscous (Stokes) terms of the equivalent sphere, f = -3 pi d mu v_r and
g = -pi d^3 mu w, with d the mean of the hull's extents, plus the steady potential-flow load
-k_pot C_A(nu_r) nu_r (Munk moment and added-mass lift, Fossen's C_A) with the added mass M_A of
the ellipsoid inscribed in the hull's extents (Lamb's coefficients). k_pot = 0.7 scales it to
the Munk moment that viscous CFD gives: in the OpenFOAM runs of the reference hull the oblique
case v = (0.6, 0.3, -0.3) m/s has My = -4.93 N m against -6.8 N m from potential flow. Set k_pot = 0
when the model also has an ``added_mass`` effect, which applies C_A itself. Defaults c_p = 1.0, c_b = 0.6
(Newtonian flow with a wake: for the reference hull they give a surge drag coefficient of
about 1.0 on the frontal area at 1 m/s, that of a bluff ROV) and c_f = 0.005 (the ITTC-57 line
at Re ~ 5e5). It is a panel model without flow memory or interference between panels; its
figures are illustrative and the docs say so.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError
from .added_mass import added_mass_coriolis
from .arrays import float_rows
from .base import WATER_PARAMS, Effect, Param, register
from .frames import add_body_wrench, relative_twist

__all__ = ["HullDrag", "hull_panels", "ellipsoid_added_mass", "eval_hull_drag"]


def ellipsoid_added_mass(a: float, b: float, c: float, rho: float) -> np.ndarray:
    """Diagonal added mass (6,) [kg, kg m^2] of an ellipsoid with semi-axes a, b, c along x, y, z
    in an ideal fluid (Lamb, Hydrodynamics, section 373)."""
    from scipy.integrate import quad

    def shape(sq):
        return a * b * c * quad(lambda l: 1.0 / ((sq + l) * np.sqrt((a * a + l) * (b * b + l) * (c * c + l))),
                                0.0, np.inf)[0]

    al, be, ga = shape(a * a), shape(b * b), shape(c * c)
    m = 4.0 / 3.0 * np.pi * rho * a * b * c

    def rot(p2, q2, bp, bq):  # rotation about the axis normal to the (p, q) plane
        if np.isclose(p2, q2):
            return 0.0
        return m / 5.0 * (p2 - q2) ** 2 * (bq - bp) / (2.0 * (p2 - q2) + (p2 + q2) * (bp - bq))

    return np.array([al / (2 - al) * m, be / (2 - be) * m, ga / (2 - ga) * m,
                     rot(b * b, c * c, be, ga), rot(c * c, a * a, ga, al), rot(a * a, b * b, al, be)])


def hull_panels(vehicle):
    """(centroids relative to the COM (F, 3), outward unit normals (F, 3), areas (F,)) of the hull mesh."""
    v, f = vehicle.hull_vertices, vehicle.hull_faces
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / (2.0 * area[:, None])
    centroid = (a + b + c) / 3.0
    # orient outward (the mesh is closed and star-shaped about its centre)
    centre = v.mean(axis=0)
    flip = np.sum(normal * (centroid - centre), axis=1) < 0
    normal[flip] *= -1
    return centroid - vehicle.com, normal, area


@wp.func
def panel_force(u: wp.vec3, n: wp.vec3, area: float, half_rho: float, cp: float, cb: float, cf: float):
    un = wp.dot(u, n)
    ut = u - n * un
    coeff = wp.where(un > 0.0, -cp, cb)
    return n * (half_rho * coeff * un * un * area) - ut * (half_rho * cf * wp.length(ut) * area)


@wp.kernel
def hull_drag_kernel(
    # Model (hull panels, body frame, about the COM):
    centroid: wp.array[wp.vec3],
    normal: wp.array[wp.vec3],
    area: wp.array[float],
    diameter: float,
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Parameters:
    rho: wp.array[float],
    mu: wp.array[float],
    cp: wp.array[float],
    cb: wp.array[float],
    cf: wp.array[float],
    a11: wp.vec3,
    a22: wp.vec3,
    # Out:
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    half_rho = 0.5 * rho[i % rho.shape[0]]
    c_p = cp[i % cp.shape[0]]
    c_b = cb[i % cb.shape[0]]
    c_f = cf[i % cf.shape[0]]
    m = mu[i % mu.shape[0]]
    f = v * (-3.0 * wp.pi * diameter * m)
    t = w * (-wp.pi * diameter * diameter * diameter * m)
    for k in range(centroid.shape[0]):
        r = centroid[k]
        df = panel_force(v + wp.cross(w, r), normal[k], area[k], half_rho, c_p, c_b, c_f)
        f += df
        t += wp.cross(r, df)
    fa, ta = added_mass_coriolis(v, w, a11, a22)
    add_body_wrench(body_f, i, q, f - fa, t - ta)


def eval_hull_drag(state, params, panels: tuple, diameter: float, coeffs: list, a11: wp.vec3, a22: wp.vec3,
                   body_f: wp.array) -> None:
    """Add the hull-panel wrench to ``body_f``: ``panels`` = (centroids, normals, areas) of the hull
    (body frame, about the COM), ``diameter`` [m] of the Stokes terms, ``coeffs`` = per-world
    (rho, mu, cp, cb, cf) arrays, (``a11``, ``a22``) the potential-flow added mass (scaled by k_pot),
    on the velocity relative to ``params.current``."""
    wp.launch(hull_drag_kernel, dim=len(state.body_q),
              inputs=[*panels, diameter, state.body_q, state.body_qd, params.current, *coeffs, a11, a22],
              outputs=[body_f], device=body_f.device)


@register
class HullDrag(Effect):
    """Panel-integrated pressure, base suction and skin friction on the hull mesh, plus Stokes terms."""

    name = "hull_drag"
    role = "hydrodynamic"
    params = (
        *WATER_PARAMS,
        Param("cp", (), "-", "windward pressure coefficient", lo=0.0, hi=2.0),
        Param("cb", (), "-", "leeward base-suction coefficient", lo=0.0, hi=2.0),
        Param("cf", (), "-", "skin-friction coefficient", lo=0.0, hi=0.1),
        Param("k_pot", (), "-", "scale of the potential-flow load -C_A(nu_r) nu_r", lo=0.0, hi=2.0),
    )

    def defaults(self, vehicle):
        return {"rho": vehicle.water_density, "mu": vehicle.water_viscosity, "cp": 1.0, "cb": 0.6, "cf": 0.005, "k_pot": 0.7}

    def bind(self, sim):
        super().bind(sim)
        c, n, a = hull_panels(self.vehicle)
        dev = sim.device
        self._panels = (wp.array(c.astype(np.float32), dtype=wp.vec3, device=dev),
                        wp.array(n.astype(np.float32), dtype=wp.vec3, device=dev),
                        wp.array(a.astype(np.float32), dtype=float, device=dev))
        ext = self.vehicle.hull_vertices.max(axis=0) - self.vehicle.hull_vertices.min(axis=0)
        self._diameter = float(ext.mean())
        ma = ellipsoid_added_mass(*(ext / 2.0), float(self.values["rho"][0])) * float(self.values["k_pot"][0])
        self._a11, self._a22 = wp.vec3(*ma[:3]), wp.vec3(*ma[3:])
        self._params = [float_rows(self.world_values(p, sim.num_worlds), dev) for p in ("rho", "mu", "cp", "cb", "cf")]
        # k_pot and rho enter M_A once per model (row 0); per-world values of them are not supported
        for p in ("k_pot", "rho"):
            if self.values[p].shape[0] != 1 and not np.all(self.values[p] == self.values[p][0]):
                raise InputError(f"{self.where}: '{p}' must be the same in every world")

    def apply(self, model, state, params):
        eval_hull_drag(state, params, self._panels, self._diameter, self._params, self._a11, self._a22, state.body_f)
