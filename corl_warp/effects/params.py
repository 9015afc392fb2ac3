"""Explicit per-world simulation parameters that effects read and config effects write.

Like Newton's ``Model``/``State``/``Control``, the parameters shared between effects are plain
objects of device arrays, passed to the launchers as arguments:

- :class:`HydroParams`: the water current and the added mass, read by every effect that works
  on the velocity relative to the water and by the added-mass fold of the dynamics;
- :class:`ThrusterParams`: the thrusters' geometry and curve (from the vehicle) and the
  per-world reverse factor, lag time constant and per-thruster gains, read by the thruster kernel.

Both hold one row per world; a setter given one row broadcasts it to every world. Setters write
into the arrays in place, so a captured CUDA graph keeps reading the current values.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..errors import InputError

__all__ = ["HydroParams", "ThrusterParams"]


def _rows(values, num_worlds: int, width: int, what: str) -> np.ndarray:
    """``values`` as (num_worlds, width) float32: one row (broadcast) or one row per world."""
    v = np.asarray(values, dtype=np.float32)
    v = v.reshape(1, -1) if v.ndim == 0 or v.size == width else v.reshape(v.shape[0], -1)
    if v.shape[1] != width or v.shape[0] not in (1, num_worlds):
        raise InputError(f"'{what}' needs {width} value{'s' if width > 1 else ''} for all worlds or one row of "
                         f"{width} per world ({num_worlds}), got shape {np.shape(values)}")
    return np.ascontiguousarray(np.broadcast_to(v, (num_worlds, width)))


class HydroParams:
    """Per-world hydrodynamic parameters.

    Attributes:
        current: (N,) vec3, water velocity v_c [m/s], world frame (the ``current`` effect).
        added_mass: (N, 6) diagonal added mass M_A [kg, kg m^2] (the ``added_mass`` effect).
        fold_added_mass: whether the dynamics fold M_A into the equations of motion; set by
            :meth:`set_added_mass`.
    """

    def __init__(self, num_worlds: int, device):
        self.num_worlds = int(num_worlds)
        self.device = wp.get_device(device)
        self.current = wp.zeros(self.num_worlds, dtype=wp.vec3, device=self.device)
        self.added_mass = wp.zeros((self.num_worlds, 6), dtype=float, device=self.device)
        self.fold_added_mass = False

    def set_current(self, v_c) -> None:
        """Water velocity [m/s], world frame: (3,) for all worlds or (N, 3)."""
        self.current.assign(_rows(v_c, self.num_worlds, 3, "current"))

    def set_added_mass(self, m_a) -> None:
        """Diagonal added mass [kg, kg m^2]: (6,) for all worlds or (N, 6); folds it into the dynamics."""
        self.added_mass.assign(_rows(m_a, self.num_worlds, 6, "added_mass"))
        self.fold_added_mass = True


class ThrusterParams:
    """The vehicle's T thrusters and their per-world parameters.

    Attributes:
        pos, dir: (T,) vec3, thrust point [m] and unit direction, body frame (from the vehicle).
        dead_band, max_fwd, max_rev, exponent: (T,) thrust curve (command dead band, maximum
            forward and reverse thrust [N], exponent), see docs/spec/vehicle.md.
        k_rev: (N,) reverse-thrust factor [-] (the ``thruster_asymmetry`` effect), 1 by default.
        tau_lag: (N,) first-order thrust time constant [s] (the ``thruster_lag`` effect), 0 = none.
        gain: (N, T) thrust gain of each thruster [-] (the ``thruster_gain`` effect), 1 by default.
    """

    def __init__(self, vehicle, num_worlds: int, device):
        self.num_worlds = int(num_worlds)
        self.device = dev = wp.get_device(device)
        v = vehicle

        def arr(a, dtype=float):
            return wp.array(np.asarray(a, dtype=np.float32), dtype=dtype, device=dev)

        self.pos, self.dir = arr(v.thruster_pos, wp.vec3), arr(v.thruster_dir, wp.vec3)
        self.dead_band, self.max_fwd = arr(v.thruster_dead_band), arr(v.thruster_max_fwd)
        self.max_rev, self.exponent = arr(v.thruster_max_rev), arr(v.thruster_exponent)
        self.k_rev = wp.ones(self.num_worlds, dtype=float, device=dev)
        self.tau_lag = wp.zeros(self.num_worlds, dtype=float, device=dev)
        self.num_thrusters = int(v.num_thrusters)
        self.gain = wp.array(np.ones((self.num_worlds, self.num_thrusters), dtype=np.float32), dtype=float,
                             device=dev)

    def set_k_rev(self, k_rev) -> None:
        """Reverse-thrust factor [-]: one value for all worlds or (N,)."""
        self.k_rev.assign(_rows(k_rev, self.num_worlds, 1, "k_rev").reshape(-1))

    def set_tau_lag(self, tau_lag) -> None:
        """Thrust time constant [s]: one value for all worlds or (N,); 0 applies the command at once."""
        self.tau_lag.assign(_rows(tau_lag, self.num_worlds, 1, "tau_lag").reshape(-1))

    def set_gain(self, gain) -> None:
        """Thrust gain per thruster [-]: (T,) for all worlds or (N, T)."""
        self.gain.assign(_rows(gain, self.num_worlds, self.num_thrusters, "gain"))
