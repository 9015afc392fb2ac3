"""Domain randomisation and payloads for training and evaluation.

- Buoyancy (paper "Domain randomisation"): at every reset of a world, its displaced volume is
  drawn uniformly in V0 (1 +/- f) and its COB - COM offset is r_b0 + d, d uniform in the ball
  of radius R (f = 1%, R = 0.01 m for +/-0.453 kg; 2%, 0.02 m for the 0.907 kg payload range).
  A Warp function draws them inside the env's reset kernel into the buoyancy effect's per-world
  arrays (:func:`per_world_buoyancy`).
- Payload: a point mass m_p at r_p (body frame, relative to the nominal COM), optionally with a
  displaced volume V_p at the same point. Mass, COM and inertia (parallel-axis theorem) and the
  COB all move consistently (:func:`payload_mass_properties`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import InputError

__all__ = ["MassProperties", "payload_mass_properties", "sample_ball", "sample_attitude", "per_world_buoyancy",
           "buoyancy_arrays", "private_model"]


@dataclass(frozen=True)
class MassProperties:
    """Rigid-body and hydrostatic figures of a vehicle (body frame, relative to the body origin).

    mass [kg]; com [m] (3,); inertia [kg m^2] (3, 3) about the COM; volume [m^3] (scalar, or (N,)
    per world); cob_from_com [m] (3,) (or (N, 3)): the COB relative to the COM."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    volume: float
    cob_from_com: np.ndarray


def _point_inertia(m: float, d: np.ndarray) -> np.ndarray:
    """Inertia of a point mass m at offset d about the origin: m (|d|^2 E - d d^T)."""
    return m * (float(d @ d) * np.eye(3) - np.outer(d, d))


def payload_mass_properties(base: MassProperties, mass: float, pos, volume: float = 0.0) -> MassProperties:
    """Add a point payload of ``mass`` [kg] and displaced ``volume`` [m^3] at ``pos`` [m] (body
    frame, relative to the base COM). The new COM is the mass-weighted mean, the inertia about it
    follows the parallel-axis theorem, the COB is the volume-weighted mean of the hull's and the
    payload's centres of buoyancy, expressed relative to the new COM."""
    if mass < 0 or volume < 0:
        raise InputError(f"payload mass and volume must be >= 0 (got {mass} kg, {volume} m^3)")
    c0 = np.asarray(base.com, dtype=np.float64)
    r = c0 + np.asarray(pos, dtype=np.float64).reshape(3)
    m = base.mass + mass
    c = (base.mass * c0 + mass * r) / m
    inertia = (np.asarray(base.inertia, dtype=np.float64) + _point_inertia(base.mass, c0 - c)
               + _point_inertia(mass, r - c))
    v0 = np.asarray(base.volume, dtype=np.float64)
    v = v0 + volume
    cob_abs = (v0[..., None] * (c0 + np.asarray(base.cob_from_com, dtype=np.float64)) + volume * r) / v[..., None]
    return MassProperties(m, c, inertia, v if v.ndim else float(v), cob_abs - c)


# -- Warp functions ------------------------------------------------------------------------
@wp.func
def sample_ball(state: wp.uint32, radius: float):
    """A point uniform in the ball of ``radius`` (direction uniform on the sphere, r = R u^(1/3)),
    and the advanced RNG state (Warp passes the state by value: callers must take it back)."""
    s = state
    z = wp.randf(s, -1.0, 1.0)
    phi = wp.randf(s, -wp.pi, wp.pi)
    u = wp.randf(s)
    sz = wp.sqrt(wp.max(0.0, 1.0 - z * z))
    r = radius * wp.pow(u, 1.0 / 3.0)
    return wp.vec3(r * sz * wp.cos(phi), r * sz * wp.sin(phi), r * z), s


@wp.func
def sample_attitude(state: wp.uint32, yaw_range: float, tilt_range: float):
    """Yaw uniform in +/- ``yaw_range``, roll and pitch uniform in +/- ``tilt_range`` [rad] (Z-Y-X
    Euler angles), as a world-from-body quaternion; and the advanced RNG state."""
    s = state
    yaw = wp.randf(s, -yaw_range, yaw_range)
    pitch = wp.randf(s, -tilt_range, tilt_range)
    roll = wp.randf(s, -tilt_range, tilt_range)
    return wp.quat_rpy(roll, pitch, yaw), s


# -- host helpers --------------------------------------------------------------------------
def private_model(model):
    """A copy of ``model`` whose effects are fresh objects with copied parameter values, so that
    binding them to a simulator (and widening parameters to one row per world) leaves the
    caller's model untouched."""
    from ..model import HydroModel

    effects = []
    for e in model.effects:
        e2 = copy.copy(e)
        e2.values = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in e.values.items()}
        e2.__dict__.pop("sim", None)
        effects.append(e2)
    return HydroModel(model.vehicle, effects, model.path, model.description)


def per_world_buoyancy(model, num_worlds: int):
    """Widen the buoyancy effect's volume and cob to one row per world (call before building the
    Simulator). Returns the effect; after binding, its per-world device arrays are
    :func:`buoyancy_arrays`."""
    b = model.effect("buoyancy")
    if b is None:
        raise InputError("domain randomisation of buoyancy needs a 'buoyancy' effect in the model "
                         f"(effects: {', '.join(model.effect_names) or 'none'})")
    vol = b.values["volume"].reshape(-1)
    cob = b.values["cob"].reshape(-1, 3)
    b.set("volume", np.broadcast_to(vol, (num_worlds,)).copy() if len(vol) == 1 else vol)
    b.set("cob", np.broadcast_to(cob, (num_worlds, 3)).copy() if len(cob) == 1 else cob)
    return b


def buoyancy_arrays(effect) -> tuple[wp.array, wp.array]:
    """The bound buoyancy effect's per-world device arrays (volume (N,) [m^3], cob (N,) vec3 [m]).

    Written in place by the env's reset kernel, so a captured CUDA graph stays valid."""
    return effect.volume_array, effect.cob_array
