"""corl_warp: underwater vehicles on Warp and Newton."""

from .errors import CorlWarpError, InputError, SimulationDiverged
from .model import HydroModel, load_model, model_from_effects
from .simulator import Simulator
from .vehicle import Vehicle, load_vehicle

__all__ = ["CorlWarpError", "InputError", "SimulationDiverged", "HydroModel", "load_model", "model_from_effects",
           "Simulator", "Vehicle", "load_vehicle"]
