"""Resampling irregular recordings onto a fixed-rate grid, split where the data have holes.

States are interpolated (positions and velocities linearly, orientations by slerp), commands are
held (zero-order hold: the last value sent). A hole is an open time interval with no trustworthy
data (two consecutive samples further apart than a threshold); no grid point falls inside one, so
the grid is cut there into separate pieces (a log's trials).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Gap", "find_gaps", "grid_pieces", "interpolate_states", "continuous_sign", "hold"]

_EPS = 1e-9  # [s] grid points this close to a piece's end belong to it


@dataclass(frozen=True)
class Gap:
    """An open interval ``(start, start + length)`` [s] without samples of ``source``."""

    source: str
    start: float
    length: float

    @property
    def end(self) -> float:
        return self.start + self.length


def find_gaps(t: np.ndarray, max_gap: float, source: str) -> list[Gap]:
    """The steps of the sorted times ``t`` longer than ``max_gap``, as gaps."""
    t = np.asarray(t, dtype=np.float64)
    dt = np.diff(t)
    return [Gap(source, float(t[i]), float(dt[i])) for i in np.flatnonzero(dt > max_gap)]


def grid_pieces(start: float, end: float, rate: float, gaps: list[Gap]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Grid times ``k / rate`` in ``[start, end]``, cut at the gaps: the pieces, and the pieces dropped.

    A grid time strictly inside a gap is left out; the times between two gaps form a piece. Pieces
    of fewer than two points cannot be a trial: they are returned separately (second list).
    """
    k0, k1 = int(np.ceil(start * rate - _EPS * rate)), int(np.floor(end * rate + _EPS * rate))
    t = np.arange(k0, k1 + 1) / rate
    cut = np.zeros(len(t), dtype=bool)  # True where a grid point lies inside a gap
    piece = np.zeros(len(t), dtype=np.int64)  # gaps crossed before each grid point
    for g in gaps:
        cut |= (t > g.start + _EPS) & (t < g.end - _EPS)
        piece += t >= g.end - _EPS
    kept, dropped = [], []
    for p in np.unique(piece[~cut]):
        ts = t[~cut & (piece == p)]
        (kept if len(ts) >= 2 else dropped).append(ts)
    return kept, dropped


def interpolate_states(t: np.ndarray, pos: np.ndarray, quat: np.ndarray, vel: np.ndarray,
                       tq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n, 3) and velocities (n, k) linearly, quaternions (n, 4) xyzw by slerp, at ``tq``.

    ``t`` strictly increasing, ``tq`` within ``[t[0], t[-1]]``. The quaternions returned keep one
    sign along the series (each within 90 degrees of the one before in 4-D), the first with w >= 0.
    """
    from scipy.spatial.transform import Rotation, Slerp

    t, tq = np.asarray(t, dtype=np.float64), np.asarray(tq, dtype=np.float64)
    pos_q = np.stack([np.interp(tq, t, pos[:, j]) for j in range(pos.shape[1])], axis=1)
    vel_q = np.stack([np.interp(tq, t, vel[:, j]) for j in range(vel.shape[1])], axis=1)
    if len(t) == 1:
        q = np.repeat(np.asarray(quat, dtype=np.float64)[:1], len(tq), axis=0)
    else:
        q = Slerp(t, Rotation.from_quat(quat))(np.clip(tq, t[0], t[-1])).as_quat()
    return pos_q, continuous_sign(q), vel_q


def continuous_sign(q: np.ndarray) -> np.ndarray:
    """Quaternions (n, 4) xyzw with signs flipped so that neighbours agree (the first with w >= 0)."""
    q = np.array(q, dtype=np.float64)
    if len(q) == 0:
        return q
    flip = np.r_[q[0, 3] < 0, np.einsum("ij,ij->i", q[1:], q[:-1]) < 0]
    sign = np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def hold(t: np.ndarray, values: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Zero-order hold: at each ``tq``, the last row of ``values`` with ``t <= tq`` (``tq >= t[0]``)."""
    i = np.searchsorted(np.asarray(t, dtype=np.float64), np.asarray(tq, dtype=np.float64) + _EPS, side="right") - 1
    return np.asarray(values)[np.clip(i, 0, None)]
