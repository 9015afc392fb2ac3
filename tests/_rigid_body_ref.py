"""An independent numpy plant for the tests: Fossen's 6-DOF equations of a rigid vehicle in water.

Written from the equations (T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion
Control, 2011, ch. 6-8), not from the library: body frame x forward, y left, z up at the COM,
world z up, quaternion xyzw world-from-body,

    p' = R v,   q' = q * (w, 0) / 2,
    (M_RB + M_A) nu' = tau - C_RB(nu) nu - C_A(nu) nu - (D_lin + D_quad |nu|) nu + g(q)

with M_RB = diag(m, m, m, I), M_A = diag(m_a), C_RB(nu) nu = (m w x v, w x I w),
C_A(nu) nu = (w x A11 v, v x A11 v + w x A22 w), linear damping d_pos/d_neg by the sign of each
velocity, quadratic damping c |nu| nu, and the restoring wrench of buoyancy B = rho g V at the
COB r_b and weight W = m g at the COM: force (B - W + delta_B) R^T e_z, moment r_b x B R^T e_z.
Classical RK4 at a fixed step, the quaternion renormalised after each step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

__all__ = ["Plant", "cross", "rotation", "rk4", "coast_log"]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for (..., 3) arrays (np.cross is slow on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def rotation(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) world-from-body rotation of unit quaternions (..., 4) xyzw."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


@dataclass
class Plant:
    mass: float
    inertia: np.ndarray  # (3, 3) about the COM
    volume: float
    cob: np.ndarray  # (3,) from the COM
    rho: float = 997.0
    g: float = 9.81
    m_a: np.ndarray = field(default_factory=lambda: np.zeros(6))
    d_pos: np.ndarray = field(default_factory=lambda: np.zeros(6))
    d_neg: np.ndarray = field(default_factory=lambda: np.zeros(6))
    c_quad: np.ndarray = field(default_factory=lambda: np.zeros(6))
    delta_B: float = 0.0  # [N] net buoyancy beyond B - W

    def __post_init__(self):
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = self.inertia
        self.M_inv = np.linalg.inv(M + np.diag(self.m_a))

    def rhs(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """d/dt of states (N, 13) (p, q xyzw, nu) under body wrenches tau (N, 6)."""
        q, nu = x[:, 3:7], x[:, 7:13]
        v, w = nu[:, :3], nu[:, 3:]
        R = rotation(q)
        up = R[:, 2, :]  # R^T e_z
        B = self.rho * self.g * self.volume
        f = (B - self.mass * self.g + self.delta_B) * up
        m = cross(np.broadcast_to(self.cob, up.shape), B * up)
        a11, a22 = self.m_a[:3], self.m_a[3:]
        cor_f = self.mass * cross(w, v) + cross(w, a11 * v)
        cor_m = cross(w, w @ self.inertia.T) + cross(v, a11 * v) + cross(w, a22 * w)
        damp = np.where(nu > 0, self.d_pos, self.d_neg) * nu + self.c_quad * np.abs(nu) * nu
        rhs = tau + np.concatenate([f - cor_f, m - cor_m], axis=1) - damp
        dnu = rhs @ self.M_inv.T
        dp = np.einsum("nij,nj->ni", R, v)
        qx, qy, qz, qw = np.moveaxis(q, -1, 0)
        wx, wy, wz = np.moveaxis(w, -1, 0)
        dq = 0.5 * np.stack([qw * wx + qy * wz - qz * wy, qw * wy + qz * wx - qx * wz,
                             qw * wz + qx * wy - qy * wx, -qx * wx - qy * wy - qz * wz], axis=-1)
        return np.concatenate([dp, dq, dnu], axis=1)


def rk4(plant: Plant, x0: np.ndarray, duration: float, h: float, every: int, tau=None) -> np.ndarray:
    """States (K + 1, N, 13) every ``every`` RK4 steps of ``h`` [s] from x0 (N, 13); ``tau``: None
    (coasting) or a callable t -> (N, 6) body wrench, held over each step."""
    x = np.array(x0, dtype=np.float64)
    n_steps = int(round(duration / h))
    out = [x.copy()]
    zero = np.zeros((len(x), 6))
    for k in range(n_steps):
        u = zero if tau is None else tau(k * h)
        k1 = plant.rhs(x, u)
        k2 = plant.rhs(x + 0.5 * h * k1, u)
        k3 = plant.rhs(x + 0.5 * h * k2, u)
        k4 = plant.rhs(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
        if (k + 1) % every == 0:
            out.append(x.copy())
    return np.array(out)


def _qmul(a, b):
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def coast_log(states: np.ndarray, rate_hz: float, rng: np.random.Generator, trials: list[str], n_cmd: int,
              noise=(0.005, 0.005, 0.003, 0.002)) -> pd.DataFrame:
    """A trajectory log (docs/spec/data-formats.md) of coasting trials: states (K + 1, N, 13) sampled at
    ``rate_hz``, sensor noise (position [m], velocity [m/s], rate [rad/s], attitude [rad]) added, every
    command 0."""
    K1, N, _ = states.shape
    t = np.arange(K1) / rate_hz
    frames = []
    for n in range(N):
        s = states[:, n].copy()
        s[:, 0:3] += rng.normal(0.0, noise[0], (K1, 3))
        s[:, 7:10] += rng.normal(0.0, noise[1], (K1, 3))
        s[:, 10:13] += rng.normal(0.0, noise[2], (K1, 3))
        half = 0.5 * rng.normal(0.0, noise[3], (K1, 3))
        ang = np.linalg.norm(half, axis=1, keepdims=True)
        dq = np.concatenate([half * np.sinc(ang / np.pi), np.cos(ang)], axis=1)
        s[:, 3:7] = _qmul(s[:, 3:7], dq)
        df = pd.DataFrame(s, columns=["x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "w", "p", "q", "r"])
        df.insert(0, "t", t)
        df.insert(0, "trial", trials[n])
        for k in range(n_cmd):
            df[f"cmd{k}"] = 0.0
        frames.append(df)
    return pd.concat(frames, ignore_index=True)
