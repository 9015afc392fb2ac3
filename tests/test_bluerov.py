"""The BlueROV2 Heavy (assets/usd/bluerov2_heavy.usda, assets/models/bluerov2_heavy.toml) against its
published model, and every workflow run on it.

The reference is written here from the published figures, in the paper's own conventions: M. von
Benzon et al., "An Open-Source Benchmark Simulator: Control of a BlueROV2 Underwater Robot", J. Mar.
Sci. Eng. 10 (2022) 1898 (Table 2, Table A1), Fossen's equations in NED (body x forward, y right,
z down; Z-Y-X Euler angles), M nu' + C_RB(nu) nu + C_A(nu) nu + D(nu) nu + g(eta) = T F, integrated by
RK4 at 1 ms. The thrust F of a T200 at the commanded pulse widths is Blue Robotics' published 16 V
figure (T200 Public Performance Data 10-20V, September 2019), not the USD's fitted curve. States are
mapped to the project's frames (x forward, y left, z up) by diag(1, -1, -1) on the body and on the
world.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from corl_warp.assets import BLUEROV2_HEAVY, BLUEROV2_HEAVY_MODEL

# --- von Benzon et al. (2022), Table 2 (NED) -------------------------------------------------
M_KG, RHO, G, VOL = 13.5, 1000.0, 9.82, 0.0134
IX, IY, IZ = 0.26, 0.23, 0.37
R_B = np.array([0.0, 0.0, -0.01])  # COB from the COM (r_g = 0)
XUD, YVD, ZWD, KPD, MQD, NRD = -6.36, -7.12, -18.68, -0.189, -0.135, -0.222  # added mass derivatives
XU, YV, ZW, KP, MQ, NR = -13.7, 0.0, -33.0, 0.0, -0.8, 0.0  # linear damping
XUU, YVV, ZWW, KPP, MQQ, NRR = -141.0, -217.0, -190.0, -1.19, -0.47, -1.5  # quadratic damping

# --- Table A1: r_i = J(a_i) r0, e_i = J(b_i) e0 (b_3 = 3 pi / 2, see scripts/build_assets.py) -----


def _jz(x):
    c, s = math.cos(x), math.sin(x)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_H = [(_jz(a) @ [0.156, 0.111, 0.085], _jz(b) @ [1 / math.sqrt(2), -1 / math.sqrt(2), 0.0])
      for a, b in zip((0.0, 5.05, 1.91, math.pi), (0.0, math.pi / 2, 3 * math.pi / 2, math.pi))]
_V = [(_jz(g) @ [0.120, 0.218, 0.0], np.array([0.0, 0.0, -1.0])) for g in (0.0, 4.15, 1.01, math.pi)]
T_NED = np.array([np.r_[e, np.cross(r, e)] for r, e in _H + _V]).T  # (6, 8)

# --- Blue Robotics T200, 16 V sheet: thrust [kgf] at the pulse widths the tests command -----------
T200_KGF = {1100: -4.07, 1300: -1.437887, 1500: 0.0, 1700: 1.823440, 1900: 5.25}
KGF = 9.80665

S = np.diag([1.0, -1.0, -1.0])  # NED <-> the project's frames, body and world


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


MASS_MATRIX = np.diag([M_KG] * 3 + [IX, IY, IZ]) - np.diag([XUD, YVD, ZWD, KPD, MQD, NRD])
M_INV = np.linalg.inv(MASS_MATRIX)


def ned_rhs(x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """d/dt of x = (eta (6): north, east, down, phi, theta, psi; nu (6)), Fossen's equations."""
    phi, th, psi = x[3:6]
    u, v, w, p, q, r = nu = x[6:12]
    crb = np.array([[0, 0, 0, 0, M_KG * w, -M_KG * v], [0, 0, 0, -M_KG * w, 0, M_KG * u],
                    [0, 0, 0, M_KG * v, -M_KG * u, 0], [0, M_KG * w, -M_KG * v, 0, IZ * r, -IY * q],
                    [-M_KG * w, 0, M_KG * u, -IZ * r, 0, IX * p], [M_KG * v, -M_KG * u, 0, IY * q, -IX * p, 0]])
    ca = np.array([[0, 0, 0, 0, -ZWD * w, YVD * v], [0, 0, 0, ZWD * w, 0, -XUD * u], [0, 0, 0, -YVD * v, XUD * u, 0],
                   [0, -ZWD * w, YVD * v, 0, -NRD * r, MQD * q], [ZWD * w, 0, -XUD * u, NRD * r, 0, -KPD * p],
                   [-YVD * v, XUD * u, 0, -MQD * q, KPD * p, 0]])
    d = -np.diag([XU, YV, ZW, KP, MQ, NR]) - np.diag(np.array([XUU, YVV, ZWW, KPP, MQQ, NRR]) * np.abs(nu))
    W, B = M_KG * G, RHO * G * VOL
    xb, yb, zb = R_B
    sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
    g = np.array([(W - B) * sth, -(W - B) * cth * sph, -(W - B) * cth * cph,
                  yb * B * cth * cph - zb * B * cth * sph, -zb * B * sth - xb * B * cth * cph,
                  xb * B * cth * sph + yb * B * sth])  # Fossen (4.6) with r_g = 0
    nu_dot = M_INV @ (tau - (crb + ca) @ nu - d @ nu - g)
    cps, sps = math.cos(psi), math.sin(psi)
    R = np.array([[cps * cth, -sps * cph + cps * sth * sph, sps * sph + cps * cph * sth],
                  [sps * cth, cps * cph + sph * sth * sps, -cps * sph + sth * sps * cph],
                  [-sth, cth * sph, cth * cph]])
    T = np.array([[1, sph * sth / cth, cph * sth / cth], [0, cph, -sph], [0, sph / cth, cph / cth]])
    return np.r_[R @ nu[:3], T @ nu[3:], nu_dot]


def ned_rk4(x0, tau, duration, h=1e-3, every=20):
    x, out = np.array(x0, float), [np.array(x0, float)]
    for k in range(int(round(duration / h))):
        k1 = ned_rhs(x, tau)
        k2 = ned_rhs(x + 0.5 * h * k1, tau)
        k3 = ned_rhs(x + 0.5 * h * k2, tau)
        k4 = ned_rhs(x + h * k3, tau)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (k + 1) % every == 0:
            out.append(x.copy())
    return np.array(out)


def euler_to_quat(phi, th, psi):
    """xyzw of the Z-Y-X rotation."""
    cr, sr, cp, sp, cy, sy = (math.cos(phi / 2), math.sin(phi / 2), math.cos(th / 2), math.sin(th / 2),
                              math.cos(psi / 2), math.sin(psi / 2))
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
                     cr * cp * cy + sr * sp * sy])


def ned_to_project(x_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position (K, 3), rotation matrices (K, 3, 3), body velocities (K, 6)) in the project's frames."""
    from _rigid_body_ref import rotation

    pos = x_ned[:, 0:3] @ S
    R = np.array([S @ rotation(euler_to_quat(*e)) @ S for e in x_ned[:, 3:6]])
    nu = np.concatenate([x_ned[:, 6:9] @ S, x_ned[:, 9:12] @ S], axis=1)
    return pos, R, nu


def simulate(cmd: np.ndarray, x0_ned: np.ndarray, duration: float, substeps: int = 2):
    from corl_warp.model import load_model
    from corl_warp.simulator import Simulator

    pos, R, nu = ned_to_project(x0_ned[None])
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R[0]).as_quat()  # xyzw
    sim = Simulator(load_model(BLUEROV2_HEAVY_MODEL), 1, device="cpu", dt=0.02, substeps=substeps)
    sim.set_states(np.r_[pos[0], q, nu[0]][None])
    sim.set_commands(cmd)
    out = [sim.states()[0].astype(np.float64)]
    for _ in range(int(round(duration / 0.02))):
        sim.step()
        out.append(sim.states()[0].astype(np.float64))
    return np.array(out)


def compare(sim_states, x_ned):
    from _rigid_body_ref import rotation

    pos, R, nu = ned_to_project(x_ned)
    R_sim = rotation(sim_states[:, 3:7] / np.linalg.norm(sim_states[:, 3:7], axis=1, keepdims=True))
    rel = np.einsum("kji,kjl->kil", R, R_sim)
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return (np.abs(sim_states[:, 0:3] - pos).max(), np.abs(sim_states[:, 7:10] - nu[:, :3]).max(),
            np.abs(sim_states[:, 10:13] - nu[:, 3:]).max(), angle.max(), np.abs(pos - pos[0]).max())


# Agreement at the simulator's default step (dt 0.02 s, 2 substeps: semi-implicit Euler at 10 ms, first
# order), over 4-6 s runs that move the vehicle about 0.5 m and turn it by about 1 rad:
TOL = {"position": 0.015, "velocity": 0.01, "rate": 0.035, "attitude": 0.035}  # [m, m/s, rad/s, rad]
CONVERGENCE = 0.35  # with 4x the substeps the errors shrink at least this much (first order: 0.25)
# With the T200's published thrust at the commanded pulse widths in place of the USD's fitted curve
# (18.03 vs 17.88 N at 1700 us, 13.98 vs 14.10 N at 1300 us), over the 4 s thrust step:
T200_TOL = {"position": 0.03, "velocity": 0.01, "rate": 0.03, "attitude": 0.06}
CURVE = (51.48, 39.91, 0.07, 1.36)  # the USD's thrust curve: max forward, reverse [N], dead band, exponent


def curve_thrust(a):
    fwd, rev, db, e = CURVE
    s = np.clip((np.abs(a) - db) / (1 - db), 0.0, None) ** e
    return np.where(a > 0, fwd * s, -rev * s)


@pytest.fixture(scope="module")
def vehicle():
    from corl_warp.vehicle import load_vehicle

    return load_vehicle(BLUEROV2_HEAVY)


def test_usd_carries_the_published_figures(vehicle):
    v = vehicle
    assert v.num_thrusters == 8 and v.mass == 13.5 and v.volume == 0.0134
    np.testing.assert_allclose(np.diag(v.inertia), [IX, IY, IZ])
    np.testing.assert_allclose(v.cob_from_com, S @ R_B, atol=1e-9)  # 1 cm above the COM
    assert (v.water_density, v.gravity) == (RHO, G)
    np.testing.assert_allclose(v.allocation_matrix(), np.kron(np.eye(2), S) @ T_NED, atol=1e-3)
    assert np.linalg.matrix_rank(v.allocation_matrix()) == 6
    ext = v.hull_vertices.max(axis=0) - v.hull_vertices.min(axis=0)
    np.testing.assert_allclose(ext, [0.457, 0.575, 0.254], atol=2e-3)


def test_thrust_curve_fits_the_t200(vehicle):
    from corl_warp.thrust import thrust_curve

    pwm = np.array([1100, 1300, 1460, 1500, 1540, 1700, 1900], float)
    published = np.array([-4.07, -1.437887, -0.068039, 0.0, 0.077111, 1.823440, 5.25]) * KGF
    model = thrust_curve(vehicle, np.repeat(((pwm - 1500) / 400)[:, None], 8, axis=1))
    assert np.abs(model - published[:, None]).max() < 0.35  # [N], largest near the dead band's edge
    np.testing.assert_allclose(model[[0, -1]], published[[0, -1], None].repeat(8, axis=1), rtol=2e-3)


CASES = {  # x0 in NED: north, east, down [m], roll, pitch, yaw [rad], u v w [m/s], p q r [rad/s]; pulse widths; duration
    "free_decay": (np.r_[0.0, 0.0, 2.0, 0.2, -0.15, 0.5, 0.6, -0.3, 0.25, 0.8, -0.6, 0.9], np.full(8, 1500), 6.0),
    "thrust_step": (np.r_[0.0, 0.0, 2.0, np.zeros(9)], np.array([1700, 1300, 1700, 1500, 1700, 1500, 1300, 1700]), 4.0),
}


def _errors(sim_states, ref) -> dict[str, float]:
    e = compare(sim_states, ref)
    return {"position": e[0], "velocity": e[1], "rate": e[2], "attitude": e[3], "moved": e[4]}


def _fmt(e):
    return ", ".join(f"{k} {v:.4f}" for k, v in e.items())


@pytest.mark.parametrize("case", list(CASES))
def test_matches_the_published_model(case):
    """Free decay (from speed, tilted, no thrust) and a thrust step (from rest, all six axes driven):
    the simulator against the reference with the USD's thrust curve, at the default step and with 4x
    the substeps (the errors shrink as the step: they are the integrator's)."""
    x0, pwm, duration = CASES[case]
    a = (pwm - 1500) / 400.0
    ref = ned_rk4(x0, T_NED @ curve_thrust(a), duration)
    coarse = _errors(simulate(a, x0, duration, substeps=2), ref)
    fine = _errors(simulate(a, x0, duration, substeps=8), ref)
    print(f"{case}, default step: {_fmt(coarse)}; 4x substeps: {_fmt(fine)}")
    assert coarse["moved"] > 0.3
    for k, tol in TOL.items():
        assert coarse[k] < tol, (k, coarse)
        assert fine[k] < CONVERGENCE * coarse[k], (k, coarse, fine)


def test_thrust_step_matches_the_t200_data():
    x0, pwm, duration = CASES["thrust_step"]
    ref = ned_rk4(x0, T_NED @ (np.array([T200_KGF[int(p)] for p in pwm]) * KGF), duration)
    e = _errors(simulate((pwm - 1500) / 400.0, x0, duration, substeps=8), ref)
    print(f"thrust step against the T200's published thrust: {_fmt(e)}")
    for k, tol in T200_TOL.items():
        assert e[k] < tol, (k, e)
