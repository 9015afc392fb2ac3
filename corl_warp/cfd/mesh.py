"""One mesh per hull and refinement level, built once and reused by every case.

The background is a cube of ``background`` cells per side around the hull, centred on the COM,
whose six faces form one patch, ``farfield``: a velocity in any direction is then a boundary
condition, not a new mesh. snappyHexMesh refines the cells cut by the hull to ``level`` (each
level halves the cell size: at level L the cells on the hull are ``cell / 2**L``, ``cell``
being the background cell) and those in a box around the hull to ``box_level``, with
``nCellsBetweenLevels`` cells between two levels, and snaps to the hull and its feature edges
(``includedAngle`` 150 degrees). No prism layers: the turbulence model uses wall functions.
A cellZone ``all`` covering every cell is added (topoSet) for the rotating-frame (MRF) cases.

Meshes are cached in a folder keyed by the SHA-256 of the hull STL, the mesh settings and the
OpenFOAM version; a mesh is built in a temporary folder and renamed into place when complete.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import tarfile
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_write_text
from .foam import FoamRunError, OpenFOAM, run_tool
from .hull import PATCH, Hull, write_hull_stl

__all__ = ["MeshSpec", "Mesh", "build_mesh", "default_mesh_cache", "load_mesh", "unpack_mesh", "FARFIELD", "ZONE"]

FARFIELD = "farfield"
ZONE = "all"  # cellZone covering the whole domain (the MRF zone)
_MESH_JSON = "mesh.json"


@dataclass(frozen=True)
class MeshSpec:
    """Mesh settings. Lengths are in multiples of the hull length ``L`` (largest extent) unless noted."""

    level: int = 3  # refinement level of the cells cut by the hull
    box_level: int | None = None  # level inside the box around the hull; default level - 1
    background: int = 24  # background cells per side of the domain cube
    domain: float = 4.0  # half-width of the domain cube / L
    box_pad: float = 0.4  # padding of the refinement box around the hull's bounds / L
    cells_between_levels: int = 2
    included_angle: float = 150.0  # [deg] feature edges: faces meeting at less than this angle
    max_local_cells: int = 2_000_000

    def resolved_box_level(self) -> int:
        return self.box_level if self.box_level is not None else max(0, self.level - 1)

    def validate(self) -> None:
        if not 0 <= self.level <= 8:
            raise InputError(f"mesh level must be in 0..8, got {self.level}")
        if not 0 <= self.resolved_box_level() <= self.level:
            raise InputError(f"mesh box level must be in 0..level ({self.level}), got {self.box_level}")
        if self.background < 4:
            raise InputError(f"mesh background must be >= 4 cells per side, got {self.background}")
        if self.domain <= 1.0 or self.box_pad < 0:
            raise InputError(f"mesh domain must be > 1 hull length and box_pad >= 0, got {self.domain}, {self.box_pad}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["box_level"] = self.resolved_box_level()
        return d


@dataclass(frozen=True)
class Mesh:
    """A built mesh: ``path`` holds ``constant/polyMesh`` (``polymesh``)."""

    path: Path
    key: str
    spec: MeshSpec
    cells: int
    hull_faces: int
    hull_area: float  # [m^2] wetted area of the hull as the STL gives it
    hull_length: float  # [m]
    openfoam: str
    info: dict = field(default_factory=dict)  # checkMesh summary, build time

    @property
    def polymesh(self) -> Path:
        return self.path / "constant" / "polyMesh"

    def summary(self) -> dict:
        return {"key": self.key, "cells": self.cells, "hull_faces": self.hull_faces, "hull_area_m2": self.hull_area,
                "hull_length_m": self.hull_length, "openfoam": self.openfoam, "spec": self.spec.as_dict(), **self.info}

    def archive(self) -> bytes:
        """The mesh (polyMesh and mesh.json) as tar.gz bytes, to ship to workers on other machines."""
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            tar.add(self.polymesh, arcname="constant/polyMesh")
            tar.add(self.path / _MESH_JSON, arcname=_MESH_JSON)
        return buf.getvalue()


def default_mesh_cache() -> Path:
    """``$XDG_CACHE_HOME/corl_warp/cfd-meshes`` (``~/.cache/...`` by default)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "corl_warp" / "cfd-meshes"


def _key(hull: Hull, spec: MeshSpec, foam: OpenFOAM) -> str:
    desc = json.dumps({"hull": hull.digest(), "spec": spec.as_dict(), "openfoam": foam.version}, sort_keys=True)
    return hashlib.sha256(desc.encode()).hexdigest()[:16]


def load_mesh(path: Path) -> Mesh | None:
    """The complete mesh in ``path`` (as :func:`build_mesh` leaves it), or None."""
    try:
        d = json.loads((path / _MESH_JSON).read_text())
    except (OSError, ValueError):
        return None
    if not (path / "constant" / "polyMesh" / "faces").exists() and not (path / "constant" / "polyMesh" / "faces.gz").exists():
        return None
    spec = MeshSpec(**d["spec"])
    return Mesh(path=path, key=d["key"], spec=spec, cells=d["cells"], hull_faces=d["hull_faces"],
                hull_area=d["hull_area_m2"], hull_length=d["hull_length_m"], openfoam=d["openfoam"],
                info={k: d[k] for k in ("check_mesh_ok", "max_non_orthogonality", "max_skewness", "build_wall_s")
                      if k in d})


def build_mesh(hull: Hull, spec: MeshSpec, foam: OpenFOAM, cache: str | Path | None = None,
               timeout: float | None = 3600.0) -> Mesh:
    """The mesh of ``hull`` at ``spec``: from the cache if built before, else built now (blockMesh,
    surfaceFeatureExtract, snappyHexMesh, topoSet, checkMesh). FoamRunError names the failing tool."""
    spec.validate()
    cache = Path(cache) if cache is not None else default_mesh_cache()
    key = _key(hull, spec, foam)
    final = cache / key
    mesh = load_mesh(final)
    if mesh is not None:
        return mesh
    def fill(work: Path) -> None:
        info = _build(work, hull, spec, foam, timeout)
        atomic_write_text(work / _MESH_JSON, json.dumps({"key": key, **info}, indent=1) + "\n")
        for p in work.glob("constant/polyMesh/sets"):
            shutil.rmtree(p)

    return _publish(cache, key, fill, "built but unreadable (mesh.json or polyMesh missing)")


def _publish(cache: Path, key: str, fill, unreadable: str) -> Mesh:
    """Fill a fresh folder in ``cache`` with ``fill(work)`` and move it to ``cache/key`` in one step (a
    mesh another process put there meanwhile is kept); the mesh there, or FoamRunError."""
    cache.mkdir(parents=True, exist_ok=True)
    final = cache / key
    work = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=cache))
    try:
        fill(work)
        try:
            os.replace(work, final)
        except OSError:  # made meanwhile by another process
            pass
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    mesh = load_mesh(final)
    if mesh is None:
        raise FoamRunError(f"mesh {final}: {unreadable}")
    return mesh


def unpack_mesh(archive: bytes, key: str, cache: str | Path) -> Mesh:
    """The mesh ``key`` in ``cache``, unpacked from :meth:`Mesh.archive` bytes if not there yet."""
    cache = Path(cache)
    final = cache / key
    mesh = load_mesh(final)
    if mesh is not None:
        return mesh

    def fill(work: Path) -> None:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
            tar.extractall(work, filter="data")

    return _publish(cache, key, fill, f"unpacked from the mesh archive of {key} but unreadable")


def _build(work: Path, hull: Hull, spec: MeshSpec, foam: OpenFOAM, timeout: float | None) -> dict:
    from foamlib import FoamFile

    from .case import write_numerics

    L = hull.length
    half = spec.domain * L
    cell = 2 * half / spec.background
    lo, hi = hull.bounds
    pad = spec.box_pad * L
    (work / "constant" / "triSurface").mkdir(parents=True)
    (work / "system").mkdir()
    write_hull_stl(hull, work / "constant" / "triSurface" / f"{PATCH}.stl")

    c = [[-half, -half, -half], [half, -half, -half], [half, half, -half], [-half, half, -half],
         [-half, -half, half], [half, -half, half], [half, half, half], [-half, half, half]]
    with FoamFile(work / "system" / "blockMeshDict") as f:
        f["convertToMeters"] = 1
        f["vertices"] = c
        f["blocks"] = ["hex", list(range(8)), [spec.background] * 3, "simpleGrading", [1, 1, 1]]
        f["edges"] = []
        f["boundary"] = [(FARFIELD, {"type": "patch", "faces": [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                                                                   [2, 3, 7, 6], [0, 4, 7, 3], [1, 2, 6, 5]]})]
        f["mergePatchPairs"] = []
    with FoamFile(work / "system" / "controlDict") as f:
        for key, value in {"application": "snappyHexMesh", "startFrom": "startTime", "startTime": 0,
                           "stopAt": "endTime", "endTime": 1, "deltaT": 1, "writeControl": "timeStep",
                           "writeInterval": 1, "writeFormat": "binary", "writePrecision": 10,
                           "writeCompression": False, "timeFormat": "general", "runTimeModifiable": False}.items():
            f[key] = value
    write_numerics(work, rotating=False)
    with FoamFile(work / "system" / "surfaceFeatureExtractDict") as f:
        f[f"{PATCH}.stl"] = {"extractionMethod": "extractFromSurface",
                             "extractFromSurfaceCoeffs": {"includedAngle": spec.included_angle},
                             "subsetFeatures": {"nonManifoldEdges": False, "openEdges": True}, "writeObj": False}
    # A point in the fluid: inside the domain, outside the refinement box, off every cell face.
    inside = (0.5 * half + 0.37 * cell) * np.array([1.0, 0.93, 0.87])
    with FoamFile(work / "system" / "snappyHexMeshDict") as f:
        f["castellatedMesh"] = True
        f["snap"] = True
        f["addLayers"] = False
        f["geometry"] = {f"{PATCH}.stl": {"type": "triSurfaceMesh", "name": PATCH},
                         "nearBox": {"type": "searchableBox", "min": (lo - pad).tolist(), "max": (hi + pad).tolist()}}
        f["castellatedMeshControls"] = {
            "maxLocalCells": spec.max_local_cells, "maxGlobalCells": 20 * spec.max_local_cells,
            "minRefinementCells": 0, "maxLoadUnbalance": 0.1, "nCellsBetweenLevels": spec.cells_between_levels,
            "features": [{"file": f'"{PATCH}.eMesh"', "level": spec.level}],
            "refinementSurfaces": {PATCH: {"level": [spec.level, spec.level], "patchInfo": {"type": "wall"}}},
            "resolveFeatureAngle": 30,
            "refinementRegions": {"nearBox": {"mode": "inside", "levels": [[1e15, spec.resolved_box_level()]]}},
            "locationInMesh": inside.tolist(), "allowFreeStandingZoneFaces": True}
        f["snapControls"] = {"nSmoothPatch": 3, "tolerance": 2.0, "nSolveIter": 30, "nRelaxIter": 5,
                             "nFeatureSnapIter": 10, "implicitFeatureSnap": False, "explicitFeatureSnap": True,
                             "multiRegionFeatureSnap": False}
        f["addLayersControls"] = {"relativeSizes": True, "layers": {}, "expansionRatio": 1.0,
                                  "finalLayerThickness": 0.3, "minThickness": 0.1, "nGrow": 0, "featureAngle": 60,
                                  "slipFeatureAngle": 30, "nRelaxIter": 3, "nSmoothSurfaceNormals": 1,
                                  "nSmoothNormals": 3, "nSmoothThickness": 10, "maxFaceThicknessRatio": 0.5,
                                  "maxThicknessToMedialRatio": 0.3, "minMedialAxisAngle": 90,
                                  "nBufferCellsNoExtrude": 0, "nLayerIter": 50}
        f["meshQualityControls"] = {"maxNonOrtho": 65, "maxBoundarySkewness": 20, "maxInternalSkewness": 4,
                                    "maxConcave": 80, "minVol": 1e-13, "minTetQuality": 1e-15, "minArea": -1,
                                    "minTwist": 0.02, "minDeterminant": 0.001, "minFaceWeight": 0.05,
                                    "minVolRatio": 0.01, "minTriangleTwist": -1, "nSmoothScale": 4,
                                    "errorReduction": 0.75, "relaxed": {"maxNonOrtho": 75}}
        f["mergeTolerance"] = 1e-6
    with FoamFile(work / "system" / "topoSetDict") as f:
        big = 10.0 * half
        f["actions"] = [{"name": ZONE, "type": "cellZoneSet", "action": "new", "source": "boxToCell",
                         "box": ([-big] * 3, [big] * 3)}]
    wall = 0.0
    for args in (["blockMesh"], ["surfaceFeatureExtract"], ["snappyHexMesh", "-overwrite"], ["topoSet"],
                 ["checkMesh"]):
        wall += run_tool(foam, args, work, work / f"log.{args[0]}", timeout=timeout, what=f"mesh {work.name}")
    return {**_check_mesh(work / "log.checkMesh", work), "spec": spec.as_dict(), "hull_area_m2": float(hull.mesh().area),
            "hull_length_m": L, "openfoam": foam.version, "build_wall_s": round(wall, 2)}


def _check_mesh(log: Path, work: Path) -> dict:
    text = log.read_text(errors="replace")
    cells = re.search(r"^\s*cells:\s*(\d+)", text, re.M)
    if cells is None:
        raise FoamRunError(f"mesh {work}: checkMesh reported no cell count", text[-3000:])
    faces = re.search(rf"^\s*{PATCH}\s+(\d+)\s+\d+", text, re.M)
    if faces is None or int(faces.group(1)) == 0:
        raise FoamRunError(f"mesh {work}: no '{PATCH}' patch faces (snappyHexMesh did not find the hull: is it inside "
                           f"the domain and larger than a background cell?)", text[-3000:])
    non_ortho = re.search(r"Max:\s*([\d.eE+-]+)\s*average:", text)
    skew = re.search(r"Max skewness = ([\d.eE+-]+)", text)
    return {"cells": int(cells.group(1)), "hull_faces": int(faces.group(1)),
            "check_mesh_ok": "Mesh OK." in text,
            "max_non_orthogonality": float(non_ortho.group(1)) if non_ortho else None,
            "max_skewness": float(skew.group(1)) if skew else None}
