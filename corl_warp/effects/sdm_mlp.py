"""The fused SDM forward pass: one Warp tile kernel for both MLPs of a surrogate drag model.

Layer 1 has only 3 inputs, so its activations are recomputed per K-chunk instead of held (unless
:attr:`SDMLaunch.hold_layer1`): shared memory holds (TB, TK) + (TK, TN) + (TB, TN) tiles only,
and the weights stream from L2. How the kernel is tiled and launched is an :class:`SDMLaunch`,
passed to the launch; :meth:`SDMLaunch.default` gives each device kind its tuned settings.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import InputError

__all__ = ["SDMLaunch", "PRECISIONS", "make_mlp_tile_kernel", "stacked_weights", "eval_sdm_mlp"]

PRECISIONS = ("fp32", "tf32", "bf16")


@dataclass(frozen=True)
class SDMLaunch:
    """Launch settings of the fused SDM kernel.

    Attributes:
        tile: (worlds per block TB, K chunk TK, N chunk TN); TK and TN are capped at the hidden sizes.
        block_dim: threads per block on CUDA (the CPU runs one).
        hold_layer1: hold a block's whole first hidden layer (TB x H1 floats) in shared memory
            instead of recomputing its K chunks for every N chunk (needs opt-in shared memory
            beyond 48 KB on CUDA).
    """

    tile: tuple[int, int, int] = (32, 64, 64)
    block_dim: int = 128
    hold_layer1: bool = False

    @classmethod
    def default(cls, device) -> "SDMLaunch":
        """The tuned settings for ``device`` (see docs/performance.md for the CUDA tile sweep)."""
        if wp.get_device(device).is_cuda:
            return cls((32, 64, 64), 128, False)
        return cls((16, 64, 64), 1, False)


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


def eval_sdm_mlp(kernel, x: wp.array, weights: list, loops: tuple, launch: SDMLaunch, y: wp.array) -> None:
    """y = lin_mlp(x[:, :3]) + ang_mlp(x[:, 3:]) for the rows of ``x`` (P, 6), P a multiple of the
    tile's TB: ``kernel`` from :func:`make_mlp_tile_kernel`, ``weights`` the stacked arrays it takes,
    ``loops`` = (nets, N chunks, K chunks)."""
    dev = x.device
    wp.launch_tiled(kernel, dim=[x.shape[0] // launch.tile[0]], inputs=[x, *weights, *loops], outputs=[y],
                    block_dim=launch.block_dim if dev.is_cuda else 1, device=dev)


def stacked_weights(folded, precision: str, device) -> list:
    """The two nets' weights stacked for :func:`make_mlp_tile_kernel`: w1 (6, h1), b1 (2, h1), w2 (2 h1, h2),
    b2 (2, h2), w3 (2 h2, 6), b3 (1, 6) (the output biases summed); w2 in bfloat16 for ``"bf16"``."""
    def arr(a, dtype=float):
        return wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=dtype, device=device)

    L, A = folded.lin, folded.ang
    w2_dtype = wp.bfloat16 if precision == "bf16" else float
    return [arr(np.vstack([L.weights_t[0], A.weights_t[0]])), arr(np.vstack([L.biases[0], A.biases[0]])),
            arr(np.vstack([L.weights_t[1], A.weights_t[1]]), w2_dtype), arr(np.vstack([L.biases[1], A.biases[1]])),
            arr(np.vstack([L.weights_t[2], A.weights_t[2]])), arr((L.biases[2] + A.biases[2])[None, :])]
