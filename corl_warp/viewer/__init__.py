"""Browser viewer (Newton's ViewerViser, served headless on localhost) for vehicles, scenes,
missions and logs.

* :class:`VehicleViewer`: the viewer itself (vehicles from the model, scene meshes, goals,
  path, trails, thrust arrows, a live-numbers panel, a camera that follows the vehicle).
* :func:`replay_logs`: replay one or two trajectory logs with a time slider.
* :func:`run_manual`: fly a live Simulator with one slider per thruster.
* :func:`run_policy`: fly a waypoint mission (:mod:`corl_warp.missions`) with a TorchScript policy.
* :func:`stream_worlds`: hook for training loops, draw chosen worlds of a Simulator every K steps.

Command line: ``corl-warp view --help``. Imports are lazy (viser and newton load on first use).
"""

from __future__ import annotations

import importlib

__all__ = ["VehicleViewer", "replay_logs", "run_manual", "run_policy", "stream_worlds", "policy_controller",
           "export_pd_policy", "load_track"]

_WHERE = {"VehicleViewer": "core", "replay_logs": "replay", "load_track": "replay", "run_manual": "live",
          "run_policy": "live", "policy_controller": "live", "stream_worlds": "stream", "export_pd_policy": "pd_policy"}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
