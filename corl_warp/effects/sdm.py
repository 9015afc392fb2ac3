"""``sdm``: the surrogate drag model inside the simulator step.

The SDM (paper: two MLPs, 3 -> 1024 -> 1024 -> 6, on (u, v, w) and (p, q, r), outputs summed)
is evaluated on the velocity relative to the water, nu_r, and its wrench added to ``body_f``.
Three evaluation paths, one result:

- ``mlp`` (CUDA default): one fused Warp tile kernel evaluates both MLPs for a tile of TB worlds
  and sums them. Layer 1 has only 3 inputs, so its activations are recomputed per K-chunk
  instead of held: shared memory holds (TB, TK) + (TK, TN) + (TB, TN) tiles only, and the
  weights stream from L2. ``precision = "tf32"`` uses TF32 tensor-core products with fp32
  accumulation, ``"bf16"`` bfloat16 layer-2 weights and activations with fp32 accumulation.
- ``torch`` (CPU default): the same network through torch on zero-copy views of the input and
  output buffers (faster than Warp's scalar CPU GEMM; shared/notes/newton-warp.md section 3).
  Not capturable in a CUDA graph.
- ``baked``: each MLP tabulated once on a G^3 grid over its training range and interpolated
  trilinearly (linear extrapolation from the edge cells outside it), one fused kernel; the
  grid is cached next to the weights file.

Velocities outside the training range are counted per net (:meth:`SDM.out_of_range`): the
SDM extrapolates, and users must know.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
import warp as wp

from ..effects import Effect, Param, register
from ..errors import InputError
from ..io.atomic import atomic_path
from .frames import add_body_wrench, relative_twist

__all__ = ["SDM", "make_mlp_tile_kernel", "bake_sdm", "TILE"]

#: default tile sizes (worlds per block, K chunk, N chunk) on CUDA and on the CPU
TILE = {"cuda": (32, 64, 64), "cpu": (16, 64, 64)}
CUDA_BLOCK_DIM = 128
#: hold a block's whole first hidden layer (TB x H1 floats) in shared memory instead of recomputing
#: its K chunks for every N chunk (needs opt-in shared memory beyond 48 KB on CUDA)
HOLD_LAYER1 = {"cuda": False, "cpu": False}
PRECISIONS = ("fp32", "tf32", "bf16")
BAKE_CHUNK = 32768  # grid points per torch batch when baking
RANGE_TOL = 1e-6


@wp.kernel
def sdm_inputs_kernel(
    # State in:
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    current: wp.array[wp.vec3],
    # Training range (2 nets x 3):
    lo: wp.array2d[float],
    hi: wp.array2d[float],
    # Out:
    x: wp.array2d[float],  # (P, 6) nu_r, P >= N padded with zeros
    out_of_range: wp.array[int],  # (2,) worlds outside the lin / ang training range (accumulated)
):
    i = wp.tid()
    v, w = relative_twist(body_q[i], body_qd[i], current[i % current.shape[0]])
    lin_out = int(0)
    ang_out = int(0)
    for k in range(3):
        x[i, k] = v[k]
        x[i, 3 + k] = w[k]
        if v[k] < lo[0, k] - RANGE_TOL or v[k] > hi[0, k] + RANGE_TOL:
            lin_out = 1
        if w[k] < lo[1, k] - RANGE_TOL or w[k] > hi[1, k] + RANGE_TOL:
            ang_out = 1
    if lin_out != 0:
        wp.atomic_add(out_of_range, 0, 1)
    if ang_out != 0:
        wp.atomic_add(out_of_range, 1, 1)


@wp.kernel
def sdm_apply_kernel(
    body_q: wp.array[wp.transform],
    y: wp.array2d[float],  # (P, 6) body-frame wrench
    body_f: wp.array[wp.spatial_vector],
):
    i = wp.tid()
    add_body_wrench(body_f, i, body_q[i], wp.vec3(y[i, 0], y[i, 1], y[i, 2]), wp.vec3(y[i, 3], y[i, 4], y[i, 5]))


@functools.cache
def make_mlp_tile_kernel(h1: int, h2: int, tb: int, tk: int, tn: int, precision: str = "fp32",
                         hold_layer1: bool = False):
    """Fused tile kernel for two 3 -> h1 -> h2 -> 6 ReLU MLPs, outputs summed (stacked weights:
    w1 (6, h1), b1 (2, h1), w2 (2 h1, h2), b2 (2, h2), w3 (2 h2, 6), b3 (1, 6) summed).

    ``precision`` is that of the layer-2 products (the bulk of the work), always accumulated in
    fp32: "fp32", "tf32" (tensor cores on CUDA), or "bf16" (w2 stored in bfloat16, activations
    rounded to it)."""
    if h1 % tk or h2 % tn:
        raise InputError(f"SDM hidden sizes ({h1}, {h2}) must be multiples of the tile sizes ({tk}, {tn})")
    if precision not in PRECISIONS:
        raise InputError(f"SDM precision must be one of {PRECISIONS}, got {precision!r}")
    tf32, bf16 = precision == "tf32", precision == "bf16"
    W2 = wp.bfloat16 if bf16 else float
    @wp.func
    def relu(a: float):
        return wp.max(a, 0.0)

    @wp.kernel(enable_backward=False, module="unique", module_options={"enable_backward": False})
    def sdm_mlp_tile(
        x: wp.array2d[float],
        w1: wp.array2d[float],
        b1: wp.array2d[float],
        w2: wp.array2d[W2],
        b2: wp.array2d[float],
        w3: wp.array2d[float],
        b3: wp.array2d[float],
        n_nets: int,
        n_j: int,
        n_k: int,
        y: wp.array2d[float],
    ):
        # loop counts are arguments, not constants, so that Warp does not unroll the 2 x 16 x 16
        # chunk products (an unrolled kernel takes many minutes to compile)
        row = wp.tid() * tb
        out = wp.tile_zeros(shape=(tb, 6), dtype=float)
        for n in range(n_nets):
            xt = wp.tile_load(x, shape=(tb, 3), offset=(row, n * 3))
            if wp.static(hold_layer1):  # the whole first hidden layer, once, in shared memory
                a1 = wp.tile_matmul(xt, wp.tile_load(w1, shape=(3, h1), offset=(n * 3, 0)))
                a1 = wp.tile_map(relu, a1 + wp.tile_broadcast(wp.tile_load(b1, shape=(1, h1), offset=(n, 0)),
                                                              shape=(tb, h1)))
            for j in range(n_j):
                acc = wp.tile_zeros(shape=(tb, tn), dtype=float)
                for k in range(n_k):
                    if wp.static(hold_layer1):
                        a = wp.tile_view(a1, offset=(0, k * tk), shape=(tb, tk))
                    else:  # recompute this K chunk of the first hidden layer (3 inputs: cheap)
                        a = wp.tile_matmul(xt, wp.tile_load(w1, shape=(3, tk), offset=(n * 3, k * tk)))
                        a = wp.tile_map(relu, a + wp.tile_broadcast(
                            wp.tile_load(b1, shape=(1, tk), offset=(n, k * tk)), shape=(tb, tk)))
                    if wp.static(tf32):
                        wp.tile_matmul(a, wp.tile_load(w2, shape=(tk, tn), offset=(n * h1 + k * tk, j * tn)), acc,
                                       precision="tf32")
                    elif wp.static(bf16):
                        wp.tile_matmul(wp.tile_astype(a, W2),
                                       wp.tile_load(w2, shape=(tk, tn), offset=(n * h1 + k * tk, j * tn)), acc)
                    else:
                        wp.tile_matmul(a, wp.tile_load(w2, shape=(tk, tn), offset=(n * h1 + k * tk, j * tn)), acc)
                hj = wp.tile_map(relu, acc + wp.tile_broadcast(wp.tile_load(b2, shape=(1, tn), offset=(n, j * tn)),
                                                               shape=(tb, tn)))
                wp.tile_matmul(hj, wp.tile_load(w3, shape=(tn, 6), offset=(n * h2 + j * tn, 0)), out)
        wp.tile_store(y, out + wp.tile_broadcast(wp.tile_load(b3, shape=(1, 6)), shape=(tb, 6)), offset=(row, 0))

    return sdm_mlp_tile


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
    lin_out = int(0)
    ang_out = int(0)
    for a in range(3):
        if v[a] < lin_lo[a] - RANGE_TOL or v[a] > lin_hi[a] + RANGE_TOL:
            lin_out = 1
        if w[a] < ang_lo[a] - RANGE_TOL or w[a] > ang_hi[a] + RANGE_TOL:
            ang_out = 1
    if lin_out != 0:
        wp.atomic_add(out_of_range, 0, 1)
    if ang_out != 0:
        wp.atomic_add(out_of_range, 1, 1)
    add_body_wrench(body_f, i, q, wp.spatial_top(tau), wp.spatial_bottom(tau))


def bake_sdm(folded, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Tabulate each net on a ``grid``^3 lattice over its training range: two (grid^3, 6) float32 arrays."""
    import torch

    out = []
    for net in (folded.lin, folded.ang):
        axes = [np.linspace(net.lo[a], net.hi[a], grid) for a in range(3)]
        pts = torch.from_numpy(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32))
        layers = [(torch.from_numpy(w), torch.from_numpy(b)) for w, b in zip(net.weights_t, net.biases)]
        values = np.empty((len(pts), 6), dtype=np.float32)
        with torch.inference_mode():
            for a in range(0, len(pts), BAKE_CHUNK):  # bounded memory: (chunk, hidden) activations
                h = pts[a:a + BAKE_CHUNK]
                for k, (w, b) in enumerate(layers):
                    h = torch.addmm(b, h, w)
                    if k < len(layers) - 1:
                        h = torch.relu(h)
                values[a:a + BAKE_CHUNK] = h.numpy()
        out.append(values)
    return out[0], out[1]


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def baked_grids(folded, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Baked grids, cached beside the weights file as ``<file>.bake<grid>.npz`` (keyed by its hash)."""
    path = folded.path
    cache = path.with_name(f"{path.name}.bake{grid}.npz") if path is not None else None
    key = _file_hash(path) if path is not None else ""
    if cache is not None and cache.is_file():
        with np.load(cache) as z:
            if str(z["key"]) == key and z["lin"].shape == (grid ** 3, 6):
                return z["lin"], z["ang"]
    lin, ang = bake_sdm(folded, grid)
    if cache is not None:
        try:
            with atomic_path(cache) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, lin=lin, ang=ang, key=np.array(key))
        except OSError:
            pass  # read-only location: keep the grids in memory
    return lin, ang


@register
class SDM(Effect):
    """Surrogate drag model: sum of the linear-velocity MLP and the angular-velocity MLP outputs."""

    name = "sdm"
    role = "hydrodynamic"
    params = (
        Param("weights", (), "-", "SDM weights file (corl-warp sdm train)", kind="path"),
        Param("mode", (), "-", "evaluation path", kind="choice", choices=("auto", "mlp", "torch", "baked")),
        Param("precision", (), "-", "precision of the fused MLP's layer-2 products (fp32 accumulation)", kind="choice",
              choices=PRECISIONS),
        Param("grid", (), "-", "points per axis of the baked grid", lo=4, hi=512),
    )

    def defaults(self, vehicle):
        return {"mode": "auto", "precision": "fp32", "grid": 64.0}

    def __init__(self, vehicle, values=None, where=""):
        super().__init__(vehicle, values, where)
        if "weights" not in self.values:
            raise InputError(f"{self.where}: parameter 'weights' (path of the SDM file) is required")
        from ..sdm.file import vehicle_identity
        from ..sdm.weights import load_folded
        from ..vehicle import resolve_asset

        path = resolve_asset(self.values["weights"])
        self.folded, self.torch_model = load_folded(path, expect_vehicle=vehicle_identity(vehicle))

    def resolved_mode(self, device) -> str:
        mode = self.values["mode"]
        if mode == "auto":
            return "mlp" if device.is_cuda else "torch"
        return mode

    def bind(self, sim):
        super().bind(sim)
        dev = sim.device
        self.mode = self.resolved_mode(dev)
        self._count = wp.zeros(2, dtype=int, device=dev)
        f = self.folded
        if self.mode == "baked":
            g = int(self.values["grid"][0])
            lin, ang = baked_grids(f, g)
            self._baked = (wp.array(lin, dtype=float, device=dev), wp.array(ang, dtype=float, device=dev), g,
                           wp.vec3(*f.lin.lo), wp.vec3(*f.lin.hi), wp.vec3(*f.ang.lo), wp.vec3(*f.ang.hi))
            return
        tb = TILE["cuda" if dev.is_cuda else "cpu"][0]
        n = sim.num_worlds
        padded = (n + tb - 1) // tb * tb
        self._x = wp.zeros((padded, 6), dtype=float, device=dev)
        self._y = wp.zeros((padded, 6), dtype=float, device=dev)
        self._lo = wp.array(np.stack([f.lin.lo, f.ang.lo]).astype(np.float32), dtype=float, device=dev)
        self._hi = wp.array(np.stack([f.lin.hi, f.ang.hi]).astype(np.float32), dtype=float, device=dev)
        if self.mode == "mlp":
            if len(f.lin.weights_t) != 3 or f.lin.hidden != f.ang.hidden:
                raise InputError(f"{self.where}: the fused kernel needs two hidden layers of the same widths in both "
                                 f"nets (got {f.lin.hidden} and {f.ang.hidden}); use mode = \"torch\"")
            h1, h2 = f.lin.hidden
            tb, tk, tn = TILE["cuda" if dev.is_cuda else "cpu"]
            tk, tn = min(tk, h1), min(tn, h2)
            prec = self.values["precision"]
            self._kernel = make_mlp_tile_kernel(h1, h2, tb, tk, tn, prec, HOLD_LAYER1["cuda" if dev.is_cuda else "cpu"])
            self._tb = tb
            self._loops = (2, h2 // tn, h1 // tk)
            arr = lambda a, dtype=float: wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=dtype, device=dev)  # noqa: E731
            L, A = f.lin, f.ang
            w2_dtype = wp.bfloat16 if prec == "bf16" else float
            self._weights = [arr(np.vstack([L.weights_t[0], A.weights_t[0]])), arr(np.vstack([L.biases[0], A.biases[0]])),
                             arr(np.vstack([L.weights_t[1], A.weights_t[1]]), w2_dtype),
                             arr(np.vstack([L.biases[1], A.biases[1]])),
                             arr(np.vstack([L.weights_t[2], A.weights_t[2]])), arr((L.biases[2] + A.biases[2])[None, :])]
        else:
            import torch

            tdev = wp.device_to_torch(dev)
            self._tx = wp.to_torch(self._x)
            self._ty = wp.to_torch(self._y)
            self._tnets = [[(torch.from_numpy(w).to(tdev), torch.from_numpy(b).to(tdev))
                            for w, b in zip(net.weights_t, net.biases)] for net in (f.lin, f.ang)]
            if sim.use_graph:
                raise InputError(f"{self.where}: mode 'torch' cannot run inside a CUDA graph; use mode 'mlp' or 'baked' "
                                 "or Simulator(use_graph=False)")

    def _torch_forward(self) -> None:
        import torch

        with torch.inference_mode():
            total = None
            for n, layers in enumerate(self._tnets):
                h = self._tx[:, 3 * n:3 * n + 3]
                for k, (w, b) in enumerate(layers):
                    h = torch.addmm(b, h, w)
                    if k < len(layers) - 1:
                        h = torch.relu(h)
                total = h if total is None else total + h
            self._ty.copy_(total)

    def apply(self, sim, state):
        dev = sim.device
        if self.mode == "baked":
            wp.launch(sdm_baked_kernel, dim=sim.num_worlds,
                      inputs=[state.body_q, state.body_qd, sim.current, *self._baked],
                      outputs=[self._count, state.body_f], device=dev)
            return
        wp.launch(sdm_inputs_kernel, dim=sim.num_worlds,
                  inputs=[state.body_q, state.body_qd, sim.current, self._lo, self._hi],
                  outputs=[self._x, self._count], device=dev)
        if self.mode == "mlp":
            wp.launch_tiled(self._kernel, dim=[self._x.shape[0] // self._tb],
                            inputs=[self._x, *self._weights, *self._loops], outputs=[self._y], block_dim=CUDA_BLOCK_DIM if dev.is_cuda else 1, device=dev)
        else:
            self._torch_forward()
        wp.launch(sdm_apply_kernel, dim=sim.num_worlds, inputs=[state.body_q, self._y], outputs=[state.body_f],
                  device=dev)

    def out_of_range(self) -> dict:
        """World-evaluations outside the training range so far, per net, since binding."""
        c = self._count.numpy()
        return {"linear": int(c[0]), "angular": int(c[1])}
