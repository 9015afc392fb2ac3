"""corl_warp: underwater vehicles on Warp and Newton.

The names below are imported on first use, so that ``import corl_warp`` (and its torch-only parts,
such as :mod:`corl_warp.train.runner`'s PPO settings) does not start Warp.
"""

from __future__ import annotations

import importlib

__all__ = ["CorlWarpError", "InputError", "SimulationDiverged", "HydroModel", "load_model", "model_from_effects",
           "Simulator", "Vehicle", "load_vehicle"]

_WHERE = {"CorlWarpError": "errors", "InputError": "errors", "SimulationDiverged": "errors", "HydroModel": "model",
          "load_model": "model", "model_from_effects": "model", "Simulator": "simulator", "Vehicle": "vehicle",
          "load_vehicle": "vehicle"}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
