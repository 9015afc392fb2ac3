"""Physics against analytic answers and an independent 6x6 integration."""

import numpy as np
import pytest

import reference as ref
from corl_warp import Simulator, model_from_effects
from corl_warp.scenes.authoring import ThrusterDef, VehicleDef, write_vehicle_usd
from corl_warp.simulator import identity_states
from corl_warp.vehicle import load_vehicle

MASS, INERTIA, VOLUME = 25.9, (0.4317, 1.1439, 1.4029), 0.025977


@pytest.fixture(scope="module")
def surge_vehicle(tmp_path_factory):
    """Test vehicle: one thruster at the COM along body x (pure surge force), no dead band, linear curve."""
    vd = VehicleDef("surge_test", MASS, INERTIA, VOLUME, (0.0, 0.0, 0.0), (0.7, 0.4, 0.2),
                    thrusters=[ThrusterDef("x", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), dead_band=0.0,
                                           max_forward=40.0, max_reverse=40.0, exponent=1.0)])
    return load_vehicle(write_vehicle_usd(vd, tmp_path_factory.mktemp("veh") / "surge.usda"))


def run(sim, steps, record=None):
    out = []
    for _ in range(steps):
        sim.step()
        out.append(sim.states()[0] if record is None else record(sim))
    return np.array(out)


def test_terminal_surge_speed_linear_drag(surge_vehicle):
    d = 20.0
    model = model_from_effects(["buoyancy", ("linear_drag", {"d": [d, 30, 30, 2, 2, 2]})], vehicle=surge_vehicle)
    sim = Simulator(model, device="cpu", dt=0.02, substeps=2)
    sim.set_states(identity_states(1))
    sim.set_commands([0.75])  # 30 N
    traj = run(sim, 1000)  # 20 s = 15 time constants m/d
    np.testing.assert_allclose(traj[-1, 7], 30.0 / d, rtol=1e-3)
    # first-order approach: u(t) = u_inf (1 - exp(-d t / m)), within the Euler discretisation error
    t = 0.02 * np.arange(1, 1001)
    np.testing.assert_allclose(traj[:, 7], 1.5 * (1 - np.exp(-d * t / MASS)), atol=5e-3)


def test_terminal_surge_speed_quadratic_drag(surge_vehicle):
    c = 30.0
    model = model_from_effects(["buoyancy", ("quadratic_drag", {"c": [c, 30, 30, 2, 2, 2]})], vehicle=surge_vehicle)
    sim = Simulator(model, device="cpu", dt=0.02, substeps=2)
    sim.set_states(identity_states(1))
    sim.set_commands([1.0])  # 40 N
    traj = run(sim, 1500)
    np.testing.assert_allclose(traj[-1, 7], np.sqrt(40.0 / c), rtol=1e-3)


def test_roll_restoring_period(surge_vehicle):
    """COB 1 cm above the COM: small roll oscillates with period 2 pi sqrt(I_xx / (rho g V z_b))."""
    zb = 0.01
    model = model_from_effects(["buoyancy", ("cob_offset", {"delta_r": [0.0, 0.0, zb]})], vehicle=surge_vehicle)
    sim = Simulator(model, device="cpu", dt=0.01, substeps=2)
    s = identity_states(1)
    a0 = 0.05
    s[0, 3:7] = [np.sin(a0 / 2), 0, 0, np.cos(a0 / 2)]
    sim.set_states(s)
    traj = run(sim, 1200)
    roll = 2 * np.arctan2(traj[:, 3], traj[:, 6])
    t = 0.01 * np.arange(1, 1201)
    up = np.nonzero((roll[:-1] < 0) & (roll[1:] >= 0))[0]
    crossings = t[up] - roll[up] * (t[up + 1] - t[up]) / (roll[up + 1] - roll[up])
    period = np.diff(crossings).mean()
    v = surge_vehicle
    expected = 2 * np.pi * np.sqrt(INERTIA[0] / (v.water_density * v.gravity * VOLUME * zb))
    assert len(crossings) >= 3
    np.testing.assert_allclose(period, expected, rtol=5e-3)
    # no damping in the model: the amplitude is kept (symplectic Euler), within 2%
    assert abs(np.abs(roll[-300:]).max() / a0 - 1) < 0.02


def test_steady_pitch_for_a_cob_offset(surge_vehicle):
    """COB shifted forward by dx, 1 cm above: buoyancy lifts the bow until the COB is above the
    COM, a nose-up pitch of atan(dx / dz)."""
    dx, dz = 0.004, 0.01
    model = model_from_effects([("buoyancy", {"cob": [dx, 0.0, dz]}),
                                ("linear_drag", {"d": [20, 20, 20, 3, 3, 3]})], vehicle=surge_vehicle)
    sim = Simulator(model, device="cpu", dt=0.02, substeps=2)
    sim.set_states(identity_states(1))
    traj = run(sim, 1500)
    q = traj[-1, 3:7]
    R = ref.quat_to_matrix(q)
    pitch = np.arcsin(-R[2, 0])  # rotation about body y; x forward, z up: positive = nose down
    np.testing.assert_allclose(pitch, -np.arctan2(dx, dz), atol=2e-3)
    np.testing.assert_allclose(traj[-1, 10:13], 0.0, atol=1e-3)


def test_torque_free_tumbling_conserves_angular_momentum(surge_vehicle):
    """Spin about the intermediate axis (it flips): |L_world| and its direction stay constant."""
    model = model_from_effects(["buoyancy"], vehicle=surge_vehicle)  # COB at the COM: no torque
    sim = Simulator(model, device="cpu", dt=0.01, substeps=10)  # 1 ms substeps
    s = identity_states(1)
    s[0, 10:13] = [0.02, 3.0, 0.02]
    sim.set_states(s)
    I = np.diag(INERTIA)
    L0 = I @ s[0, 10:13]
    traj = run(sim, 600)  # 6 s: several flips
    L = np.array([ref.quat_to_matrix(x[3:7]) @ (I @ x[10:13]) for x in traj])
    drift = np.linalg.norm(L - L0, axis=1).max() / np.linalg.norm(L0)
    assert drift < 5e-3  # semi-implicit Euler at 1 ms (against scipy solve_ivp at rtol 1e-11: 2.6e-3 over 12 s)
    flips = np.sum(np.diff(np.sign(traj[:, 11])) != 0)
    assert flips >= 1  # the Dzhanibekov flip is reproduced


def test_added_mass_slows_acceleration_exactly(surge_vehicle):
    """From rest under force F: du/dt = F / (m + m_a), i.e. m / (m + m_a) of the rigid-body value."""
    ma = [12.0, 20.0, 30.0, 0.3, 0.5, 0.6]
    out = {}
    for name, effects in (("rigid", ["buoyancy"]), ("added", ["buoyancy", ("added_mass", {"m_a": ma})])):
        sim = Simulator(model_from_effects(effects, vehicle=surge_vehicle), device="cpu", dt=0.02, substeps=1)
        sim.set_states(identity_states(1))
        sim.set_commands([1.0])
        sim.step()
        out[name] = sim.states()[0, 7]
    np.testing.assert_allclose(out["rigid"], 40.0 / MASS * 0.02, rtol=1e-5)
    np.testing.assert_allclose(out["added"] / out["rigid"], MASS / (MASS + ma[0]), rtol=1e-5)


def test_large_added_mass_is_stable_at_dt_0_02_and_matches_6x6_reference(vehicle):
    """m_a = 2 m on every axis (and 2 I), a current, drag, buoyancy with a COB offset and
    reference-vehicle thrusters: dt = 0.02 stays stable, and the trajectory follows an
    independent RK4 integration of (M_RB + M_A) nu' + C_RB nu + C_A nu_r = tau."""
    m = vehicle.mass
    I = vehicle.inertia
    ma = np.array([2 * m, 2 * m, 2 * m, 2 * I[0, 0], 2 * I[1, 1], 2 * I[2, 2]])
    d = np.array([15.0, 25.0, 30.0, 2.0, 3.0, 3.0])
    vc = np.array([0.2, -0.1, 0.0])
    model = model_from_effects(["buoyancy", ("linear_drag", {"d": d.tolist()}), ("added_mass", {"m_a": ma.tolist()}),
                                ("current", {"v_c": vc.tolist()})], vehicle=vehicle)
    cmd = np.array([0.6, 0.4, 0.5, -0.3, 0.2, 0.7])
    rho_g_V = vehicle.water_density * vehicle.gravity * vehicle.volume
    f_thr = ref.thruster_wrench(cmd, vehicle)

    def tau(R, nu_r):
        weight = np.concatenate([R.T @ np.array([0.0, 0.0, -m * vehicle.gravity]), np.zeros(3)])
        return ref.buoyancy(R, rho_g_V, vehicle.cob_from_com) + weight + ref.linear_drag(nu_r, d, d) + f_thr

    s0 = identity_states(1)[0].astype(np.float64)
    s0[7:13] = [0.3, -0.1, 0.05, 0.2, -0.1, 0.3]
    truth = ref.SixDofReference(m, I, ma, tau, vc).run(s0, 1e-3, 4000)[::20]  # 4 s

    coarse = Simulator(model, device="cpu", dt=0.02, substeps=1)
    coarse.set_states(s0)
    coarse.set_commands(cmd)
    traj = np.vstack([s0, run(coarse, 200)])
    assert np.all(np.isfinite(traj))
    # coarse semi-implicit Euler vs RK4: first-order error, a few percent of the 0.5 m/s motion
    np.testing.assert_allclose(traj[:, 7:13], truth[:, 7:13], atol=0.04)

    fine = Simulator(model, device="cpu", dt=0.02, substeps=20)  # 1 ms substeps
    fine.set_states(s0)
    fine.set_commands(cmd)
    traj = np.vstack([s0, run(fine, 200)])
    np.testing.assert_allclose(traj[:, 7:13], truth[:, 7:13], atol=2e-3)
    np.testing.assert_allclose(traj[:, 0:3], truth[:, 0:3], atol=2e-3)
