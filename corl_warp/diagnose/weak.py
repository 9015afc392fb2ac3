"""Sensor noise of trajectory logs for the diagnosis: the attitude-noise level, and noise injection.

The weak-form residual itself (windows, test function, quadrature, the residual of a model) is
:mod:`corl_warp.sysid.weakform`; the velocity-noise level is
:func:`corl_warp.sysid.stats.noise_levels`. Here: :func:`attitude_noise`, the attitude noise of
the logs (the diagnosis needs it to tell a tilt from noise, and to simulate its null), and
:func:`perturb_states`, white sensor noise added to states (noise injection, the null replicates).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..rotations import quat_mul
from ..sysid.replay import Trial

__all__ = ["attitude_noise", "perturb_states"]


def attitude_noise(trials: Sequence[Trial]) -> float:
    """Attitude noise [rad] per component: robust std of the second difference of the body-frame
    rotation increments between rows, / sqrt(6) (white noise on the attitude)."""
    parts = []
    for tr in trials:
        q = tr.quat / np.linalg.norm(tr.quat, axis=1, keepdims=True)
        if len(q) < 4:
            continue
        conj = q[:-1] * np.array([-1.0, -1.0, -1.0, 1.0])
        dq = quat_mul(conj, q[1:])
        dq *= np.sign(dq[:, 3:4] + 1e-300)
        inc = 2.0 * dq[:, :3]
        parts.append(np.diff(inc, axis=0))
    if not parts:
        return 0.0
    d = np.concatenate(parts)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return float(np.median(1.4826 * mad / math.sqrt(6.0)))


def perturb_states(states: np.ndarray, rng: np.random.Generator, sigma_nu: np.ndarray, sigma_att: float
                   ) -> np.ndarray:
    """States (n, 13) plus white noise: body velocities ``sigma_nu`` (6,), attitude ``sigma_att`` [rad]."""
    out = np.array(states, dtype=np.float64, copy=True)
    out[:, 7:13] += rng.normal(0.0, 1.0, (len(out), 6)) * sigma_nu
    if sigma_att > 0:
        half = 0.5 * rng.normal(0.0, sigma_att, (len(out), 3))
        ang = np.linalg.norm(half, axis=-1, keepdims=True)
        dq = np.concatenate([half * np.sinc(ang / np.pi), np.cos(ang)], axis=-1)
        q = quat_mul(out[:, 3:7], dq)
        out[:, 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out
