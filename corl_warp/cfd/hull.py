"""The vehicle's hull as a CFD surface: a watertight STL in the body frame with the COM at the origin.

The hull is the vehicle USD's ``UsdGeom.Mesh`` (the one :func:`corl_warp.vehicle.load_vehicle`
reads), in the body frame (x forward, y left, z up; docs/spec/vehicle.md). The STL is that
mesh shifted by ``-com``, so the forces function object's centre of rotation ``(0 0 0)`` is the
COM and its moments are the wrench table's moments about the COM. Faces are oriented outward;
a hull that is not closed (a hole, a non-manifold edge) is refused, because snappyHexMesh
would then mesh the inside of the vehicle as well.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path

__all__ = ["Hull", "hull_from_vehicle", "write_hull_stl", "PATCH"]

PATCH = "hull"  # the STL solid's name, hence the wall patch's name in the mesh


@dataclass(frozen=True)
class Hull:
    """The hull surface relative to the COM, body axes [m]."""

    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) outward-oriented
    source: str  # the vehicle file (for messages and provenance)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner [m]."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def length(self) -> float:
        """Largest extent [m]."""
        return float(np.ptp(self.vertices, axis=0).max())

    def mesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def stl_text(self) -> str:
        """ASCII STL, solid named :data:`PATCH`."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        out = [f"solid {PATCH}"]
        for k in range(len(self.faces)):
            out.append(f"  facet normal {n[k, 0]:.9e} {n[k, 1]:.9e} {n[k, 2]:.9e}\n    outer loop")
            out.extend(f"      vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}" for p in v[k])
            out.append("    endloop\n  endfacet")
        out.append(f"endsolid {PATCH}\n")
        return "\n".join(out)

    def digest(self) -> str:
        """SHA-256 of the STL text (the mesh cache's key)."""
        return hashlib.sha256(self.stl_text().encode()).hexdigest()


def hull_from_vehicle(vehicle) -> Hull:
    """The :class:`Hull` of a loaded :class:`~corl_warp.vehicle.Vehicle`; InputError naming the file if unusable."""
    import trimesh

    where = f"{vehicle.path}: hull mesh of {vehicle.prim}"
    v = np.asarray(vehicle.hull_vertices, dtype=np.float64)
    f = np.asarray(vehicle.hull_faces, dtype=np.int64)
    if len(f) < 4 or not np.all(np.isfinite(v)):
        raise InputError(f"{where}: needs at least 4 triangles and finite points (got {len(f)} triangles)")
    m = trimesh.Trimesh(v, f, process=True)  # merges duplicate points so shared edges are found
    m.remove_unreferenced_vertices()
    if not m.is_watertight:
        edges = trimesh.grouping.group_rows(m.edges_sorted, require_count=1)
        raise InputError(f"{where} is not watertight: {len(edges)} open edge(s), e.g. between points "
                         f"{m.vertices[m.edges_sorted[edges[0]][0]].round(4).tolist()} and "
                         f"{m.vertices[m.edges_sorted[edges[0]][1]].round(4).tolist()} (a CFD hull must be a closed "
                         f"surface: fill the holes in the USD mesh)" if len(edges) else
                         f"{where} is not watertight (non-manifold edges shared by more than two triangles)")
    if not m.is_winding_consistent:
        trimesh.repair.fix_winding(m)
    if m.volume < 0:
        m.invert()
    if m.volume <= 0:
        raise InputError(f"{where}: the closed surface has no volume")
    return Hull(vertices=np.asarray(m.vertices) - np.asarray(vehicle.com, dtype=np.float64),
                faces=np.asarray(m.faces, dtype=np.int64), source=str(vehicle.path))


def write_hull_stl(hull: Hull, path: str | Path) -> Path:
    """Write the hull's ASCII STL atomically; the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(hull.stl_text())
    return path
