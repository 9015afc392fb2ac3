"""Load a vehicle USD into a Newton ModelBuilder, replicate N worlds, finalize on a device."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..vehicle import Vehicle

__all__ = ["build_worlds"]


def build_worlds(vehicle: Vehicle, num_worlds: int, device=None, scene_builder=None):
    """A finalized ``newton.Model`` with one free rigid vehicle per world, body i in world i.

    Newton runs with zero gravity: weight is applied with the hydrostatics, so that added
    mass acts on it too (see :mod:`corl_warp.simulator.dynamics`). ``scene_builder`` (a
    ``ModelBuilder`` with static shapes, e.g. a reef) is added as shared, world -1 geometry.
    """
    import newton

    if num_worlds < 1:
        raise InputError(f"num_worlds must be >= 1, got {num_worlds}")
    vb = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, 0.0))
    vb.add_usd(str(vehicle.path), load_sites=False)
    if vb.body_count != 1:
        raise InputError(f"{vehicle.path}: expected one rigid body, Newton found {vb.body_count}")
    # Newton must see the same mass properties the library reads from the USD.
    if not np.isclose(vb.body_mass[0], vehicle.mass, rtol=1e-5):
        raise InputError(f"{vehicle.path}: Newton mass {vb.body_mass[0]} differs from the USD's {vehicle.mass}")
    # Collisions between copies or with a scene are opt-in; by default bodies fly freely.
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, 0.0))
    if scene_builder is not None:
        builder.add_builder(scene_builder)  # static shapes of the shared world (-1)
    builder.replicate(vb, num_worlds)
    model = builder.finalize(device=device)
    if model.body_count != num_worlds:
        raise InputError(f"expected {num_worlds} bodies after replication, got {model.body_count}")
    return model
