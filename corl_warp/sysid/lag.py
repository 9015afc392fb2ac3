"""The first-order thrust lag under zero-order-hold commands, in closed form.

With ``thruster_lag`` each thrust T follows its target T_cmd (the thrust curve of the
command, docs/spec/effects.md) through T' = (T_cmd - T) / tau_lag. A log holds each row's
command until the next row (docs/spec/data-formats.md), so over the interval from row k at
t_k the target is constant and

    T(t) = T_cmd,k + (T(t_k) - T_cmd,k) exp(-(t - t_k) / tau_lag)

exactly. :func:`lag_states` chains this from row to row (T = 0 at a trial's first row);
:func:`lag_within` evaluates it at offsets inside the intervals (the weak form's quadrature
nodes). Both are used by replay (the thrust state at a window's start), the weak-form fit and
the diagnosis; ``tau_lag <= 0`` is no lag (the thrust is the target, held).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["lag_states", "lag_within"]


def lag_states(t: np.ndarray, target: np.ndarray, tau_lag: float) -> np.ndarray:
    """(n, T) thrust state [N] at each row time ``t`` (n,) [s] of one trial, for row targets
    ``target`` (n, T) [N] held to the next row, from T = 0 at the first row.

    Without a lag (``tau_lag <= 0``) the state at row k is the target held since row k - 1.
    Uniformly sampled rows use one recursive filter (``scipy.signal.lfilter``), irregular ones
    a loop over the rows; both are exact."""
    from scipy.signal import lfilter

    target = np.asarray(target, dtype=np.float64)
    out = np.zeros_like(target)
    if len(t) < 2:
        return out
    if tau_lag <= 0:
        out[1:] = target[:-1]
        return out
    h = np.diff(t)
    med = float(np.median(h))
    if np.all(np.abs(h - med) <= 1e-6 * med + 1e-12):
        a = math.exp(-med / tau_lag)
        out[1:] = lfilter([1.0 - a], [1.0, -a], target[:-1], axis=0)
        return out
    decay = np.exp(-h / tau_lag)
    for k in range(1, len(t)):
        out[k] = target[k - 1] + (out[k - 1] - target[k - 1]) * decay[k - 1]
    return out


def lag_within(target: np.ndarray, start: np.ndarray, offsets: np.ndarray, tau_lag: float) -> np.ndarray:
    """(n, K, T) thrust [N] at ``offsets`` (n, K) [s] after each row's time, inside the row's interval:
    the row's ``target`` (n, T) approached from the state ``start`` (n, T) at the row (from
    :func:`lag_states`). Without a lag it is the target, held."""
    target = np.asarray(target, dtype=np.float64)
    if tau_lag <= 0:
        return np.broadcast_to(target[:, None, :], (target.shape[0], offsets.shape[1], target.shape[1]))
    decay = np.exp(-np.asarray(offsets) / tau_lag)[..., None]
    return target[:, None, :] + (np.asarray(start) - target)[:, None, :] * decay
