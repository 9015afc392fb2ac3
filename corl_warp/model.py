"""Hydrodynamic models: a vehicle plus an ordered list of effects, read from TOML model files.

Format (docs/spec/effects.md)::

    vehicle = "assets/usd/reference_auv.usda"   # relative to the model file, the cwd, else the package's

    [[effect]]
    name = "buoyancy"

    [[effect]]
    name = "linear_drag"
    d = [12.0, 18.0, 20.0, 1.5, 2.5, 2.0]

Every error names the file and the line.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .assets import REFERENCE_VEHICLE, asset_name, locate, resolve_asset
from .effects import EFFECTS, Effect, make_effect
from .errors import InputError
from .io.atomic import atomic_write_text
from .vehicle import Vehicle, load_vehicle

__all__ = ["HydroModel", "load_model", "model_from_effects"]

TOP_LEVEL_KEYS = ("vehicle", "effect", "description")


@dataclass
class HydroModel:
    """A vehicle and its ordered effects. ``effect(name)`` finds one by its vocabulary name."""

    vehicle: Vehicle
    effects: list[Effect] = field(default_factory=list)
    path: Path | None = None
    description: str = ""

    def effect(self, name: str) -> Effect | None:
        for e in self.effects:
            if e.name == name:
                return e
        return None

    def has(self, name: str) -> bool:
        return self.effect(name) is not None

    @property
    def effect_names(self) -> list[str]:
        return [e.name for e in self.effects]

    def with_effect(self, name: str, **values) -> "HydroModel":
        """A copy with the effect added at the end, or replaced where it stands (keeping the place its
        errors name), with the given parameter values."""
        old = self.effect(name)
        new = make_effect(name, self.vehicle, values, where=old.where if old is not None else "")
        effects = [new if e is old else e for e in self.effects] if old is not None else [*self.effects, new]
        return HydroModel(self.vehicle, effects, self.path, self.description)

    def without(self, name: str) -> "HydroModel":
        return HydroModel(self.vehicle, [e for e in self.effects if e.name != name], self.path, self.description)

    def to_toml(self, relative_to: Path | None = None) -> str:
        """The model file's text. Packaged files are named ``assets/...``; other files relative to
        ``relative_to`` (the model file's folder) where given."""
        vpath = _file_ref(self.vehicle.path, relative_to)
        lines = []
        if self.description:
            lines.append(f"description = {_toml_value(self.description)}")
        lines.append(f"vehicle = {_toml_value(str(vpath))}")
        for e in self.effects:
            lines += ["", "[[effect]]", f"name = {_toml_value(e.name)}"]
            for k, v in e.to_toml_values().items():
                if e.param(k).kind == "path":
                    v = _file_ref(Path(v), relative_to)
                lines.append(f"{k} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write the model file atomically; the vehicle path is written relative to it."""
        path = Path(path)
        atomic_write_text(path, self.to_toml(relative_to=path.resolve().parent))
        return path


def _file_ref(target: Path, base: Path | None) -> str:
    """How a model file names a file: ``assets/...`` for a packaged one, else relative to ``base``."""
    import os

    name = asset_name(target)
    if name is not None:
        return name
    if base is None:
        return str(target)
    try:
        return os.path.relpath(Path(target).resolve(), base)
    except ValueError:  # another drive
        return str(target)


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    return repr(float(v))


def _line_index(text: str):
    """Map (effect k, key) -> 1-based line number in a model file, for error messages."""
    lines = text.splitlines()
    headers = [i for i, s in enumerate(lines) if re.match(r"^\s*\[\[\s*effect\s*\]\]", s)]

    def find(k: int | None, key: str | None) -> int | None:
        if k is None:
            lo, hi = 0, headers[0] if headers else len(lines)
        else:
            if k >= len(headers):
                return None
            lo, hi = headers[k], headers[k + 1] if k + 1 < len(headers) else len(lines)
            if key is None:
                return lo + 1
        pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
        for i in range(lo, hi):
            if pat.match(lines[i]):
                return i + 1
        return None if k is None else lo + 1

    return find


def load_model(path: str | Path) -> HydroModel:
    """Read and validate a model file. Unknown effects or parameters, wrong lengths and
    out-of-range values raise :class:`InputError` naming the file and line."""
    path = locate(path)
    if not path.is_file():
        raise InputError(f"model file '{path}' " + ("is a folder" if path.is_dir() else "does not exist"))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a UTF-8 text file (byte {e.start}); a model file is TOML text") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None
    line = _line_index(text)

    def at(k: int | None, key: str | None = None) -> str:
        n = line(k, key)
        return f"{path}, line {n}" if n else str(path)

    for key in doc:
        if key not in TOP_LEVEL_KEYS:
            raise InputError(f"{at(None, key)}: unknown key '{key}' (allowed: {', '.join(TOP_LEVEL_KEYS)})")
    if not isinstance(doc.get("description", ""), str):
        raise InputError(f"{at(None, 'description')}: 'description' must be a string")
    vname = doc.get("vehicle", str(REFERENCE_VEHICLE))
    if not isinstance(vname, str):
        raise InputError(f"{at(None, 'vehicle')}: 'vehicle' must be a path string")
    try:
        vpath = resolve_asset(vname, relative_to=path.resolve().parent)
    except InputError as e:
        raise InputError(f"{at(None, 'vehicle')}: {e}") from None
    try:
        vehicle = load_vehicle(vpath)
    except InputError as e:  # the model file and line that name the vehicle, then the USD's own message
        raise InputError(f"{at(None, 'vehicle')}: vehicle: {e}" if "vehicle" in doc else str(e)) from None
    if not doc.get("effect"):
        raise InputError(f"{path}: no [[effect]] table: a model file names at least one effect "
                         f"(docs/spec/effects.md)" + ("; the file is empty" if not text.strip() else ""))
    raw_effects = doc.get("effect", [])
    if not isinstance(raw_effects, list):
        raise InputError(f"{path}: 'effect' must be an array of tables ([[effect]])")
    effects: list[Effect] = []
    for k, raw in enumerate(raw_effects):
        if not isinstance(raw, dict) or "name" not in raw:
            raise InputError(f"{at(k)}: an [[effect]] needs a 'name'")
        if not isinstance(raw["name"], str):
            raise InputError(f"{at(k, 'name')}: an effect's 'name' must be a string, got {raw['name']!r}")
        values = {key: v for key, v in raw.items() if key != "name"}
        name = raw["name"]
        values = _resolve_paths(name, values, path, at(k, None), line, k)
        if any(e.name == name for e in effects):
            raise InputError(f"{at(k, 'name')}: effect '{name}' appears twice")
        try:
            effect = make_effect(name, vehicle, values, where=f"effect '{name}'")
        except InputError as e:
            bad = _bad_key(str(e), values)
            raise InputError(f"{at(k, bad or 'name')}: {e}") from None
        effect.where = f"{at(k, 'name')}: effect '{name}'"  # later errors (a simulator's world count) name it too
        effects.append(effect)
    return HydroModel(vehicle, effects, path.resolve(), doc.get("description", ""))


def _resolve_paths(name: str, values: dict, model_path: Path, where: str, line, k: int) -> dict:
    """File parameters (e.g. SDM weights) are found relative to the model file, the cwd or the package."""
    cls = EFFECTS.get(name)
    if cls is None:
        return values
    out = dict(values)
    for p in cls.params:
        if p.kind == "path" and isinstance(out.get(p.name), str):
            try:
                out[p.name] = str(resolve_asset(out[p.name], relative_to=model_path.resolve().parent))
            except InputError as e:
                n = line(k, p.name)
                raise InputError(f"{model_path}, line {n}: effect '{name}': parameter '{p.name}': {e}") from None
    return out


def _bad_key(message: str, values: dict) -> str | None:
    m = re.search(r"parameter '([^']+)'", message)
    if m and m.group(1) in values:
        return m.group(1)
    return None


def model_from_effects(effects: list[tuple[str, dict]] | list[str], vehicle: str | Path | Vehicle = REFERENCE_VEHICLE
                       ) -> HydroModel:
    """Build a model in code: ``model_from_effects(["buoyancy", ("linear_drag", {"d": [...]})])``."""
    if not isinstance(vehicle, Vehicle):
        vehicle = load_vehicle(resolve_asset(vehicle))
    out = []
    for item in effects:
        name, values = (item, {}) if isinstance(item, str) else item
        out.append(make_effect(name, vehicle, values))
    return HydroModel(vehicle, out)
