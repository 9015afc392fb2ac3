"""corl_warp: underwater vehicles on Warp and Newton.

The names below are imported on first use, so that ``import corl_warp`` (and its torch-only parts,
such as :mod:`corl_warp.train.config`'s PPO settings) does not start Warp.
"""

from __future__ import annotations

from ._lazy import lazy_names

_WHERE = {"CorlWarpError": "errors", "InputError": "errors", "SimulationDiverged": "errors", "HydroModel": "model",
          "load_model": "model", "model_from_effects": "model", "Simulator": "simulator", "Vehicle": "vehicle",
          "load_vehicle": "vehicle"}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
