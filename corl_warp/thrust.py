"""The thrust curve in numpy and its inverse (docs/spec/vehicle.md); the Warp kernel's twin is
:func:`corl_warp.simulator.thrusters.thrust_curve`.

A command a in [-1, 1] with dead band d gives, with s = ((|a| - d) / (1 - d))^e,
thrust = max_fwd s for a > d, -k_rev max_rev s for a < -d, and 0 inside the dead band; times each
thruster's gain (the ``thruster_gain`` effect) when given.
"""

from __future__ import annotations

import numpy as np

__all__ = ["thrust_curve", "thrust_to_command"]


def thrust_curve(vehicle, cmd: np.ndarray, k_rev: float = 1.0, gain=None) -> np.ndarray:
    """Thrust [N] (..., T) for commands (..., T) (clipped to [-1, 1]) of ``vehicle``'s thrusters;
    ``gain`` (T,) per-thruster factors (None: 1)."""
    a = np.clip(np.asarray(cmd, dtype=np.float64), -1.0, 1.0)
    db = vehicle.thruster_dead_band
    s = (np.clip(np.abs(a) - db, 0.0, None) / (1.0 - db)) ** vehicle.thruster_exponent
    f = np.where(a > 0, vehicle.thruster_max_fwd * s, -k_rev * vehicle.thruster_max_rev * s)
    f = np.where(np.abs(a) <= db, 0.0, f)
    return f if gain is None else f * np.asarray(gain, dtype=np.float64)


def thrust_to_command(vehicle, thrust: np.ndarray) -> np.ndarray:
    """Commands in [-1, 1] (..., T) giving ``thrust`` [N] (..., T) on the nominal curve (k_rev = 1).

    Thrust beyond a thruster's maximum saturates at |command| = 1; zero thrust is command 0
    (not the dead band's edge).
    """
    f = np.asarray(thrust, dtype=np.float64)
    db, e = vehicle.thruster_dead_band, vehicle.thruster_exponent
    fmax = np.where(f > 0, vehicle.thruster_max_fwd, vehicle.thruster_max_rev)
    s = np.clip(np.abs(f) / fmax, 0.0, 1.0) ** (1.0 / e)
    return np.where(np.abs(f) > 0, np.sign(f) * (db + (1.0 - db) * s), 0.0)
