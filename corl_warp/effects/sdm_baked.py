"""The baked SDM: each MLP tabulated once on a G^3 grid over its training range, interpolated
trilinearly (linear extrapolation from the edge cells outside it) in one fused kernel. The grid
is cached next to the weights file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import warp as wp

from ..io.atomic import atomic_path
from .frames import add_body_wrench, relative_twist
from .sdm_torch import torch_layers, torch_mlp

__all__ = ["bake_sdm", "baked_grids", "eval_sdm_baked", "count_out_of_range"]

BAKE_CHUNK = 32768  # grid points per torch batch when baking
RANGE_TOL = 1e-6  # [m/s, rad/s] slack of the training-range test


@wp.func
def outside(x: wp.vec3, lo: wp.vec3, hi: wp.vec3):
    out = False
    for a in range(3):
        if x[a] < lo[a] - RANGE_TOL or x[a] > hi[a] + RANGE_TOL:
            out = True
    return out


@wp.func
def count_out_of_range(v: wp.vec3, w: wp.vec3, lin_lo: wp.vec3, lin_hi: wp.vec3, ang_lo: wp.vec3, ang_hi: wp.vec3,
                       out_of_range: wp.array[int]):
    """Count one evaluation outside the training range of the linear (``out_of_range[0]``) and
    the angular net (``[1]``)."""
    if outside(v, lin_lo, lin_hi):
        wp.atomic_add(out_of_range, 0, 1)
    if outside(w, ang_lo, ang_hi):
        wp.atomic_add(out_of_range, 1, 1)


@wp.func
def trilinear(grid: wp.array2d[float], g: int, lo: wp.vec3, hi: wp.vec3, x: wp.vec3, k: int):
    """Component k of a (g^3, 6) grid over the box [lo, hi] at x; linear extrapolation outside."""
    s = wp.vec3(0.0)
    idx = wp.vec3i(0)
    for a in range(3):
        t = (x[a] - lo[a]) / (hi[a] - lo[a]) * float(g - 1)
        i0 = wp.clamp(int(wp.floor(t)), 0, g - 2)
        idx[a] = i0
        s[a] = t - float(i0)
    base = (idx[0] * g + idx[1]) * g + idx[2]
    c000 = grid[base, k]
    c001 = grid[base + 1, k]
    c010 = grid[base + g, k]
    c011 = grid[base + g + 1, k]
    c100 = grid[base + g * g, k]
    c101 = grid[base + g * g + 1, k]
    c110 = grid[base + g * g + g, k]
    c111 = grid[base + g * g + g + 1, k]
    c00 = c000 + (c001 - c000) * s[2]
    c01 = c010 + (c011 - c010) * s[2]
    c10 = c100 + (c101 - c100) * s[2]
    c11 = c110 + (c111 - c110) * s[2]
    c0 = c00 + (c01 - c00) * s[1]
    c1 = c10 + (c11 - c10) * s[1]
    return c0 + (c1 - c0) * s[0]


@wp.kernel
def sdm_baked_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Baked nets: (g^3, 6) grids over [lo, hi]:
    lin_grid: wp.array2d[float],
    ang_grid: wp.array2d[float],
    g: int,
    lin_lo: wp.vec3,
    lin_hi: wp.vec3,
    ang_lo: wp.vec3,
    ang_hi: wp.vec3,
    # Out:
    out_of_range: wp.array[int],
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    q = body_q[i]
    v, w = relative_twist(q, body_qd[i], current[i % current.shape[0]])
    tau = wp.spatial_vector()
    for k in range(6):
        tau[k] = trilinear(lin_grid, g, lin_lo, lin_hi, v, k) + trilinear(ang_grid, g, ang_lo, ang_hi, w, k)
    count_out_of_range(v, w, lin_lo, lin_hi, ang_lo, ang_hi, out_of_range)
    add_body_wrench(body_f, i, q, wp.spatial_top(tau), wp.spatial_bottom(tau))


def bake_sdm(folded, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Tabulate each net on a ``grid``^3 lattice over its training range: two (grid^3, 6) float32 arrays."""
    import torch

    out = []
    for net in (folded.lin, folded.ang):
        axes = [np.linspace(net.lo[a], net.hi[a], grid) for a in range(3)]
        pts = torch.from_numpy(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32))
        layers = torch_layers(net)
        values = np.empty((len(pts), 6), dtype=np.float32)
        with torch.inference_mode():
            for a in range(0, len(pts), BAKE_CHUNK):  # bounded memory: (chunk, hidden) activations
                values[a:a + BAKE_CHUNK] = torch_mlp(layers, pts[a:a + BAKE_CHUNK]).numpy()
        out.append(values)
    return out[0], out[1]


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _read_cache(cache: Path, key: str, grid: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The grids of a cache file made for ``key`` and ``grid``, or None: a stale, truncated or corrupt
    file (or one holding anything but plain arrays) is rebuilt, never trusted."""
    import zipfile

    try:
        with np.load(cache, allow_pickle=False) as z:
            lin, ang = z["lin"], z["ang"]
            ok = (str(z["key"]) == key and lin.shape == ang.shape == (grid ** 3, 6)
                  and lin.dtype == ang.dtype == np.float32 and np.isfinite(lin).all() and np.isfinite(ang).all())
            return (lin, ang) if ok else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def baked_grids(folded, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Baked grids, cached beside the weights file as ``<file>.bake<grid>.npz`` (keyed by its hash)."""
    path = folded.path
    cache = path.with_name(f"{path.name}.bake{grid}.npz") if path is not None else None
    key = _file_hash(path) if path is not None else ""
    if cache is not None and cache.is_file():
        cached = _read_cache(cache, key, grid)
        if cached is not None:
            return cached
    lin, ang = bake_sdm(folded, grid)
    if cache is not None:
        try:
            with atomic_path(cache) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, lin=lin, ang=ang, key=np.array(key))
        except OSError:
            pass  # read-only location: keep the grids in memory
    return lin, ang


def eval_sdm_baked(state, params, grids: tuple, out_of_range: wp.array, body_f: wp.array) -> None:
    """Add the baked SDM's wrench to ``body_f``: ``grids`` = (lin grid, ang grid, g, lin lo, lin hi,
    ang lo, ang hi) from :func:`baked_grids`; counts world-evaluations outside the training range
    per net into ``out_of_range`` (2,)."""
    wp.launch(sdm_baked_kernel, dim=len(state.body_q), inputs=[state.body_q, state.body_qd, params.current, *grids],
              outputs=[out_of_range, body_f], device=body_f.device)
