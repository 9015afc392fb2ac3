"""hull_drag, the reference hydrodynamics: against a numpy panel sum, Lamb's sphere, and its calibration."""

import numpy as np

import reference as ref
from corl_warp import Simulator, model_from_effects
from corl_warp.effects.hull_drag import ellipsoid_added_mass, hull_panels


def numpy_hull_drag(nu, vehicle, cp=1.0, cb=0.6, cf=0.005, k_pot=0.7):
    c, n, a = hull_panels(vehicle)
    rho, mu = vehicle.water_density, vehicle.water_viscosity
    ext = vehicle.hull_vertices.max(0) - vehicle.hull_vertices.min(0)
    d = ext.mean()
    ma = k_pot * ellipsoid_added_mass(*(ext / 2), rho)
    v, w = nu[:3], nu[3:]
    u = v + np.cross(w, c)
    un = np.sum(u * n, axis=1)
    ut = u - un[:, None] * n
    coeff = np.where(un > 0, -cp, cb)
    df = 0.5 * rho * (coeff * un ** 2 * a)[:, None] * n - 0.5 * rho * cf * (np.linalg.norm(ut, axis=1) * a)[:, None] * ut
    f = df.sum(0) - 3 * np.pi * d * mu * v
    t = np.cross(c, df).sum(0) - np.pi * d ** 3 * mu * w
    av, aw = ma[:3] * v, ma[3:] * w
    f -= np.cross(w, av)
    t -= np.cross(v, av) + np.cross(w, aw)
    return np.concatenate([f, t])


def test_hull_drag_equals_numpy_panel_sum(vehicle, rng):
    nu = np.concatenate([rng.uniform(-1, 1, (40, 3)), rng.uniform(-1.5, 1.5, (40, 3))], axis=1)
    sim = Simulator(model_from_effects(["hull_drag"]), num_worlds=40, device="cpu", check_every=0)
    got = sim.hydro_wrench(nu)
    want = np.array([numpy_hull_drag(x, vehicle) for x in nu])
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-4 * np.abs(want).max())


def test_lamb_sphere_added_mass_is_half_the_displaced_mass():
    ma = ellipsoid_added_mass(0.3, 0.3, 0.3, 1000.0)
    np.testing.assert_allclose(ma[:3], 0.5 * 1000.0 * 4 / 3 * np.pi * 0.3 ** 3, rtol=1e-6)
    np.testing.assert_allclose(ma[3:], 0.0, atol=1e-9)
    # a prolate spheroid (6:1) has a small axial and nearly 1x transverse added-mass coefficient
    m = 1000.0 * 4 / 3 * np.pi * 0.6 * 0.1 * 0.1
    ma = ellipsoid_added_mass(0.6, 0.1, 0.1, 1000.0)
    np.testing.assert_allclose(ma[0] / m, 0.045, atol=2e-3)  # Lamb's k1 for a/b = 6: 0.045
    np.testing.assert_allclose(ma[1] / m, 0.918, atol=5e-3)  # k2: 0.918


def test_surge_drag_is_that_of_a_bluff_rov(vehicle):
    sim = Simulator(model_from_effects(["hull_drag"]), num_worlds=2, device="cpu", check_every=0)
    w = sim.hydro_wrench(np.array([[1.0, 0, 0, 0, 0, 0], [2.0, 0, 0, 0, 0, 0]]))
    c, n, a = hull_panels(vehicle)
    frontal = np.sum(a * np.clip(n[:, 0], 0, None))
    cd = -w[0, 0] / (0.5 * vehicle.water_density * frontal)
    assert 0.8 < cd < 1.2, cd
    assert 3.8 < w[1, 0] / w[0, 0] < 4.1  # quadratic in speed (the small viscous part is linear)


def test_translation_and_rotation_couple(vehicle, rng):
    """The wrench of combined motion is not the sum of its linear and angular parts."""
    nu = np.concatenate([rng.uniform(-1, 1, (200, 3)), rng.uniform(-1.5, 1.5, (200, 3))], axis=1)
    lin, ang = nu.copy(), nu.copy()
    lin[:, 3:] = 0
    ang[:, :3] = 0
    sim = Simulator(model_from_effects(["hull_drag"]), num_worlds=200, device="cpu", check_every=0)
    full = sim.hydro_wrench(nu)
    split = sim.hydro_wrench(lin) + sim.hydro_wrench(ang)
    rel = np.linalg.norm(full - split, axis=0) / np.linalg.norm(full, axis=0)
    assert np.all(rel > 0.05), rel
