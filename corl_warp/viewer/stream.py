"""Watch training: stream a few worlds of a running Simulator to a viewer.

Usage from a training loop (the viewer serves a page; open the printed URL)::

    from corl_warp.viewer import VehicleViewer, stream_worlds
    viewer = VehicleViewer(port=8090)              # once, before training
    for it in range(iterations):
        ...                                         # rollouts: env.step(...) -> sim.step()
        if it % K == 0:
            stream_worlds(viewer, sim, worlds=[0, 1, 2, 3], goals=goal_pos_np, t=it)
    viewer.close()

Each call draws the current state of the chosen worlds (one frame; cost ~ a few ms plus
one (N, 13) device-to-host copy): the vehicles, their recent trails (one point per call), their
goals (``goals``: (N, 3) world positions, or (len(worlds), 3)) and thrust arrows. Worlds are laid
out on a grid ``spacing`` [m] apart so that copies that share coordinates do not overlap;
set ``spacing=(0, 0, 0)`` to draw true positions. The call never steps the simulator.
"""

from __future__ import annotations

from weakref import WeakKeyDictionary

import numpy as np

from .core import VEHICLE_COLORS, VehicleViewer, _varr

__all__ = ["stream_worlds"]

#: the VehicleViewer made once for each Newton viewer passed in
_WRAPPED: WeakKeyDictionary = WeakKeyDictionary()
#: per VehicleViewer: (simulator id, worlds, spacing) it is laid out for, and the worlds' offsets (N, 3) [m]
_LAYOUT: WeakKeyDictionary = WeakKeyDictionary()


def stream_worlds(viewer, sim, worlds=(0,), goals: np.ndarray | None = None, t: float | None = None,
                  spacing=(6.0, 6.0, 0.0), trail: bool = True, thrust: bool = True) -> VehicleViewer:
    """Draw worlds ``worlds`` of ``sim`` (a :class:`~corl_warp.simulator.Simulator`) in ``viewer``
    (a :class:`VehicleViewer`, or a ``newton.viewer.ViewerViser`` which is wrapped once).
    Returns the VehicleViewer (pass it back next time)."""
    if not isinstance(viewer, VehicleViewer):
        wrapped = _WRAPPED.get(viewer)
        if wrapped is None:
            wrapped = VehicleViewer(viewer=viewer, verbose=False)
            wrapped.follow.value = False
            _WRAPPED[viewer] = wrapped
        viewer = wrapped
    worlds = [int(w) for w in worlds]
    key = (id(sim), tuple(worlds), tuple(spacing))
    layout = _LAYOUT.get(viewer)
    if layout is None or layout[0] != key:
        viewer.set_vehicles(sim.vehicle, sim.num_worlds, model=sim.newton_model, colors=None)
        viewer.viewer.set_visible_worlds(worlds)
        viewer.viewer.set_world_offsets(tuple(float(s) for s in spacing))
        off = viewer.viewer.world_offsets
        offsets = np.zeros((sim.num_worlds, 3)) if off is None else off.numpy().astype(np.float64)
        layout = _LAYOUT[viewer] = (key, offsets)
        viewer.clear_trails()
    off = layout[1][worlds]
    states = sim.states()[worlds].astype(np.float64)
    shown = states.copy()
    shown[:, 0:3] += off
    viewer.begin(float(sim.steps * sim.dt if t is None else t))
    viewer.log_state(sim.state_0)
    for i, w in enumerate(worlds):
        if trail:
            viewer.push_trail(f"world_{w}", shown[i, 0:3], VEHICLE_COLORS[i % len(VEHICLE_COLORS)], length=200)
    if thrust:
        viewer.log_thrust("stream", shown, sim.control.thrust.numpy()[worlds])
    if goals is not None:
        g = np.asarray(goals, dtype=np.float64)
        g = g[worlds] if g.ndim == 2 and len(g) == sim.num_worlds else g
        g = np.broadcast_to(g, (len(worlds), 3)) + off
        viewer.viewer.log_points("/goals/stream", _varr(g), radii=0.1, colors=(0.15, 0.95, 0.35))
    viewer.end()
    return viewer
