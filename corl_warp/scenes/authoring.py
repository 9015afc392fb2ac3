"""Author vehicle USD files with usd-core and trimesh.

The attribute vocabulary written here is the one :mod:`corl_warp.vehicle` reads:

On the rigid-body prim (``UsdPhysics.RigidBodyAPI`` + ``MassAPI``):
  ``physics:mass`` [kg], ``physics:diagonalInertia`` [kg m^2, about the COM, principal axes],
  ``physics:centerOfMass`` [m, body frame], ``physics:principalAxes`` (quat),
  ``corl:volume`` [m^3] displaced volume, ``corl:cob`` [m, body frame] centre of buoyancy,
  ``corl:water_density`` [kg/m^3], ``corl:water_viscosity`` [Pa s], ``corl:gravity`` [m/s^2]:
  the water and gravity the vehicle's figures refer to.
Child ``hull`` (``UsdGeom.Mesh``): the hull envelope, body frame, metres; also the collider.
Children of ``thrusters`` (``UsdGeom.Xform``), one per thruster, carrying
  ``corl:thruster:index`` (int, command slot), ``corl:thruster:position`` [m, body frame],
  ``corl:thruster:direction`` (unit, body frame; positive command pushes along it),
  ``corl:thruster:dead_band`` [-], ``corl:thruster:max_forward`` [N], ``corl:thruster:max_reverse`` [N, magnitude],
  ``corl:thruster:exponent`` [-]: thrust = max * s**exponent, s = (|a| - dead_band) / (1 - dead_band).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["ThrusterDef", "VehicleDef", "superellipsoid_hull", "write_vehicle_usd"]


@dataclass
class ThrusterDef:
    name: str
    position: tuple[float, float, float]  # [m] body frame
    direction: tuple[float, float, float]  # unit, body frame
    dead_band: float = 0.08  # [-] normalised command
    max_forward: float = 51.5  # [N] at command +1
    max_reverse: float = 40.2  # [N] magnitude at command -1
    exponent: float = 2.0  # [-]


@dataclass
class VehicleDef:
    name: str
    mass: float  # [kg]
    inertia: tuple[float, float, float]  # [kg m^2] principal, about the COM
    volume: float  # [m^3]
    cob: tuple[float, float, float]  # [m] body frame
    hull_extents: tuple[float, float, float]  # [m] length, width, height of the envelope
    thrusters: list[ThrusterDef] = field(default_factory=list)
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m] body frame
    water_density: float = 997.0  # [kg/m^3]
    water_viscosity: float = 0.001306  # [Pa s]
    gravity: float = 9.81  # [m/s^2]
    hull_exponent: float = 6.0  # superellipsoid exponent of the hull envelope (2 = ellipsoid, large = box)
    hull_subdivisions: int = 3


def superellipsoid_hull(extents, exponent: float = 6.0, subdivisions: int = 3):
    """Watertight superellipsoid |x/a|^n + |y/b|^n + |z/c|^n = 1 filling ``extents`` [m].

    Returns (vertices (V, 3) float64, faces (F, 3) int64), outward winding.
    """
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    d = np.asarray(sphere.vertices, dtype=np.float64)
    half = np.asarray(extents, dtype=np.float64) / 2.0
    r = np.sum(np.abs(d / half) ** exponent, axis=1) ** (-1.0 / exponent)
    verts = d * r[:, None]
    mesh = trimesh.Trimesh(verts, np.asarray(sphere.faces), process=False)
    mesh.fix_normals()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)


def write_vehicle_usd(vd: VehicleDef, path: str | Path) -> Path:
    """Write the vehicle as a USD stage (``.usda``) at ``path``, atomically."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt

    from ..io.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
        root = UsdGeom.Xform.Define(stage, f"/{vd.name}")
        stage.SetDefaultPrim(root.GetPrim())
        bp = root.GetPrim()
        UsdPhysics.RigidBodyAPI.Apply(bp)
        m = UsdPhysics.MassAPI.Apply(bp)
        m.CreateMassAttr(float(vd.mass))
        m.CreateDiagonalInertiaAttr(Gf.Vec3f(*map(float, vd.inertia)))
        m.CreateCenterOfMassAttr(Gf.Vec3f(*map(float, vd.com)))
        m.CreatePrincipalAxesAttr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))
        f = Sdf.ValueTypeNames
        bp.CreateAttribute("corl:volume", f.Float).Set(float(vd.volume))
        bp.CreateAttribute("corl:cob", f.Float3).Set(Gf.Vec3f(*map(float, vd.cob)))
        bp.CreateAttribute("corl:water_density", f.Float).Set(float(vd.water_density))
        bp.CreateAttribute("corl:water_viscosity", f.Float).Set(float(vd.water_viscosity))
        bp.CreateAttribute("corl:gravity", f.Float).Set(float(vd.gravity))

        verts, faces = superellipsoid_hull(vd.hull_extents, vd.hull_exponent, vd.hull_subdivisions)
        mesh = UsdGeom.Mesh.Define(stage, f"/{vd.name}/hull")
        mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, v)) for v in verts]))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in faces.ravel()]))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.95, 0.75, 0.15)]))
        UsdPhysics.CollisionAPI.Apply(mesh.GetPrim())
        UsdPhysics.MeshCollisionAPI.Apply(mesh.GetPrim()).CreateApproximationAttr("convexHull")

        UsdGeom.Xform.Define(stage, f"/{vd.name}/thrusters")
        for i, t in enumerate(vd.thrusters):
            tx = UsdGeom.Xform.Define(stage, f"/{vd.name}/thrusters/{t.name}")
            tx.AddTranslateOp().Set(Gf.Vec3d(*map(float, t.position)))
            tp = tx.GetPrim()
            tp.CreateAttribute("corl:thruster:index", f.Int).Set(i)
            tp.CreateAttribute("corl:thruster:position", f.Float3).Set(Gf.Vec3f(*map(float, t.position)))
            tp.CreateAttribute("corl:thruster:direction", f.Float3).Set(Gf.Vec3f(*map(float, t.direction)))
            tp.CreateAttribute("corl:thruster:dead_band", f.Float).Set(float(t.dead_band))
            tp.CreateAttribute("corl:thruster:max_forward", f.Float).Set(float(t.max_forward))
            tp.CreateAttribute("corl:thruster:max_reverse", f.Float).Set(float(t.max_reverse))
            tp.CreateAttribute("corl:thruster:exponent", f.Float).Set(float(t.exponent))
        stage.GetRootLayer().Save()
    return path
