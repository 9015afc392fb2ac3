"""The effect vocabulary: named physical effects with declared, validated parameters.

An effect (docs/spec/effects.md) is a named term of the hydrodynamic model. It declares
its parameters (each a per-world array: row 0 broadcasts to every world, so domain
randomisation is a wider array), and, once bound to a :class:`~corl_warp.simulator.Simulator`,
adds its wrench to ``State.body_f`` (world frame, about the COM) or writes the explicit
simulation parameters (:class:`~corl_warp.effects.params.HydroParams`,
:class:`~corl_warp.effects.params.ThrusterParams`: ``current``, ``added_mass``, thruster effects).

An effect's ``role`` says what it contributes: ``"hydrodynamic"`` effects make up the
hydrodynamic wrench (``Simulator.hydro_wrench``), ``"hydrostatic"`` ones act through weight and
buoyancy, ``"config"`` ones add no wrench of their own but set parameters others read.

Adding an effect is subclassing :class:`Effect` and decorating it with :func:`register`; the
built-in effects register when :mod:`corl_warp.effects` imports their modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..errors import InputError
from ..io.validate import PARAM_LIMIT

if TYPE_CHECKING:  # pragma: no cover
    from ..simulator import Simulator
    from ..vehicle import Vehicle
    from .fitting import FitSpec
    from .params import HydroParams

__all__ = ["Param", "Effect", "EFFECTS", "register", "make_effect", "WATER_PARAMS"]

@dataclass(frozen=True)
class Param:
    """A parameter of an effect: ``shape`` per world, SI ``unit``, allowed range [lo, hi]."""

    name: str
    shape: tuple[int, ...]
    unit: str
    doc: str
    lo: float = -math.inf
    hi: float = math.inf
    kind: str = "float"  # "float", "path" or "choice"
    choices: tuple[str, ...] = ()
    integer: bool = False  # a count (e.g. grid points): whole numbers only
    #: one value per thruster of the vehicle: the shape is (vehicle.num_thrusters,), ``shape`` is ignored
    per_thruster: bool = False

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    def shape_for(self, vehicle) -> tuple[int, ...]:
        """The parameter's shape on ``vehicle`` (its thruster count for a per-thruster parameter)."""
        return (int(vehicle.num_thrusters),) if self.per_thruster else self.shape


#: the water's density and viscosity, parameters of the effects that model the flow around the hull
#: (their defaults are the vehicle's water)
WATER_PARAMS = (
    Param("rho", (), "kg/m^3", "fluid density", lo=0.0),
    Param("mu", (), "Pa s", "fluid dynamic viscosity", lo=0.0),
)

EFFECTS: dict[str, type["Effect"]] = {}


def register(cls: type["Effect"]) -> type["Effect"]:
    """Class decorator: add an effect to the public vocabulary under ``cls.name``."""
    if cls.name in EFFECTS:
        raise ValueError(f"effect '{cls.name}' registered twice")
    EFFECTS[cls.name] = cls
    return cls


class Effect:
    """Base class. Subclasses set ``name``, ``role``, ``params`` (and ``fit`` when fittable) and implement
    ``defaults``/``bind``/``apply``."""

    name: ClassVar[str]
    role: ClassVar[str]
    params: ClassVar[tuple[Param, ...]] = ()
    #: groups of parameters of which exactly one may be given (e.g. d | d_pos + d_neg)
    alternatives: ClassVar[tuple[tuple[str, ...], ...]] = ()
    #: how the effect is fitted (:class:`~corl_warp.effects.fitting.FitSpec`), None: not fittable
    fit: ClassVar["FitSpec | None"] = None
    #: the simulator this effect is bound to (set by :meth:`bind`), None before
    sim: "Simulator | None" = None

    def __init__(self, vehicle: "Vehicle", values: dict | None = None, where: str = ""):
        self.vehicle = vehicle
        self.where = where or f"effect '{self.name}'"
        self.values: dict[str, np.ndarray] = {}
        given = dict(values or {})
        for key in given:
            if key not in self.param_names():
                allowed = ", ".join(self.param_names()) or "none"
                raise InputError(f"{self.where}: unknown parameter '{key}' (allowed: {allowed})")
        given = self._resolve_alternatives(given)
        defaults = self.defaults(vehicle)
        for p in self.params:
            if p.name in given:
                self.values[p.name] = self._validate(p, given[p.name])
            elif p.name in defaults:
                self.values[p.name] = self._validate(p, defaults[p.name])

    # -- parameters -------------------------------------------------------------------------
    @classmethod
    def param_names(cls) -> list[str]:
        return [p.name for p in cls.params]

    @classmethod
    def param(cls, name: str) -> Param:
        for p in cls.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self, vehicle: "Vehicle") -> dict:
        """Values of parameters not given: the vehicle's own figures, or a neutral value. Here: the
        neutral value of a fittable effect (:attr:`FitSpec.default
        <corl_warp.effects.fitting.FitSpec.default>`, where the effect adds nothing), else none."""
        if self.fit is None:
            return {}
        keys = dict.fromkeys(self.fit.value_key(p) for p in self.fit.params)
        return {k: np.full(self.param(k).shape_for(vehicle), self.fit.default) for k in keys}

    def _resolve_alternatives(self, given: dict) -> dict:
        return given

    def _validate(self, p: Param, value) -> np.ndarray:
        if p.kind == "path":
            if not isinstance(value, str):
                raise InputError(f"{self.where}: parameter '{p.name}' must be a file path (string), got {value!r}")
            return value  # type: ignore[return-value]
        if p.kind == "choice":
            if value not in p.choices:
                raise InputError(f"{self.where}: parameter '{p.name}' must be one of {', '.join(p.choices)}, "
                                 f"got {value!r}")
            return value  # type: ignore[return-value]
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{self.where}: parameter '{p.name}' must be numeric [{p.unit}], got {value!r}") from None
        # accept exactly the per-world shape, or (W, *shape) for per-world values
        shape = p.shape_for(self.vehicle)
        size = int(np.prod(shape)) if shape else 1
        if arr.shape == shape:
            arr = arr.reshape((1,) + shape)
        elif arr.ndim == len(shape) + 1 and arr.shape[1:] == shape and arr.shape[0] >= 1:
            pass
        else:
            want = f"{size} value{'s' if size != 1 else ''}" if len(shape) <= 1 else f"shape {shape}"
            if p.per_thruster:
                want += f" (one per thruster of {getattr(self.vehicle.path, 'name', 'the vehicle')})"
            got = arr.size if arr.ndim <= 1 else f"shape {arr.shape}"
            raise InputError(f"{self.where}: parameter '{p.name}' needs {want} [{p.unit}], got {got}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{self.where}: parameter '{p.name}' contains NaN or inf")
        if np.any(np.abs(arr) > PARAM_LIMIT):  # the kernels' float32 products would overflow
            raise InputError(f"{self.where}: parameter '{p.name}' must lie within +/-{PARAM_LIMIT:g} {p.unit} "
                             f"(the simulator computes in float32), got {arr.reshape(-1).tolist()}")
        if p.integer and not np.all(arr == np.round(arr)):
            raise InputError(f"{self.where}: parameter '{p.name}' must be a whole number, got "
                             f"{arr.reshape(-1).tolist()}")
        if np.any(arr < p.lo) or np.any(arr > p.hi):
            raise InputError(f"{self.where}: parameter '{p.name}' must lie in [{p.lo}, {p.hi}] {p.unit}, "
                             f"got {arr.reshape(-1).tolist()}")
        return arr

    def set(self, name: str, value) -> None:
        """Set a parameter: one value for all worlds, or one row per world. Rebinds if bound."""
        self.values[name] = self._validate(self.param(name), value)
        self.rebind()

    def rebind(self) -> None:
        """Re-allocate this effect's device arrays after a change, if it is bound to a simulator."""
        if self.sim is not None:
            self.bind(self.sim)
            self.sim.invalidate_graph()  # a captured graph holds the old arrays

    def world_values(self, name: str, num_worlds: int) -> np.ndarray:
        """(W, *shape) float32 array for the kernel; W is 1 (broadcast) or ``num_worlds``."""
        arr = self.values[name]
        if arr.shape[0] not in (1, num_worlds):
            raise InputError(f"{self.where}: parameter '{name}' has {arr.shape[0]} rows; "
                             f"expected 1 or one per world ({num_worlds})")
        return np.ascontiguousarray(arr, dtype=np.float32)

    def to_toml_values(self) -> dict:
        """Parameters as plain lists for writing a model file (row 0 when per-world)."""
        out = {}
        for p in self.params:
            if p.name not in self.values:
                continue
            v = self.values[p.name]
            if p.kind in ("path", "choice"):
                out[p.name] = v
                continue
            row = v[0]
            out[p.name] = float(row) if row.ndim == 0 else row.tolist()
        return out

    # -- simulation ------------------------------------------------------------------------
    def bind(self, sim: "Simulator") -> None:
        """Allocate device arrays for ``sim`` (its ``num_worlds``, ``device``, ``use_graph``) or write
        this effect's values into ``sim.hydro_params`` / ``sim.thruster_params``; called when the
        simulator is built and again after :meth:`set`."""
        self.sim = sim

    def apply(self, model, state, params: "HydroParams") -> None:
        """Add this effect's wrench to ``state.body_f`` (world frame, about the COM).

        ``model`` is Newton's model (body mass, inertia, COM per world), ``state`` Newton's state,
        ``params`` the per-world hydrodynamic parameters (current, added mass)."""


def make_effect(name: str, vehicle: "Vehicle", values: dict | None = None, where: str = "") -> Effect:
    """Construct a registered effect by its vocabulary name."""
    if name not in EFFECTS:
        known = ", ".join(sorted(EFFECTS))
        raise InputError(f"{where or 'model'}: unknown effect '{name}' (known effects: {known})")
    return EFFECTS[name](vehicle, values, where=where)
