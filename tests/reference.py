"""Independent numpy references for the effect kernels and the 6-DOF equations of motion.

Written from docs/spec/effects.md and Fossen's equations, not from the kernels.
Body frame, SI units; quaternions (x, y, z, w) world-from-body.
"""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def buoyancy(R, rho_g_V, r_b):
    f = R.T @ np.array([0.0, 0.0, rho_g_V])
    return np.concatenate([f, np.cross(r_b, f)])


def net_buoyancy(R, delta_b):
    return np.concatenate([R.T @ np.array([0.0, 0.0, delta_b]), np.zeros(3)])


def cob_offset(R, rho_g_V, delta_r):
    f = R.T @ np.array([0.0, 0.0, rho_g_V])
    return np.concatenate([np.zeros(3), np.cross(delta_r, f)])


def linear_drag(nu_r, d_pos, d_neg):
    d = np.where(nu_r > 0, d_pos, d_neg)
    return -d * nu_r


def quadratic_drag(nu_r, c):
    return -c * np.abs(nu_r) * nu_r


def coupled_drag(nu_r, C):
    phi = np.array([nu_r[i] * nu_r[j] for i in range(6) for j in range(i, 6)])
    return -C @ phi


def inertia_box(nu_r, mass, I_diag, rho, mu):
    I0, I1, I2 = I_diag
    b = np.sqrt(np.maximum(1e-15, np.array([I1 + I2 - I0, I0 + I2 - I1, I0 + I1 - I2])) * 6.0 / mass)
    d = b.mean()
    v, w = nu_r[:3], nu_r[3:]
    f = -3 * np.pi * d * mu * v - 0.5 * rho * np.array([b[1] * b[2], b[0] * b[2], b[0] * b[1]]) * np.abs(v) * v
    g = -np.pi * d ** 3 * mu * w - rho * np.array([
        b[0] * (b[1] ** 4 + b[2] ** 4), b[1] * (b[0] ** 4 + b[2] ** 4), b[2] * (b[0] ** 4 + b[1] ** 4)]) / 64 \
        * np.abs(w) * w
    return np.concatenate([f, g])


def thrust_curve(a, dead_band, fwd, rev, exponent=2.0):
    a = np.clip(a, -1, 1)
    s = np.clip((np.abs(a) - dead_band) / (1 - dead_band), 0, None) ** exponent
    return np.where(np.abs(a) <= dead_band, 0.0, np.where(a > 0, fwd * s, -rev * s))


def thruster_wrench(cmd, vehicle, k_rev=1.0):
    T = thrust_curve(cmd, vehicle.thruster_dead_band, vehicle.thruster_max_fwd, k_rev * vehicle.thruster_max_rev,
                     vehicle.thruster_exponent)
    return vehicle.allocation_matrix() @ T


def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def world_wrench(R, tau_b):
    return np.concatenate([R @ tau_b[:3], R @ tau_b[3:]])


class SixDofReference:
    """(M_RB + M_A) nu' + C_RB(nu) nu + C_A(nu_r) nu_r = tau(x, nu), integrated with RK4.

    State: position of the COM (world), quaternion (x, y, z, w), nu (body). ``tau`` is a callable
    (R, nu_r) -> body wrench of everything except C_RB, C_A (weight and buoyancy included).
    """

    def __init__(self, mass, inertia, m_a, tau, v_current=np.zeros(3)):
        self.m = mass
        self.I = np.asarray(inertia)
        self.MA = np.diag(m_a)
        self.M = np.block([[mass * np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), self.I]]) + self.MA
        self.Minv = np.linalg.inv(self.M)
        self.tau = tau
        self.vc = np.asarray(v_current, dtype=float)

    def deriv(self, s):
        q, nu = s[3:7], s[7:]
        R = quat_to_matrix(q)
        v, w = nu[:3], nu[3:]
        vr = v - R.T @ self.vc
        nu_r = np.concatenate([vr, w])
        crb = np.concatenate([self.m * np.cross(w, v), np.cross(w, self.I @ w)])
        A11, A22 = self.MA[:3, :3], self.MA[3:, 3:]
        ca = np.concatenate([np.cross(w, A11 @ vr), np.cross(vr, A11 @ vr) + np.cross(w, A22 @ w)])
        nu_dot = self.Minv @ (self.tau(R, nu_r) - crb - ca)
        # quaternion kinematics, world angular velocity R w: q' = 0.5 * (R w, 0) * q
        ww = R @ w
        qx, qy, qz, qw = q
        wx, wy, wz = ww
        q_dot = 0.5 * np.array([
            wx * qw + wy * qz - wz * qy,
            -wx * qz + wy * qw + wz * qx,
            wx * qy - wy * qx + wz * qw,
            -wx * qx - wy * qy - wz * qz,
        ])
        return np.concatenate([R @ v, q_dot, nu_dot])

    def run(self, s0, dt, steps):
        s = np.asarray(s0, dtype=float).copy()
        out = [s.copy()]
        for _ in range(steps):
            k1 = self.deriv(s)
            k2 = self.deriv(s + 0.5 * dt * k1)
            k3 = self.deriv(s + 0.5 * dt * k2)
            k4 = self.deriv(s + dt * k3)
            s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            s[3:7] /= np.linalg.norm(s[3:7])
            out.append(s.copy())
        return np.array(out)
