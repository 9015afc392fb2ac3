"""Surrogate drag model (SDM): MLPs from body velocity to hydrodynamic wrench, fit to CFD tables.

- :mod:`.model`: :class:`SurrogateDragModel` (``lin_net``/``ang_net`` Sequentials plus
  normalisation buffers; the layout other back ends read is in its docstring).
- :mod:`.file`: :func:`save_sdm` / :func:`load_sdm`, the weights file and its metadata.
- :mod:`.train`: :func:`train_sdm` with :class:`SDMTrainConfig` (the paper's recipe).
"""

from .file import FORMAT_VERSION, check_metadata, load_sdm, save_sdm, vehicle_identity
from .model import INPUTS, NETS, OUTPUTS, SurrogateDragModel
from .train import SDMTrainConfig, SDMTrainResult, checkpoint_path, train_sdm

__all__ = [
    "SurrogateDragModel", "NETS", "INPUTS", "OUTPUTS",
    "save_sdm", "load_sdm", "check_metadata", "vehicle_identity", "FORMAT_VERSION",
    "SDMTrainConfig", "SDMTrainResult", "train_sdm", "checkpoint_path",
]
