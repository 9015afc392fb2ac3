"""The effect vocabulary: one module per physical effect (its Warp functions, kernel, launcher
``eval_<effect>`` and :class:`Effect` class), over the explicit simulation parameters of
:mod:`corl_warp.effects.params`.

Importing this package registers every built-in effect (each module below registers its own);
docs/spec/effects.md describes them and the model-file format.
"""

from . import (added_mass, buoyancy, cob_offset, coupled_drag, current, hull_drag, inertia_box,  # noqa: F401
               linear_drag, net_buoyancy, polynomial_drag, quadratic_drag, sdm, thruster_asymmetry, thruster_gain,
               thruster_lag)
from .base import EFFECTS, Effect, Param, make_effect, register
from .params import HydroParams, ThrusterParams

__all__ = ["Param", "Effect", "EFFECTS", "register", "make_effect", "HydroParams", "ThrusterParams"]
