"""Reference coast-down data for the tests: an independent numpy model, written as logs.

Each trial moves one body axis only (1 DOF per axis, no coupling): a drive phase with a
constant thrust (commands 0.5 on the thrusters that produce that axis' wrench), then a
coast with all commands zero. Velocities come from closed-form solutions, not from an
ODE solver, so they are independent of the RK4 integration under test:

- linear:    m v' = -d(v) v + b       (d = d_pos for v > 0, d_neg otherwise; b heave only)
- quadratic: m v' = -c |v| v

Sampled at 50 Hz with Gaussian noise (velocity 5 mm/s, angular rate 3 mrad/s, position
5 mm) and written in the trajectory-log format of docs/spec/data-formats.md: body
velocities, world position of the COM, world-from-body quaternion (xyzw), cmd0..cmd5.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from corl_warp.io.logs import write_log

__all__ = ["MASS", "INERTIA", "M_DIAG", "TRUE_D_POS", "TRUE_D_NEG", "TRUE_BIAS", "QUAD_C", "RATE_HZ",
           "NOISE_VEL", "NOISE_RATE", "NOISE_POS", "command_pattern", "linear_coast", "quadratic_coast",
           "simulate_trial", "make_logs"]

MASS = 25.90  # [kg], docs/spec/vehicle.md
INERTIA = np.array([0.4317, 1.1439, 1.4029])  # [kg m^2] diagonal about the COM
M_DIAG = np.r_[np.full(3, MASS), INERTIA]  # m_eff per axis (no added mass)
TRUE_D_POS = np.array([20.0, 35.0, 65.0, 1.5, 3.0, 2.5])  # [N s/m x3, N m s/rad x3]
TRUE_D_NEG = np.array([24.0, 33.0, 60.0, 1.3, 3.3, 2.3])
TRUE_BIAS = 2.0  # [N] net buoyancy along world +z (slightly positively buoyant)
QUAD_C = np.array([40.0, 70.0, 140.0, 1.0, 2.5, 3.0])  # [N s^2/m^2 x3, N m s^2/rad^2 x3]
RATE_HZ = 50.0
NOISE_VEL = 0.005  # [m/s]
NOISE_RATE = 0.003  # [rad/s]
NOISE_POS = 0.005  # [m]
TRANS_SPEEDS = (0.3, 1.2)  # [m/s] range of speeds at thrust cut
ROT_SPEEDS = (0.4, 1.5)  # [rad/s]

# Thruster geometry of docs/spec/vehicle.md (positions r_i [m], directions d_i), body frame at the COM.
_R = np.array([[-0.4127, 0.1506, -0.0889], [-0.4127, -0.1506, -0.0889], [-0.3030, 0.1461, -0.1587],
               [-0.3030, -0.1461, -0.1587], [0.0585, 0.1461, -0.0540], [0.0585, -0.1461, -0.0540]])
_D = np.array([[1, 0, 0], [1, 0, 0], [0, 0.7071, 0.7071], [0, -0.7071, 0.7071], [0, 0.7071, -0.7071],
               [0, -0.7071, -0.7071]], dtype=np.float64)


def command_pattern(axis: int, direction: int, level: float = 0.5) -> np.ndarray:
    """(6,) commands that push the vehicle along ``direction`` * body axis ``axis`` (0..5):
    the least-norm thrusts for that unit wrench, scaled so the largest |command| is ``level``."""
    A = np.vstack([_D.T, np.cross(_R, _D).T])
    f = np.linalg.pinv(A) @ (direction * np.eye(6)[axis])
    f[np.abs(f) < 1e-9 * np.abs(f).max()] = 0.0
    return level * f / np.abs(f).max()


def linear_coast(t: np.ndarray, v0: float, d_pos: float, d_neg: float, m: float, b: float = 0.0) -> np.ndarray:
    """Exact solution of m v' = -d(v) v + b from v(0) = v0, including a crossing of zero."""
    t = np.asarray(t, dtype=np.float64)
    s = 1.0 if v0 > 0 else -1.0
    d = d_pos if s > 0 else d_neg
    v_inf = b / d
    v = v_inf + (v0 - v_inf) * np.exp(-d * t / m)
    if b == 0.0 or np.sign(v_inf) == s:
        return v
    t_c = -(m / d) * np.log(-v_inf / (v0 - v_inf))  # v reaches 0 at t_c, then decays towards b / d'
    d2 = d_neg if s > 0 else d_pos
    after = t > t_c
    v[after] = (b / d2) * (1.0 - np.exp(-d2 * (t[after] - t_c) / m))
    return v


def quadratic_coast(t: np.ndarray, v0: float, c: float, m: float) -> np.ndarray:
    """Exact solution of m v' = -c |v| v from v(0) = v0."""
    return v0 / (1.0 + c * abs(v0) * np.asarray(t, dtype=np.float64) / m)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) xyzw quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def simulate_trial(axis: int, direction: int, speed: float, rng: np.random.Generator, *, model: str = "linear",
                   d_pos=TRUE_D_POS, d_neg=TRUE_D_NEG, bias: float = TRUE_BIAS, c=QUAD_C, trial: str = "0",
                   drive_s: float = 2.0, coast_s: float | None = None, rest_s: float = 0.5) -> pd.DataFrame:
    """One coast-down trial as a log DataFrame: rest, drive (thrust on), coast (commands 0).

    The excited axis reaches ``direction * speed`` [m/s or rad/s] at the thrust cut.
    ``bias`` [N] acts on heave only (linear model); the vehicle stays level.
    """
    m = M_DIAG[axis]
    coast_s = coast_s if coast_s is not None else (8.0 if axis < 3 else 3.0)
    dt = 1.0 / RATE_HZ
    n_rest, n_drive, n_coast = (int(round(x * RATE_HZ)) for x in (rest_s, drive_s, coast_s))
    t = np.arange(n_rest + n_drive + n_coast) * dt
    v0 = direction * speed
    b = bias if (model == "linear" and axis == 2) else 0.0
    td = t[n_rest:n_rest + n_drive + 1] - t[n_rest]
    tc = t[n_rest + n_drive:] - t[n_rest + n_drive]
    if model == "linear":
        d = d_pos[axis] if direction > 0 else d_neg[axis]
        # m v' = F + b - d v from rest reaches v0 at the end of the drive: v = v_ss (1 - exp(-d t / m))
        v_ss = v0 / (1.0 - np.exp(-d * drive_s / m))
        drive = v_ss * (1.0 - np.exp(-d * td / m))
        coast = linear_coast(tc, v0, d_pos[axis], d_neg[axis], m, b)
    elif model == "quadratic":
        # m v' = F - c v^2 from rest: v = v_ss tanh(t c v_ss / m), scaled to reach v0 at the cut
        k = c[axis]
        v_ss = 1.1 * speed
        drive = direction * v_ss * np.tanh(k * v_ss * td / m)
        drive *= speed / abs(drive[-1])
        coast = quadratic_coast(tc, v0, k, m)
    else:
        raise ValueError(model)
    vel = np.r_[np.zeros(n_rest), drive[:-1], coast]  # held at rest (e.g. by a diver) before the drive
    nu = np.zeros((len(t), 6))
    nu[:, axis] = vel

    # Pose: a random heading, level; position = integral of R v; attitude = integral of the rate.
    psi = rng.uniform(-np.pi, np.pi)
    q0 = np.array([0.0, 0.0, np.sin(psi / 2), np.cos(psi / 2)])
    angle = np.r_[0.0, np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt)] if axis >= 3 else np.zeros(len(t))
    e = np.eye(3)[axis - 3] if axis >= 3 else np.zeros(3)
    q_rel = np.c_[np.outer(np.sin(angle / 2), e), np.cos(angle / 2)]
    quat = _qmul(np.broadcast_to(q0, q_rel.shape), q_rel)
    pos = np.zeros((len(t), 3))
    if axis < 3:
        c_, s_ = np.cos(psi), np.sin(psi)
        world_dir = np.array([[c_, -s_, 0], [s_, c_, 0], [0, 0, 1]]) @ np.eye(3)[axis]
        dist = np.r_[0.0, np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt)]
        pos = np.outer(dist, world_dir)
    pos = pos + rng.uniform(-5, 5, 3)

    cmd = np.zeros((len(t), 6))
    cmd[n_rest:n_rest + n_drive] = command_pattern(axis, direction)
    noisy_nu = nu + rng.normal(0.0, 1.0, nu.shape) * np.r_[np.full(3, NOISE_VEL), np.full(3, NOISE_RATE)]
    noisy_q = quat + rng.normal(0.0, 1e-4, quat.shape)
    noisy_q /= np.linalg.norm(noisy_q, axis=1, keepdims=True)
    df = pd.DataFrame({"trial": trial, "t": t})
    for k, col in enumerate("xyz"):
        df[col] = pos[:, k] + rng.normal(0.0, NOISE_POS, len(t))
    for k, col in enumerate(("qx", "qy", "qz", "qw")):
        df[col] = noisy_q[:, k]
    for k, col in enumerate("uvwpqr"):
        df[col] = noisy_nu[:, k]
    for k in range(6):
        df[f"cmd{k}"] = cmd[:, k]
    return df


def make_logs(out_dir: str | Path, *, model: str = "linear", seed: int = 0, n_trans: int = 10, n_rot: int = 5,
              **kw) -> list[Path]:
    """Write one log per axis (u.csv, v.parquet, ...) with ``n_trans`` (translation) or
    ``n_rot`` (rotation) trials per direction, speeds spread uniformly over the ranges."""
    rng = np.random.default_rng(seed)
    out_dir = Path(out_dir)
    paths = []
    for axis, name in enumerate("uvwpqr"):
        n = n_trans if axis < 3 else n_rot
        lo, hi = TRANS_SPEEDS if axis < 3 else ROT_SPEEDS
        trials = []
        for direction in (+1, -1):
            for k, speed in enumerate(np.linspace(lo, hi, n) if n > 1 else [hi]):
                trials.append(simulate_trial(axis, direction, float(speed), rng, model=model,
                                             trial=f"{name}{'+' if direction > 0 else '-'}{k}", **kw))
        path = out_dir / f"{model}_{name}.{'csv' if axis % 2 == 0 else 'parquet'}"
        write_log(pd.concat(trials, ignore_index=True), path)
        paths.append(path)
    return paths
