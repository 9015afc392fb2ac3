"""Static scenes for the viewer and for missions: a coral reef (field trials) and a test tank.

Authoring (usd-core + trimesh) writes one ``UsdGeom.Mesh`` per object, in world
coordinates [m], z up, with a ``primvars:displayColor`` (constant, per face or per
vertex). Nothing has a rigid body: the geometry is static. Vocabulary:

On the default prim (``/Scene``, an Xform):
  ``corl:scene:kind`` (string: "reef" | "tank"), ``corl:scene:seed`` (int),
  ``corl:scene:pattern`` (string: "field" | "tank", the waypoint pattern the scene is
  sized for, see :mod:`corl_warp.missions`), ``corl:scene:pattern_origin`` [m, world]
  (start of the pattern), ``corl:scene:pattern_heading`` [rad] (yaw of its first leg),
  ``corl:scene:floor_z`` [m] (mean floor height).
On each mesh: ``corl:scene:role`` (string: seafloor, coral, rock, marker, tank),
  ``corl:scene:collide`` (bool: whether a loader asked for collisions makes it a collider;
  such meshes also carry ``PhysicsCollisionAPI``, approximation "none" = triangle mesh).

Loading: :func:`read_scene` gives numpy meshes (vertices, faces, per-vertex colours) for
drawing; :func:`load_scene` gives a ``newton.ModelBuilder`` with the same meshes as static
(body -1) shapes, visual only unless ``collision=True``, for ``Simulator(scene_builder=...)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..assets import REEF_SCENE, TANK_SCENE, locate, resolve_asset
from ..errors import InputError

__all__ = ["SceneMesh", "Scene", "reef_meshes", "tank_meshes", "write_scene_usd", "write_reef_usd",
           "write_tank_usd", "read_scene", "load_scene", "scene_path", "heightfield"]

SCENES = {"reef": REEF_SCENE, "tank": TANK_SCENE}

# Palettes (linear RGB in [0, 1])
CORAL_COLORS = ((1.00, 0.50, 0.31), (0.95, 0.42, 0.62), (0.62, 0.36, 0.78), (0.98, 0.84, 0.30),
                (0.30, 0.74, 0.66), (0.86, 0.26, 0.24), (0.98, 0.62, 0.20))
ROCK_COLORS = ((0.42, 0.40, 0.37), (0.50, 0.46, 0.40), (0.35, 0.36, 0.38))


@dataclass
class SceneMesh:
    """One static mesh: ``vertices`` (V, 3) [m, world], ``faces`` (F, 3) int32,
    ``colors`` (V, 3) per-vertex RGB in [0, 1]."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    role: str = "scene"
    collide: bool = True

    @property
    def color(self) -> tuple[float, float, float]:
        """Mean colour (for renderers with one colour per shape)."""
        return tuple(float(c) for c in self.colors.mean(axis=0))


@dataclass
class Scene:
    """A scene read from USD: meshes plus the waypoint pattern it was sized for."""

    path: Path | None
    kind: str
    meshes: list[SceneMesh] = field(default_factory=list)
    pattern: str = "field"
    pattern_origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m] world
    pattern_heading: float = 0.0  # [rad]
    floor_z: float = 0.0  # [m]

    def mesh(self, name: str) -> SceneMesh:
        for m in self.meshes:
            if m.name == name:
                return m
        raise KeyError(name)

    def role(self, role: str) -> list[SceneMesh]:
        return [m for m in self.meshes if m.role == role]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v = np.concatenate([m.vertices for m in self.meshes])
        return v.min(axis=0), v.max(axis=0)

    def to_builder(self, collision: bool = False):
        """A ``newton.ModelBuilder`` (z up, no gravity) with every mesh as a static shape."""
        import newton

        b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, 0.0))
        for m in self.meshes:
            collide = bool(collision and m.collide)
            cfg = newton.ModelBuilder.ShapeConfig(has_shape_collision=collide, has_particle_collision=collide,
                                                  collision_group=1 if collide else 0, is_visible=True)
            mesh = newton.Mesh(m.vertices.astype(np.float32), m.faces.reshape(-1).astype(np.int32),
                               compute_inertia=False, is_solid=False)
            b.add_shape_mesh(-1, mesh=mesh, cfg=cfg, color=m.color, label=f"scene/{m.name}")
        return b


# -- geometry ------------------------------------------------------------------------------

def _smooth_noise(rng: np.random.Generator, n: int, octaves=((5, 1.0), (11, 0.45), (23, 0.18))) -> np.ndarray:
    """(n, n) smooth noise in about [-1, 1]: sum of bicubically upsampled random grids."""
    from scipy.ndimage import zoom

    out = np.zeros((n, n))
    for cells, amp in octaves:
        g = rng.standard_normal((cells, cells))
        z = zoom(g, (n - 1) / (cells - 1) + 1e-9, order=3, mode="reflect")[:n, :n]
        out += amp * z
    return out / np.abs(out).max()


def heightfield(size: float = 20.0, resolution: float = 0.25, relief: float = 0.5, floor_z: float = -4.0,
                seed: int = 0):
    """A square seafloor grid centred on the origin: returns (x (n,), y (n,), z (n, n) [m]),
    ``z[i, j]`` at ``(x[j], y[i])``; smooth noise of amplitude ``relief``, deterministic by ``seed``."""
    n = int(round(size / resolution)) + 1
    rng = np.random.default_rng(seed)
    x = np.linspace(-size / 2, size / 2, n)
    z = floor_z + relief * _smooth_noise(rng, n)
    return x, x.copy(), z


def _grid_mesh(x, y, z):
    X, Y = np.meshgrid(x, y)
    verts = np.stack([X.ravel(), Y.ravel(), z.ravel()], axis=1)
    n, m = len(y), len(x)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(m - 1), indexing="ij")
    a = (i * m + j).ravel()
    b, c, d = a + 1, a + m, a + m + 1
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])  # counter-clockwise from +z
    return verts, faces


def _floor_height(x, y, z, px, py) -> float:
    from scipy.interpolate import RegularGridInterpolator

    return float(RegularGridInterpolator((y, x), z)((py, px)))


def _segment(p0, p1, r0, r1, sections=6):
    """Tapered cylinder from p0 to p1 (radii r0 -> r1), closed ends."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = np.linalg.norm(axis)
    d = axis / length
    a = np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(d, a)
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.cos(t)[:, None] * a + np.sin(t)[:, None] * b
    verts = np.concatenate([p0 + r0 * ring, p1 + r1 * ring, [p0, p1]])
    k = np.arange(sections)
    k1 = (k + 1) % sections
    side = np.concatenate([np.stack([k, k1, k1 + sections], 1), np.stack([k, k1 + sections, k + sections], 1)])
    c0, c1 = 2 * sections, 2 * sections + 1
    caps = np.concatenate([np.stack([np.full(sections, c0), k1, k], 1),
                           np.stack([np.full(sections, c1), k + sections, k1 + sections], 1)])
    return verts, np.concatenate([side, caps])


def _concat(parts):
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(np.asarray(f) + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def branching_coral(rng, base, height=0.8, depth=3, planar=False):
    """Staghorn (or, ``planar``, sea-fan) coral: a recursive tree of tapered segments."""
    parts = []
    fan_normal = np.array([np.cos(rng.uniform(0, np.pi)), np.sin(rng.uniform(0, np.pi)), 0.0])

    def grow(p, d, length, radius, level):
        q = p + d * length
        parts.append(_segment(p, q, radius, radius * 0.7, sections=5 if level > 1 else 6))
        if level >= depth:
            return
        for _ in range(rng.integers(2, 4)):
            nd = d + rng.normal(0, 0.55, 3)
            nd[2] = abs(nd[2]) + 0.35
            if planar:
                nd -= fan_normal * np.dot(nd, fan_normal)
            grow(q, nd / np.linalg.norm(nd), length * rng.uniform(0.6, 0.8), radius * 0.7, level + 1)

    grow(np.asarray(base, float), np.array([0, 0, 1.0]), height * 0.4, 0.045 * height / 0.8, 0)
    return _concat(parts)


def _blob(rng, center, radius, squash=0.6, roughness=0.18, subdivisions=2):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    d = np.asarray(s.vertices)
    # smooth angular noise: a few random cosine lobes
    bump = np.zeros(len(d))
    for _ in range(6):
        k = rng.normal(size=3)
        bump += np.cos(rng.uniform(2, 5) * d @ (k / np.linalg.norm(k)) + rng.uniform(0, 6.3))
    r = radius * (1 + roughness * bump / 6 * 2.5)
    v = d * r[:, None]
    v[:, 2] *= squash
    v[:, 2] = np.maximum(v[:, 2], -0.15 * radius)  # flat-ish base, sunk into the floor
    return v + np.asarray(center, float), np.asarray(s.faces)


def _tag_bits(tag_id: int) -> np.ndarray:
    """A 6 x 6 AprilTag-like code, deterministic by id (not a real tag36h11 code)."""
    return np.random.default_rng(1000 + tag_id).integers(0, 2, (6, 6)).astype(bool)


def marker(tag_id: int, center, size=0.5, normal_axis=2, sign=1.0):
    """A flat AprilTag-like square: 10 x 10 cells (white ring, black ring, 6 x 6 code).

    Returns (vertices, faces, face_colors). The square lies in the plane normal to
    ``normal_axis``, facing ``sign`` along it, centred at ``center``.
    """
    cells = np.ones((10, 10), dtype=bool)  # True = white
    cells[1:9, 1:9] = False
    cells[2:8, 2:8] = _tag_bits(tag_id)
    h = size / 10
    verts, faces, cols = [], [], []
    for i in range(10):
        for j in range(10):
            u0, v0 = -size / 2 + j * h, size / 2 - (i + 1) * h
            quad = np.array([[u0, v0], [u0 + h, v0], [u0 + h, v0 + h], [u0, v0 + h]])
            k = len(verts) * 4
            verts.append(quad)
            faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
            c = (0.95, 0.95, 0.95) if cells[i, j] else (0.05, 0.05, 0.05)
            cols += [c, c]
    uv = np.concatenate(verts)
    axes = [a for a in range(3) if a != normal_axis]
    v = np.zeros((len(uv), 3))
    v[:, axes[0]], v[:, axes[1]] = uv[:, 0], uv[:, 1]
    f = np.asarray(faces)
    # orient so the face normal points along +sign*normal_axis
    n = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
    if n[normal_axis] * sign < 0:
        f = f[:, ::-1]
    return v + np.asarray(center, float), f, np.asarray(cols)


def field_pattern_corners(origin, heading: float, side: float = 4.0) -> np.ndarray:
    """(4, 3) corners of the field U-shape: origin, then three legs, each turning 90 deg clockwise."""
    pts = [np.asarray(origin, float)]
    for k in range(3):
        yaw = heading - k * np.pi / 2
        pts.append(pts[-1] + side * np.array([np.cos(yaw), np.sin(yaw), 0.0]))
    return np.array(pts)


def reef_meshes(seed: int = 0, size: float = 20.0, floor_z: float = -4.0, relief: float = 0.5,
                pattern_origin=(-2.0, 2.0, -2.0), pattern_heading: float = 0.0, num_corals: int = 26,
                num_rocks: int = 14) -> Scene:
    """The reef: a ``size`` x ``size`` m seafloor with relief, corals, rocks and markers
    under the corners of the field U-shape (4 m legs) that starts at ``pattern_origin``."""
    rng = np.random.default_rng(seed)
    x, y, z = heightfield(size, 0.25, relief, floor_z, seed)
    verts, faces = _grid_mesh(x, y, z)
    # sand, darker in the hollows, with algae patches
    t = (z.ravel() - z.min()) / max(np.ptp(z), 1e-9)
    algae = np.clip(_smooth_noise(np.random.default_rng(seed + 1), len(x), ((7, 1.0), (15, 0.4))).ravel(), 0, 1)
    sand = np.array([0.80, 0.74, 0.56]) * (0.72 + 0.28 * t[:, None])
    green = np.array([0.38, 0.52, 0.30])
    colors = sand * (1 - 0.6 * algae[:, None]) + green * 0.6 * algae[:, None]
    meshes = [SceneMesh("seafloor", verts, faces, colors, "seafloor", True)]

    corners = field_pattern_corners(pattern_origin, pattern_heading)
    centre = corners.mean(axis=0)
    for k in range(num_corals):
        # clustered around the survey area, none directly on a corner marker
        while True:
            r = rng.uniform(0.8, size / 2 - 1.5) * (0.6 if k % 2 == 0 else 1.0)
            a = rng.uniform(0, 2 * np.pi)
            px, py = centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)
            if abs(px) < size / 2 - 1 and abs(py) < size / 2 - 1 and \
                    np.min(np.hypot(corners[:, 0] - px, corners[:, 1] - py)) > 0.9:
                break
        pz = _floor_height(x, y, z, px, py) - 0.05
        kind = k % 3
        if kind == 0:
            v, f = branching_coral(rng, (px, py, pz), height=rng.uniform(0.5, 1.0))
        elif kind == 1:
            v, f = branching_coral(rng, (px, py, pz), height=rng.uniform(0.6, 1.1), depth=3, planar=True)
        else:
            v, f = _blob(rng, (px, py, pz), rng.uniform(0.25, 0.55), squash=rng.uniform(0.5, 0.8))
        c = np.asarray(CORAL_COLORS[rng.integers(len(CORAL_COLORS))])
        shade = 0.85 + 0.15 * (v[:, 2] - v[:, 2].min()) / max(np.ptp(v[:, 2]), 1e-9)
        meshes.append(SceneMesh(f"coral_{k:02d}", v, f, np.clip(c * shade[:, None], 0, 1), "coral", True))

    for k in range(num_rocks):
        px, py = rng.uniform(-size / 2 + 1, size / 2 - 1, 2)
        pz = _floor_height(x, y, z, px, py)
        v, f = _blob(rng, (px, py, pz - 0.05), rng.uniform(0.2, 0.7), squash=rng.uniform(0.4, 0.7),
                     roughness=0.3, subdivisions=1)
        c = np.asarray(ROCK_COLORS[rng.integers(len(ROCK_COLORS))])
        meshes.append(SceneMesh(f"rock_{k:02d}", v, f, np.tile(c, (len(v), 1)), "rock", True))

    for k, corner in enumerate(corners):
        hz = max(_floor_height(x, y, z, corner[0] + dx, corner[1] + dy)
                 for dx in (-0.3, 0, 0.3) for dy in (-0.3, 0, 0.3))
        v, f, fc = marker(k, (corner[0], corner[1], hz + 0.03), size=0.5)
        meshes.append(SceneMesh(f"tag_{k}", *_face_to_vertex_colors(v, f, fc), "marker", False))

    return Scene(None, "reef", meshes, "field", np.asarray(pattern_origin, float), float(pattern_heading),
                 float(floor_z))


def _box_inward(lo, hi):
    """An open-top box (floor + four walls) with faces pointing inward."""
    import trimesh

    b = trimesh.creation.box(bounds=np.array([lo, hi]))
    v, f = np.asarray(b.vertices), np.asarray(b.faces)
    n = np.asarray(b.face_normals)
    keep = n[:, 2] < 0.5  # drop the lid
    return v, f[keep][:, ::-1]


def tank_meshes(side: float = 1.7, size=(4.0, 4.0), depth: float = 2.5, pattern_z: float = -1.0) -> Scene:
    """A test tank (open top, water surface at z = 0, floor at -``depth``) for the tank box
    pattern (``side`` m, centred, at height ``pattern_z``), markers under its four corners."""
    lx, ly = size
    v, f = _box_inward((-lx / 2, -ly / 2, -depth), (lx / 2, ly / 2, 0.0))
    floor = v[:, 2] < -depth + 1e-6
    wall_col = np.where(floor[:, None], [0.50, 0.62, 0.70], [0.78, 0.85, 0.90])
    # unshare vertices so floor and walls keep their own colours
    tv, tf, tc = _face_to_vertex_colors(v, f, wall_col[f].mean(axis=1))
    meshes = [SceneMesh("tank", tv, tf, tc, "tank", True)]
    # lane lines on the floor along the pattern's edges
    h = side / 2
    lines = []
    for (x0, y0), (x1, y1) in (((-h, -h), (h, -h)), ((h, -h), (h, h)), ((h, h), (-h, h)), ((-h, h), (-h, -h))):
        lo = (min(x0, x1) - 0.025, min(y0, y1) - 0.025, -depth)
        hi = (max(x0, x1) + 0.025, max(y0, y1) + 0.025, -depth + 0.01)
        import trimesh
        b = trimesh.creation.box(bounds=np.array([lo, hi]))
        lines.append((np.asarray(b.vertices), np.asarray(b.faces)))
    lv, lf = _concat(lines)
    meshes.append(SceneMesh("lane", lv, lf, np.tile([0.15, 0.20, 0.35], (len(lv), 1)), "tank", False))
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    for k, (cx, cy) in enumerate(corners):
        mv, mf, mc = marker(k, (cx, cy, -depth + 0.015), size=0.4)
        meshes.append(SceneMesh(f"tag_{k}", *_face_to_vertex_colors(mv, mf, mc), "marker", False))
    # wall markers facing the middle, one per wall
    for k, (ax, sgn, c) in enumerate(((0, 1.0, (-lx / 2 + 0.005, 0, -1.0)), (0, -1.0, (lx / 2 - 0.005, 0, -1.0)),
                                      (1, 1.0, (0, -ly / 2 + 0.005, -1.0)), (1, -1.0, (0, ly / 2 - 0.005, -1.0)))):
        mv, mf, mc = marker(4 + k, c, size=0.4, normal_axis=ax, sign=sgn)
        meshes.append(SceneMesh(f"tag_{4 + k}", *_face_to_vertex_colors(mv, mf, mc), "marker", False))
    # the box starts at the (-x, +y) corner heading +x and turns clockwise (as the field U-shape)
    return Scene(None, "tank", meshes, "tank", np.array([-h, h, pattern_z]), 0.0, -float(depth))


def _face_to_vertex_colors(v, f, face_colors):
    """Unshare vertices so that each face keeps its own colour: returns (V', F', C')."""
    f = np.asarray(f)
    nv = v[f.reshape(-1)]
    nf = np.arange(len(nv)).reshape(-1, 3)
    nc = np.repeat(np.asarray(face_colors, float), 3, axis=0)
    return nv, nf, nc


# -- USD ----------------------------------------------------------------------------------

def _round(a, decimals=4):
    return np.round(np.asarray(a, dtype=np.float64), decimals)


def write_scene_usd(scene: Scene, path: str | Path, seed: int = 0) -> Path:
    """Write ``scene`` as a USD stage (``.usda``) at ``path``, atomically."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt

    from ..io.atomic import atomic_path

    path = Path(path)
    f = Sdf.ValueTypeNames
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        root = UsdGeom.Xform.Define(stage, "/Scene")
        stage.SetDefaultPrim(root.GetPrim())
        rp = root.GetPrim()
        rp.CreateAttribute("corl:scene:kind", f.String).Set(scene.kind)
        rp.CreateAttribute("corl:scene:seed", f.Int).Set(int(seed))
        rp.CreateAttribute("corl:scene:pattern", f.String).Set(scene.pattern)
        rp.CreateAttribute("corl:scene:pattern_origin", f.Float3).Set(Gf.Vec3f(*map(float, scene.pattern_origin)))
        rp.CreateAttribute("corl:scene:pattern_heading", f.Float).Set(float(scene.pattern_heading))
        rp.CreateAttribute("corl:scene:floor_z", f.Float).Set(float(scene.floor_z))
        groups = {}
        for m in scene.meshes:
            group = {"seafloor": "", "tank": ""}.get(m.role, m.role + "s")
            if group and group not in groups:
                groups[group] = UsdGeom.Xform.Define(stage, f"/Scene/{group}")
            prim_path = f"/Scene/{group}/{m.name}" if group else f"/Scene/{m.name}"
            mesh = UsdGeom.Mesh.Define(stage, prim_path)
            mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(_round(m.vertices).astype(np.float32)))
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(m.faces), 3, dtype=np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(m.faces, np.int32).reshape(-1)))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            cols = _round(m.colors, 3).astype(np.float32)
            if np.allclose(cols, cols[0]):
                mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray.FromNumpy(cols[:1]))
            else:
                mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(cols))
            p = mesh.GetPrim()
            p.CreateAttribute("corl:scene:role", f.String).Set(m.role)
            p.CreateAttribute("corl:scene:collide", f.Bool).Set(bool(m.collide))
            if m.collide:
                UsdPhysics.CollisionAPI.Apply(p)
                UsdPhysics.MeshCollisionAPI.Apply(p).CreateApproximationAttr("none")
        stage.GetRootLayer().Save()
    return path


def write_reef_usd(path: str | Path, seed: int = 0, **kw) -> Path:
    return write_scene_usd(reef_meshes(seed=seed, **kw), path, seed)


def write_tank_usd(path: str | Path, **kw) -> Path:
    return write_scene_usd(tank_meshes(**kw), path, 0)


def scene_path(name_or_path: str | Path) -> Path:
    """``"reef"`` / ``"tank"`` -> the shipped USD; anything else is a path."""
    return resolve_asset(SCENES.get(str(name_or_path), name_or_path))


def read_scene(path: str | Path) -> Scene:
    """Read a scene USD (any stage of triangle or polygon meshes; the ``corl:scene`` vocabulary
    is optional) into numpy meshes in world coordinates with per-vertex colours."""
    from pxr import UsdGeom

    from ..vehicle import open_stage

    path = scene_path(path) if str(path) in SCENES else locate(path)
    if not path.is_file():
        raise InputError(f"scene USD '{path}' does not exist")
    stage = open_stage(path)  # InputError naming the file for one that is not USD or is truncated
    root = stage.GetDefaultPrim() or stage.GetPseudoRoot()

    def get(name, default):
        a = root.GetAttribute(name)
        return a.Get() if a and a.HasAuthoredValue() else default

    cache = UsdGeom.XformCache()
    meshes = []
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        where = f"{path}: mesh {prim.GetPath()}"
        m = UsdGeom.Mesh(prim)
        pts = np.asarray(m.GetPointsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
        counts = np.asarray(m.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64).reshape(-1)
        idx = np.asarray(m.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64).reshape(-1)
        if len(pts) == 0 or len(counts) == 0 or not np.isfinite(pts).all():
            raise InputError(f"{where} has no points or faces, or a point that is not finite")
        if counts.sum() != len(idx) or np.any(counts < 3) or idx.min() < 0 or idx.max() >= len(pts):
            raise InputError(f"{where}: faceVertexCounts/faceVertexIndices are inconsistent")
        # fan-triangulate polygons
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        corners, tri_face = [], []
        for k in range(int(counts.max()) - 2):
            sel = counts > k + 2
            s = starts[sel]
            corners.append(np.stack([s, s + k + 1, s + k + 2], 1))  # positions in faceVertexIndices
            tri_face.append(np.nonzero(sel)[0])
        corner, face_of = np.concatenate(corners), np.concatenate(tri_face)
        faces = idx[corner]
        M = np.asarray(cache.GetLocalToWorldTransform(prim), dtype=np.float64)  # row-vector convention
        verts = pts @ M[:3, :3] + M[3, :3]
        pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
        cols = np.asarray(pv.Get(), dtype=np.float64) if pv and pv.HasValue() else np.full((1, 3), 0.7)
        interp = pv.GetInterpolation() if pv and pv.HasValue() else "constant"
        if interp == "constant" or len(cols) == 1:
            vc = np.tile(cols[:1], (len(verts), 1))
        elif interp in ("vertex", "varying") and len(cols) == len(verts):
            vc = cols
        elif interp == "uniform" and len(cols) == len(counts):
            verts, faces, vc = _face_to_vertex_colors(verts, faces, cols[face_of])
        elif interp == "faceVarying" and len(cols) == len(idx):
            verts, faces, vc = verts[faces.reshape(-1)], np.arange(faces.size).reshape(-1, 3), cols[corner.reshape(-1)]
        else:
            raise InputError(f"{where}: displayColor has {len(cols)} values for interpolation '{interp}'")
        role_a = prim.GetAttribute("corl:scene:role")
        col_a = prim.GetAttribute("corl:scene:collide")
        meshes.append(SceneMesh(prim.GetName(), verts.astype(np.float32), faces.astype(np.int32),
                                np.clip(vc, 0, 1).astype(np.float32),
                                role_a.Get() if role_a and role_a.HasAuthoredValue() else "scene",
                                bool(col_a.Get()) if col_a and col_a.HasAuthoredValue() else True))
    if not meshes:
        raise InputError(f"{path}: no UsdGeom.Mesh prims")
    return Scene(path, str(get("corl:scene:kind", "scene")), meshes, str(get("corl:scene:pattern", "field")),
                 np.asarray(get("corl:scene:pattern_origin", (0.0, 0.0, 0.0)), dtype=np.float64),
                 float(get("corl:scene:pattern_heading", 0.0)), float(get("corl:scene:floor_z", 0.0)))


def load_scene(path: str | Path, collision: bool = False):
    """A ``newton.ModelBuilder`` with the scene's meshes as static (body -1) shapes, for
    ``Simulator(..., scene_builder=load_scene("reef"))``. Visual only unless ``collision``;
    the numpy meshes are attached as ``builder.corl_scene`` (a :class:`Scene`)."""
    scene = read_scene(path)
    b = scene.to_builder(collision=collision)
    b.corl_scene = scene
    return b
