"""Every effect kernel against an independent numpy reference (tests/reference.py), on random states."""

import numpy as np
import pytest

import reference as ref
from corl_warp import Simulator, model_from_effects
from corl_warp.simulator import identity_states

N = 64
FORCE_TOL = 2e-4  # relative to the largest |component|: float32 kernels vs float64 numpy


def random_states(rng, n=N, speed=1.5, rate=2.0):
    s = identity_states(n)
    s[:, 0:3] = rng.uniform(-5, 5, size=(n, 3))
    s[:, 3:7] = ref.random_quats(rng, n)
    s[:, 7:10] = rng.uniform(-speed, speed, size=(n, 3))
    s[:, 10:13] = rng.uniform(-rate, rate, size=(n, 3))
    return s


def world_wrench(model, states, commands=None, k_rev=1.0):
    sim = Simulator(model, num_worlds=len(states), device="cpu", check_every=0)
    sim.set_states(states)
    if commands is not None:
        sim.set_commands(commands)
    return sim.wrench(roles=("hydrostatic", "hydrodynamic"), thrusters=commands is not None)


def expected_world(states, body_fn):
    out = []
    for s in states.astype(np.float64):
        R = ref.quat_to_matrix(s[3:7])
        out.append(ref.world_wrench(R, body_fn(R, s[7:13])))
    return np.array(out)


def assert_wrench_close(got, want):
    scale = max(1.0, np.abs(want).max())
    np.testing.assert_allclose(got, want, rtol=0, atol=FORCE_TOL * scale)


def test_buoyancy(vehicle, rng):
    V, r_b = 0.026, np.array([0.01, -0.02, 0.03])
    states = random_states(rng)
    got = world_wrench(model_from_effects([("buoyancy", {"volume": V, "cob": r_b.tolist()})]), states)
    rho_g_V = vehicle.water_density * vehicle.gravity * V
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.buoyancy(R, rho_g_V, r_b)))
    # the buoyant force is world-vertical whatever the attitude
    np.testing.assert_allclose(got[:, 2], rho_g_V, rtol=1e-5)
    np.testing.assert_allclose(got[:, :2], 0.0, atol=1e-3)


def test_buoyancy_defaults_from_usd(vehicle, rng):
    m = model_from_effects(["buoyancy"])
    np.testing.assert_allclose(m.effect("buoyancy").values["volume"][0], vehicle.volume)
    np.testing.assert_allclose(m.effect("buoyancy").values["cob"][0], [0.0, 0.0, 0.01])


def test_net_buoyancy_and_cob_offset(vehicle, rng):
    states = random_states(rng)
    got = world_wrench(model_from_effects([("net_buoyancy", {"delta_B": -3.5})]), states)
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.net_buoyancy(R, -3.5)))
    dr = np.array([0.004, -0.003, 0.002])
    got = world_wrench(model_from_effects([("cob_offset", {"delta_r": dr.tolist()})]), states)
    rho_g_V = vehicle.water_density * vehicle.gravity * vehicle.volume
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.cob_offset(R, rho_g_V, dr)))


def test_linear_drag_per_direction(rng):
    d_pos = rng.uniform(5, 30, 6)
    d_neg = rng.uniform(5, 30, 6)
    states = random_states(rng)
    got = world_wrench(model_from_effects([("linear_drag", {"d_pos": d_pos.tolist(), "d_neg": d_neg.tolist()})]),
                       states)
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.linear_drag(nu, d_pos, d_neg)))


def test_quadratic_drag(rng):
    c = rng.uniform(5, 60, 6)
    states = random_states(rng)
    got = world_wrench(model_from_effects([("quadratic_drag", {"c": c.tolist()})]), states)
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.quadratic_drag(nu, c)))


def test_coupled_drag(rng):
    C = rng.normal(scale=5.0, size=(6, 21))
    states = random_states(rng)
    got = world_wrench(model_from_effects([("coupled_drag", {"C": C.tolist()})]), states)
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.coupled_drag(nu, C)))


def test_inertia_box(vehicle, rng):
    states = random_states(rng)
    rho, mu = 1025.0, 1.08e-3
    got = world_wrench(model_from_effects([("inertia_box", {"rho": rho, "mu": mu})]), states)
    I = np.diag(vehicle.inertia)
    assert_wrench_close(got, expected_world(states, lambda R, nu: ref.inertia_box(nu, vehicle.mass, I, rho, mu)))


@pytest.mark.parametrize("effect, values", [
    ("linear_drag", {"d": [10.0, 20.0, 30.0, 1.0, 2.0, 3.0]}),
    ("quadratic_drag", {"c": [10.0, 20.0, 30.0, 1.0, 2.0, 3.0]}),
    ("inertia_box", {}),
])
def test_current_makes_drag_see_relative_velocity(vehicle, rng, effect, values):
    vc = np.array([0.3, -0.2, 0.1])
    states = random_states(rng)
    with_current = world_wrench(model_from_effects([(effect, values), ("current", {"v_c": vc.tolist()})]), states)
    # same drag, evaluated at the relative velocity without any current
    rel = states.copy()
    for k, s in enumerate(states.astype(np.float64)):
        R = ref.quat_to_matrix(s[3:7])
        rel[k, 7:10] = s[7:10] - R.T @ vc
    without = world_wrench(model_from_effects([(effect, values)]), rel)
    assert_wrench_close(with_current, without)
    assert np.abs(with_current - world_wrench(model_from_effects([(effect, values)]), states)).max() > 0.1


def test_thrusters(vehicle, rng):
    states = random_states(rng)
    cmd = rng.uniform(-1.2, 1.2, size=(N, 6))
    cmd[:5] = rng.uniform(-0.08, 0.08, size=(5, 6))  # inside the dead band
    got = world_wrench(model_from_effects([]), states, commands=cmd)
    want = expected_world(states, lambda R, nu: np.zeros(6))
    for k, s in enumerate(states.astype(np.float64)):
        R = ref.quat_to_matrix(s[3:7])
        want[k] = ref.world_wrench(R, ref.thruster_wrench(cmd[k], vehicle))
    assert_wrench_close(got, want)
    np.testing.assert_allclose(got[:5], 0.0, atol=1e-6)


def test_thruster_asymmetry(vehicle, rng):
    states = identity_states(N)
    cmd = rng.uniform(-1, 1, size=(N, 6))
    got = world_wrench(model_from_effects([("thruster_asymmetry", {"k_rev": 0.6})]), states, commands=cmd)
    want = np.array([ref.thruster_wrench(c, vehicle, k_rev=0.6) for c in cmd])
    assert_wrench_close(got, want)


@pytest.mark.parametrize("usd", ["reference", "bluerov2_heavy"])
def test_thruster_gain(rng, usd):
    """Each thruster's thrust times its own gain (a fouled, a failed and a reversed one), with the reverse
    factor and over random attitudes, on both vehicles (6 and 8 thrusters)."""
    from corl_warp.assets import BLUEROV2_HEAVY, REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    veh = load_vehicle(REFERENCE_VEHICLE if usd == "reference" else BLUEROV2_HEAVY)
    T = veh.num_thrusters
    gain = np.ones(T)
    gain[1], gain[T - 2], gain[T - 1] = 0.5, 0.0, -1.0
    states = random_states(rng)
    cmd = rng.uniform(-1, 1, size=(N, T))
    model = model_from_effects([("thruster_gain", {"gain": gain.tolist()}), ("thruster_asymmetry", {"k_rev": 0.7})],
                               vehicle=veh)
    got = world_wrench(model, states, commands=cmd)
    want = []
    for s, c in zip(states.astype(np.float64), cmd):
        thrust = gain * ref.thrust_curve(c, veh.thruster_dead_band, veh.thruster_max_fwd, 0.7 * veh.thruster_max_rev,
                                         veh.thruster_exponent)
        # the moment about the COM: r_j x f_j summed by hand, not through the allocation matrix
        f = (veh.thruster_dir * thrust[:, None]).sum(0)
        m = np.cross(veh.thruster_pos - veh.com, veh.thruster_dir * thrust[:, None]).sum(0)
        want.append(ref.world_wrench(ref.quat_to_matrix(s[3:7]), np.concatenate([f, m])))
    assert_wrench_close(got, np.array(want))


def test_thruster_gain_needs_one_gain_per_thruster(vehicle):
    from corl_warp.errors import InputError

    with pytest.raises(InputError, match="gain.*6 values.*one per thruster"):
        model_from_effects([("thruster_gain", {"gain": [1.0] * 8})])
    with pytest.raises(InputError, match="gain.*must lie in"):
        model_from_effects([("thruster_gain", {"gain": [1.0, 1, 1, 1, 1, 3.0]})])


def test_polynomial_drag(rng):
    """tau_i = -sum_k c[i, k] phi_k(nu_r) over u, u|u|, u^3, ..., r^3, on the velocity relative to a current."""
    from corl_warp.effects.polynomial_drag import POLY_TERMS

    assert len(POLY_TERMS) == 18 and POLY_TERMS[:3] == ("u", "u|u|", "u^3") and POLY_TERMS[-1] == "r^3"
    c = np.zeros((6, 18))
    c[0, 2], c[1, 4], c[5, 17], c[2, 9], c[3, 0] = 30.0, -12.0, 4.0, 2.5, 1.5  # u^3 on Fx, v|v| on Fy, ...
    v_c = np.array([0.2, -0.1, 0.05])
    states = random_states(rng)
    got = world_wrench(model_from_effects([("polynomial_drag", {"c": c.tolist()}), ("current", {"v_c": v_c})]),
                       states)

    def body(R, nu):
        x = np.concatenate([nu[:3] - R.T @ v_c, nu[3:]])
        tau = np.zeros(6)
        tau[0] = -30.0 * x[0] ** 3
        tau[1] = 12.0 * x[1] * abs(x[1])
        tau[5] = -4.0 * x[5] ** 3
        tau[2] = -2.5 * x[3]
        tau[3] = -1.5 * x[0]
        return tau

    assert_wrench_close(got, expected_world(states, body))


def test_thrust_curve_matches_spec(vehicle):
    # docs/spec/vehicle.md: dead band 0.08; +51.5 N s^2 forward, -40.2 N s^2 reverse
    states = identity_states(4)
    cmd = np.zeros((4, 6))
    cmd[:, 0] = [0.08, 0.54, 1.0, -1.0]
    f = world_wrench(model_from_effects([]), states, commands=cmd)[:, 0]
    s = (0.54 - 0.08) / 0.92
    np.testing.assert_allclose(f, [0.0, 51.5 * s * s, 51.5, -40.2], rtol=1e-5, atol=1e-6)


def test_thruster_lag_first_order(vehicle):
    tau, dt = 0.2, 0.02
    model = model_from_effects([("thruster_lag", {"tau_lag": tau})])
    sim = Simulator(model, num_worlds=1, device="cpu", dt=dt, substeps=1, check_every=0)
    sim.set_states(identity_states(1))
    sim.set_commands([1.0, 0, 0, 0, 0, 0])
    thrust = []
    for _ in range(20):
        sim.step()
        thrust.append(sim.control.thrust.numpy()[0, 0])
    t = dt * np.arange(1, 21)
    np.testing.assert_allclose(thrust, 51.5 * (1 - np.exp(-t / tau)), rtol=1e-4)


def test_body_x_drag_on_yawed_vehicle_pushes_world_y():
    """Frames: a pure body-x drag on a vehicle yawed +90 deg acts along world y, not world x."""
    s = identity_states(1)
    s[0, 3:7] = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # yaw +90 deg: body x = world y
    s[0, 7] = 1.0  # surging forward at 1 m/s (body frame)
    f = world_wrench(model_from_effects([("linear_drag", {"d": [10.0, 0, 0, 0, 0, 0]})]), s)[0]
    np.testing.assert_allclose(f[:3], [0.0, -10.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(f[3:], 0.0, atol=1e-6)
