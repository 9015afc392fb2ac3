"""The data shipped inside the package: the reference vehicle, its model files, a second vehicle
(the BlueROV2 Heavy) and its published model, the reference
wrench tables and SDM, the example logs of the diagnosis tutorial and the viewer's scenes.

Each file has one constant (an absolute :class:`~pathlib.Path`, found with
:mod:`importlib.resources`, so the same names work from a repository checkout, an editable
install and an installed wheel). Users name these files ``assets/<folder>/<file>`` (e.g.
``assets/models/box.toml``) in model files and on the command line; :func:`resolve_asset` finds
such a name relative to a model file, then in the working directory, then in the package.

Authoring scripts live in ``scripts/`` (``build_assets.py``, ``build_scenes.py``,
``make_example_logs.py``); formats are described in ``docs/spec/``.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path, PurePosixPath

from ..errors import InputError

__all__ = [
    "ASSETS_DIR", "REFERENCE_VEHICLE", "BLUEROV2_HEAVY", "REEF_SCENE", "TANK_SCENE",
    "BOX_MODEL", "BLUEROV2_HEAVY_MODEL", "LINEAR_SYSID_MODEL", "SDM_MODEL", "HULL_DRAG_MODEL", "PLANT_MODEL", "REFERENCE_SDM",
    "LINEAR_TABLE", "ANGULAR_TABLE", "COUPLED_TABLE",
    "EXAMPLE_LOGS", "EXAMPLE_NOMINAL_MODEL", "EXAMPLE_TRUTH_MODEL",
    "ASSET_PREFIX", "packaged", "asset_name", "locate", "resolve_asset",
]

#: the folder of this package's data (a real directory: pip installs wheels unpacked)
ASSETS_DIR = Path(os.fspath(files(__name__)))
#: how users name a packaged file: ``assets/models/box.toml`` is ``ASSETS_DIR / "models/box.toml"``
ASSET_PREFIX = "assets"

# the reference vehicle (docs/spec/vehicle.md) and the viewer's scenes
REFERENCE_VEHICLE = ASSETS_DIR / "usd" / "reference_auv.usda"
BLUEROV2_HEAVY = ASSETS_DIR / "usd" / "bluerov2_heavy.usda"  # a second vehicle: 8 thrusters, published figures
REEF_SCENE = ASSETS_DIR / "usd" / "reef.usda"
TANK_SCENE = ASSETS_DIR / "usd" / "tank.usda"

# model files (docs/spec/effects.md)
BOX_MODEL = ASSETS_DIR / "models" / "box.toml"  # buoyancy + MuJoCo's inertia box
LINEAR_SYSID_MODEL = ASSETS_DIR / "models" / "linear_sysid.toml"  # linear drag fitted by coast-down trials
SDM_MODEL = ASSETS_DIR / "models" / "sdm.toml"  # buoyancy + the reference SDM
HULL_DRAG_MODEL = ASSETS_DIR / "models" / "hull_drag.toml"  # the reference hydrodynamics (CFD stand-in)
PLANT_MODEL = ASSETS_DIR / "models" / "plant.toml"  # the deployment plant: evaluation only (docs/study.md)
BLUEROV2_HEAVY_MODEL = ASSETS_DIR / "models" / "bluerov2_heavy.toml"  # its published added mass and damping

# reference data (docs/spec/data-formats.md): wrench tables of hull_drag and the SDM trained on them
REFERENCE_SDM = ASSETS_DIR / "data" / "reference_sdm.pt"
LINEAR_TABLE = ASSETS_DIR / "data" / "linear.parquet"
ANGULAR_TABLE = ASSETS_DIR / "data" / "angular.parquet"
COUPLED_TABLE = ASSETS_DIR / "data" / "coupled.parquet"

# the diagnosis tutorial (docs/diagnosis.md): two trajectory logs, the starting model, the truth
EXAMPLE_LOGS = (ASSETS_DIR / "examples" / "logs" / "steps.csv", ASSETS_DIR / "examples" / "logs" / "multisine.csv")
EXAMPLE_NOMINAL_MODEL = ASSETS_DIR / "examples" / "nominal.toml"
EXAMPLE_TRUTH_MODEL = ASSETS_DIR / "examples" / "truth.toml"


def packaged(name: str | os.PathLike) -> Path | None:
    """The packaged file that a user's name ``assets/...`` denotes, or None (not such a name, or no
    such file)."""
    parts = PurePosixPath(Path(name).as_posix()).parts
    if len(parts) < 2 or parts[0] != ASSET_PREFIX:
        return None
    p = ASSETS_DIR.joinpath(*parts[1:])
    return p if p.is_file() else None


def asset_name(path: str | os.PathLike) -> str | None:
    """The user's name (``assets/...``) of a packaged file, or None for a file outside the package."""
    try:
        rel = Path(path).resolve().relative_to(ASSETS_DIR.resolve())
    except ValueError:
        return None
    return f"{ASSET_PREFIX}/{rel.as_posix()}"


def locate(path: str | os.PathLike) -> Path:
    """An input file the user named: the path itself where it exists, else the packaged file of that
    name (``assets/...``), else the path unchanged (so that the reader's own error names it)."""
    p = Path(path)
    if p.is_file():
        return p
    return packaged(p) or p


def resolve_asset(name: str | os.PathLike, relative_to: Path | None = None) -> Path:
    """Find a file named in a model file or on the command line: relative to ``relative_to`` (the
    model file's folder), then the working directory, then the package (names ``assets/...``)."""
    p = Path(name)
    if p.is_absolute():
        candidates = [p]
    else:
        candidates = ([Path(relative_to) / p] if relative_to is not None else []) + [Path.cwd() / p]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    found = None if p.is_absolute() else packaged(p)
    if found is not None:
        return found.resolve()
    where = [str(c) for c in candidates] + ([f"the package ({ASSETS_DIR})"] if not p.is_absolute() else [])
    raise InputError(f"file '{name}' not found (looked in: {', '.join(where)})")
