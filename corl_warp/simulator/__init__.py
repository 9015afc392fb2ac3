"""N parallel worlds of one vehicle, stepped by Newton under a hydrodynamic model.

:class:`Simulator` (in :mod:`.core`) runs the step over explicit state: Newton's model and
states, :class:`~corl_warp.effects.params.HydroParams`,
:class:`~corl_warp.effects.params.ThrusterParams` and :class:`Control`. The step's own
kernels live beside it: :mod:`.thrusters`, :mod:`.dynamics` (weight and the added-mass fold),
:mod:`.health`, :mod:`.state_io` (vehicle state rows of :data:`STATE_WIDTH` floats).
"""

from ..effects.params import HydroParams, ThrusterParams
from .control import Control
from .core import Simulator, identity_states
from .state_io import STATE_WIDTH

__all__ = ["Simulator", "identity_states", "HydroParams", "ThrusterParams", "Control", "STATE_WIDTH"]
