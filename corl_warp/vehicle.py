"""The vehicle: mass properties, hydrostatics and thrusters, read from a USD file.

Nothing about a vehicle is hard-coded in the library: every figure comes from the USD
(attribute vocabulary in :mod:`corl_warp.scenes.authoring`). Frames and units follow
docs/spec/vehicle.md: SI, body frame x forward / y left / z up.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .assets import locate
from .errors import InputError
from .rotations import quat_to_matrix

__all__ = ["Vehicle", "load_vehicle", "open_stage"]


@dataclass(frozen=True, repr=False)
class Vehicle:
    """A rigid vehicle as described by its USD file.

    All vectors are in the body frame; positions relative to the body origin.
    """

    path: Path
    prim: str  # USD path of the rigid body
    mass: float  # [kg]
    inertia: np.ndarray  # (3, 3) [kg m^2] about the COM, body axes
    com: np.ndarray  # (3,) [m]
    volume: float  # [m^3] displaced
    cob: np.ndarray  # (3,) [m] centre of buoyancy
    water_density: float  # [kg/m^3]
    water_viscosity: float  # [Pa s]
    gravity: float  # [m/s^2]
    thruster_names: tuple[str, ...]
    thruster_pos: np.ndarray  # (T, 3) [m] thrust point
    thruster_dir: np.ndarray  # (T, 3) unit
    thruster_dead_band: np.ndarray  # (T,) [-]
    thruster_max_fwd: np.ndarray  # (T,) [N]
    thruster_max_rev: np.ndarray  # (T,) [N] magnitude
    thruster_exponent: np.ndarray  # (T,) [-]
    hull_vertices: np.ndarray  # (V, 3) [m]
    hull_faces: np.ndarray  # (F, 3) int

    def __repr__(self) -> str:
        return f"Vehicle('{self.path.name}', mass={self.mass} kg, volume={self.volume} m^3, thrusters={self.num_thrusters})"

    @property
    def num_thrusters(self) -> int:
        return len(self.thruster_names)

    @property
    def cob_from_com(self) -> np.ndarray:
        """(3,) [m] COB relative to the COM, body frame."""
        return self.cob - self.com

    def allocation_matrix(self) -> np.ndarray:
        """(6, T) map from thrust magnitudes [N] to the body wrench about the COM."""
        r = self.thruster_pos - self.com
        return np.vstack([self.thruster_dir.T, np.cross(r, self.thruster_dir).T])


#: physical bounds of the vehicle's figures (well inside the float32 range the kernels compute in)
MASS_LIMIT = 1e9  # [kg]
INERTIA_LIMIT = 1e12  # [kg m^2]
VOLUME_LIMIT = 1e6  # [m^3]
LENGTH_LIMIT = 1e4  # [m] |position| of the COM, COB, thrusters and hull vertices
DENSITY_LIMIT = 1e5  # [kg/m^3]
VISCOSITY_LIMIT = 1e3  # [Pa s]
GRAVITY_LIMIT = 1e3  # [m/s^2]
THRUST_LIMIT = 1e9  # [N]
EXPONENT_LIMIT = 10.0  # [-] of the thrust curve


def _attr(prim, name: str, where: str, required: bool = True):
    a = prim.GetAttribute(name)
    if not a or not a.HasAuthoredValue():
        if required:
            raise InputError(f"{where}: prim {prim.GetPath()} has no attribute '{name}'")
        return None
    return a.Get()


def _f(x, where: str = "", name: str = "") -> float:
    """USD floats are float32: recover the decimal figure that was written (7 significant digits)."""
    try:
        return float(f"{float(x):.7g}")
    except (TypeError, ValueError):
        raise InputError(f"{where}: attribute '{name}' must be a number, got {x!r}") from None


def _vec(value, n: int, where: str, name: str, limit: float = LENGTH_LIMIT) -> np.ndarray:
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{where}: attribute '{name}' must be {n} numbers, got {value!r}") from None
    v = np.asarray([_f(x, where, name) for x in items], dtype=np.float64).reshape(-1)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{where}: attribute '{name}' must be {n} finite numbers, got {list(v)}")
    if np.any(np.abs(v) > limit):
        raise InputError(f"{where}: attribute '{name}' must lie within +/-{limit:g}, got {list(v)}")
    return v


def _positive(value, where: str, name: str, limit: float = math.inf) -> float:
    x = _f(value, where, name)
    if not np.isfinite(x) or x <= 0.0 or x > limit:
        raise InputError(f"{where}: attribute '{name}' must be a positive number"
                         + (f" at most {limit:g}" if math.isfinite(limit) else "") + f", got {value}")
    return x


def _usd_reason(message: str, path: Path) -> str:
    """USD's reason for refusing a file, without its C++ locations: "parse error at line 28 (in
    </prim.attribute>)" or the first error's text."""
    reasons = re.findall(r" : '(.*?)'\s*(?=\n\s*Error in|\Z)", message, flags=re.S)
    if not reasons:
        return "unreadable"
    first = reasons[0].strip()
    m = re.search(r":(\d+):\d+: parse error.*?( in <[^>]*>)?$", first, flags=re.S)
    if m:
        return f"parse error at line {m.group(1)}{m.group(2) or ''}"
    for name in (str(path.resolve()), str(path)):
        for quoted in (f"<{name}>", f"@{name}@", name):
            first = first.replace(quoted, "the file")
    return re.sub(r"pxrInternal\w*::", "", first).strip()


def open_stage(path: Path):
    """The USD stage of ``path`` as the file is on disk; InputError (with USD's reason, and the line where
    it says one) for a file that is not USD, truncated or unreadable.

    USD keeps one layer per file open in a process: where another stage (the caller's, or Newton's
    importer's) holds this file's layer, ``Usd.Stage.Open`` would return its in-memory state, unsaved
    edits included, and miss changes made to the file since. That layer is reloaded from the file first
    (a no-op when neither happened); unsaved edits made in memory elsewhere are discarded."""
    from pxr import Sdf, Tf, Usd

    try:
        open_layer = Sdf.Layer.Find(str(path))
        if open_layer is not None:
            open_layer.Reload()
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        try:
            message = str(e)
        except UnicodeDecodeError:  # USD quotes the file's bytes, which need not be text
            message = " : 'holds bytes that are not UTF-8 text'"
        raise InputError(f"{path}: not a readable USD file ({_usd_reason(message, path)})") from None
    if stage is None:
        raise InputError(f"{path}: not a readable USD stage")
    return stage


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle USD. Errors name the file, the prim and the attribute; a file that
    is not USD (or truncated) is an InputError naming the file."""
    from pxr import Usd, UsdGeom, UsdPhysics

    path = locate(path)
    if not path.is_file():
        raise InputError(f"vehicle USD '{path}' " + ("is a folder" if path.is_dir() else "does not exist"))
    stage = open_stage(path)
    bodies = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)]
    if len(bodies) != 1:
        raise InputError(f"{path}: expected exactly one prim with PhysicsRigidBodyAPI, found {len(bodies)}")
    body = bodies[0]
    where = str(path)
    if not body.HasAPI(UsdPhysics.MassAPI):
        raise InputError(f"{where}: rigid body {body.GetPath()} has no PhysicsMassAPI (mass, inertia, centre of mass)")
    mass = _positive(_attr(body, "physics:mass", where), where, "physics:mass", MASS_LIMIT)
    diag = _vec(_attr(body, "physics:diagonalInertia", where), 3, where, "physics:diagonalInertia", INERTIA_LIMIT)
    if np.any(diag <= 0):
        raise InputError(f"{where}: 'physics:diagonalInertia' must be positive, got {list(diag)}")
    axes = _attr(body, "physics:principalAxes", where, required=False)
    R = np.eye(3)
    if axes is not None:
        try:
            q = np.array([axes.GetImaginary()[0], axes.GetImaginary()[1], axes.GetImaginary()[2], axes.GetReal()],
                         dtype=np.float64)
        except (AttributeError, TypeError, IndexError):
            raise InputError(f"{where}: attribute 'physics:principalAxes' must be a quaternion, got {axes!r}") from None
        if not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
            raise InputError(f"{where}: attribute 'physics:principalAxes' must be a unit quaternion, got {list(q)}")
        R = quat_to_matrix(q / np.linalg.norm(q))
    inertia = R @ np.diag(diag) @ R.T
    com = _vec(_attr(body, "physics:centerOfMass", where), 3, where, "physics:centerOfMass")
    volume = _positive(_attr(body, "corl:volume", where), where, "corl:volume", VOLUME_LIMIT)
    cob = _vec(_attr(body, "corl:cob", where), 3, where, "corl:cob")
    rho = _positive(_attr(body, "corl:water_density", where), where, "corl:water_density", DENSITY_LIMIT)
    mu = _positive(_attr(body, "corl:water_viscosity", where), where, "corl:water_viscosity", VISCOSITY_LIMIT)
    g = _positive(_attr(body, "corl:gravity", where), where, "corl:gravity", GRAVITY_LIMIT)

    thrusters = []
    for prim in Usd.PrimRange(body):
        if prim.HasAttribute("corl:thruster:position"):
            tw = f"{where}: thruster {prim.GetPath()}"
            idx = _attr(prim, "corl:thruster:index", tw)
            if isinstance(idx, bool) or not isinstance(idx, (int, np.integer)):
                raise InputError(f"{tw}: attribute 'corl:thruster:index' must be an int, got {idx!r}")
            pos = _vec(_attr(prim, "corl:thruster:position", tw), 3, tw, "corl:thruster:position")
            d = _vec(_attr(prim, "corl:thruster:direction", tw), 3, tw, "corl:thruster:direction")
            if abs(np.linalg.norm(d) - 1.0) > 1e-3:
                raise InputError(f"{tw}: 'corl:thruster:direction' must be a unit vector, |d| = {np.linalg.norm(d):.4f}")
            db = _f(_attr(prim, "corl:thruster:dead_band", tw), tw, "corl:thruster:dead_band")
            if not 0.0 <= db < 1.0:
                raise InputError(f"{tw}: 'corl:thruster:dead_band' must be in [0, 1), got {db}")
            thrusters.append((int(idx), prim.GetName(), pos, d / np.linalg.norm(d), db,
                              _positive(_attr(prim, "corl:thruster:max_forward", tw), tw, "corl:thruster:max_forward",
                                        THRUST_LIMIT),
                              _positive(_attr(prim, "corl:thruster:max_reverse", tw), tw, "corl:thruster:max_reverse",
                                        THRUST_LIMIT),
                              _positive(_attr(prim, "corl:thruster:exponent", tw), tw, "corl:thruster:exponent",
                                        EXPONENT_LIMIT)))
    if not thrusters:
        raise InputError(f"{where}: no thrusters under {body.GetPath()} (prims with 'corl:thruster:position')")
    thrusters.sort(key=lambda t: t[0])
    if [t[0] for t in thrusters] != list(range(len(thrusters))):
        raise InputError(f"{where}: thruster indices must be 0..{len(thrusters) - 1}, got {[t[0] for t in thrusters]}")

    meshes = [p for p in Usd.PrimRange(body) if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise InputError(f"{where}: rigid body {body.GetPath()} has no hull mesh (UsdGeom.Mesh child)")
    m = UsdGeom.Mesh(meshes[0])
    mw = f"{where}: hull mesh {meshes[0].GetPath()}"
    try:
        verts = np.asarray(m.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
        counts = np.asarray(m.GetFaceVertexCountsAttr().Get(), dtype=np.int64).reshape(-1)
        idx = np.asarray(m.GetFaceVertexIndicesAttr().Get(), dtype=np.int64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{mw}: needs 'points', 'faceVertexCounts' and 'faceVertexIndices'") from None
    if len(verts) < 4 or len(counts) < 4 or not np.all(np.isfinite(verts)) or np.any(np.abs(verts) > LENGTH_LIMIT):
        raise InputError(f"{mw}: needs at least 4 finite points within +/-{LENGTH_LIMIT:g} m and 4 faces")
    if np.any(counts != 3):
        raise InputError(f"{mw} must be triangulated")
    if idx.size != 3 * len(counts) or idx.min() < 0 or idx.max() >= len(verts):
        raise InputError(f"{mw}: 'faceVertexIndices' must hold 3 indices per face, each in 0..{len(verts) - 1}")

    return Vehicle(
        path=path.resolve(), prim=str(body.GetPath()), mass=mass, inertia=inertia, com=com, volume=volume, cob=cob,
        water_density=rho, water_viscosity=mu, gravity=g,
        thruster_names=tuple(t[1] for t in thrusters),
        thruster_pos=np.array([t[2] for t in thrusters]), thruster_dir=np.array([t[3] for t in thrusters]),
        thruster_dead_band=np.array([t[4] for t in thrusters]), thruster_max_fwd=np.array([t[5] for t in thrusters]),
        thruster_max_rev=np.array([t[6] for t in thrusters]), thruster_exponent=np.array([t[7] for t in thrusters]),
        hull_vertices=verts, hull_faces=idx.reshape(-1, 3),
    )
