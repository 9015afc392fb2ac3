"""Host-to-device conversion of per-world parameter rows (W, ...) into Warp arrays."""

from __future__ import annotations

import numpy as np
import warp as wp

__all__ = ["vec3_rows", "float_rows", "matrix_rows"]


def vec3_rows(values: np.ndarray, device) -> wp.array:
    """(W, 3) -> wp.array[vec3] of length W."""
    return wp.array(np.asarray(values, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)


def float_rows(values: np.ndarray, device) -> wp.array:
    """(W,) -> wp.array[float] of length W."""
    return wp.array(np.asarray(values, dtype=np.float32).reshape(-1), dtype=float, device=device)


def matrix_rows(values: np.ndarray, device) -> wp.array:
    """(W, ...) -> wp.array2d[float] of shape (W, prod(...))."""
    v = np.asarray(values, dtype=np.float32)
    return wp.array(v.reshape(v.shape[0], -1), dtype=float, device=device)
