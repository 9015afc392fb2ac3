"""Statistics shared by the fit and the diagnosis: sensor-noise levels of logs, robust covariance.

- :func:`noise_levels`: the per-axis velocity noise of logged trials from the second differences
  of the measured body velocities (smooth motion has small second differences; white noise of
  standard deviation s has second differences of standard deviation s sqrt(6)), taken robustly
  (1.4826 x the median absolute deviation) so that steps and impacts do not count.
- :func:`white_noise_std`: the same estimate for one sampled signal, from differences of a chosen
  order (k-th differences of white noise of standard deviation s have standard deviation
  s sqrt(C(2k, k))); third differences suit damped oscillations, whose second differences at
  50 Hz are as large as the noise.
- :func:`robust_cov`: the cluster-robust (sandwich) covariance of a linearised least-squares
  problem, for errors correlated within clusters (overlapping weak-form windows, the noisy start
  state of a multiple-shooting window), with the usual small-sample correction.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["NOISE_FLOOR", "noise_levels", "white_noise_std", "robust_cov"]

NOISE_FLOOR = 1e-6  # [m/s, rad/s] smallest noise level reported (noise-free logs)


def noise_levels(trials: Sequence, floor: float = NOISE_FLOOR) -> np.ndarray:
    """(6,) per-axis velocity noise [m/s, rad/s] of ``trials`` (:class:`~corl_warp.sysid.replay.Trial`):
    1.4826 x the median absolute deviation of the second differences of ``nu``, / sqrt(6)."""
    d2 = np.concatenate([np.diff(tr.nu, n=2, axis=0) for tr in trials if len(tr.t) > 2])
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return np.maximum(1.4826 * mad / math.sqrt(6.0), floor)


def white_noise_std(y: np.ndarray, order: int = 3, floor: float = NOISE_FLOOR) -> float:
    """White-noise standard deviation of the samples ``y`` (n,) of a smooth signal: 1.4826 x the
    median absolute deviation of its ``order``-th differences, / sqrt(C(2 order, order)). NaN for
    fewer than ``order`` + 2 samples."""
    y = np.asarray(y, dtype=np.float64)
    if len(y) < order + 2:
        return float("nan")
    d = np.diff(y, n=order)
    mad = float(np.median(np.abs(d - np.median(d))))
    return max(1.4826 * mad / math.sqrt(math.comb(2 * order, order)), floor)


def robust_cov(X: np.ndarray, r: np.ndarray, clusters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Covariances of the least-squares solution of X dx = r at its optimum.

    ``X`` (m, P) the (weighted) design or Jacobian, ``r`` (m,) the residuals, ``clusters`` (m,)
    an id per row. Returns (cluster-robust covariance (P, P), classical s^2 (X^T X)^-1 (P, P))."""
    XtX_inv = np.linalg.pinv(X.T @ X)
    dof = max(len(r) - X.shape[1], 1)
    classical = XtX_inv * float(r @ r) / dof
    ids, inv = np.unique(clusters, return_inverse=True)
    G = len(ids)
    scores = np.zeros((G, X.shape[1]))
    np.add.at(scores, inv, X * r[:, None])
    S = scores.T @ scores
    corr = G / max(G - 1, 1) * (len(r) - 1) / dof
    robust = XtX_inv @ S @ XtX_inv * corr
    return robust, classical
