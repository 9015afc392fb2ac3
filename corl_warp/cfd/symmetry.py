"""Mirror symmetry of the hull: more wrench-table rows from the same CFD cases.

If the hull (relative to the COM) is its own mirror image in the plane normal to body axis i,
the flow at the mirrored velocity is the mirrored flow. With S = diag(s), s_i = -1 for each
mirrored axis and +1 otherwise, and d = det S:

    (u, v, w)' = S (u, v, w)      (p, q, r)' = d S (p, q, r)      (angular velocity: a pseudovector)
    F' = S F                      M' = d S M                      (moment: a pseudovector)

A hull symmetric about x = 0, y = 0 and z = 0 turns each case into 8 rows. The mirrored rows are
exact for the physics; the CFD mesh itself is not exactly symmetric, so the mirrored wrench of a
case differs from a solved mirrored case by the mesh asymmetry (see docs/cfd.md).
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS
from .hull import Hull

__all__ = ["mirror_axes", "mirror_table"]

_STD = [f"{c}_std" for c in WRENCH_COLUMNS]


def mirror_axes(hull: Hull, tol: float = 1e-6) -> tuple[int, ...]:
    """Body axes (0 = x, 1 = y, 2 = z) whose normal plane through the COM maps the hull's points onto
    themselves within ``tol`` [m]."""
    from scipy.spatial import cKDTree

    tree = cKDTree(hull.vertices)
    out = []
    for ax in range(3):
        q = hull.vertices.copy()
        q[:, ax] *= -1.0
        if tree.query(q)[0].max() <= tol:
            out.append(ax)
    return tuple(out)


def mirror_table(df: pd.DataFrame, axes: tuple[int, ...]) -> pd.DataFrame:
    """``df`` plus its images in every combination of the mirror planes ``axes``.

    The ``case`` of an image gets a suffix naming the mirrored axes (``~x``, ``~yz``, ...);
    ``*_std`` columns are kept as magnitudes. Rows that land on the same velocity (a pure surge and
    its image in y = 0, a pure rotation and its image through the COM) become one row with their
    mean wrench: the symmetric part of the solution (e.g. a side force of exactly 0 in pure surge),
    which removes the mesh's small asymmetry from those rows.
    """
    if any(a not in (0, 1, 2) for a in axes):
        raise InputError(f"mirror axes must be among 0, 1, 2 (x, y, z), got {axes}")
    missing = [c for c in (*VELOCITY_COLUMNS, *WRENCH_COLUMNS) if c not in df.columns]
    if missing:
        raise InputError(f"mirror_table: missing column(s) {', '.join(missing)}")
    parts = [df.assign(mirror="")]
    for k in range(1, len(axes) + 1):
        for combo in itertools.combinations(sorted(axes), k):
            s = np.ones(3)
            s[list(combo)] = -1.0
            d = float(np.prod(s))
            img = df.copy()
            for group, sign in ((("u", "v", "w"), s), (("p", "q", "r"), d * s), (("Fx", "Fy", "Fz"), s),
                                (("Mx", "My", "Mz"), d * s)):
                for c, g in zip(group, sign):
                    img[c] = df[c] * g
            for c in _STD:  # a std is a magnitude
                if c in img.columns:
                    img[c] = df[c].abs()
            tag = "~" + "".join("xyz"[a] for a in combo)
            if "case" in img.columns:
                img["case"] = img["case"].astype(str) + tag
            parts.append(img.assign(mirror=tag))
    out = pd.concat(parts, ignore_index=True)
    key = np.round(out[list(VELOCITY_COLUMNS)].to_numpy(np.float64), 12)
    _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
    group = group.reshape(-1)
    # rows at the same velocity (a case and its images that coincide with it): their mean wrench
    for c in [*WRENCH_COLUMNS, *(x for x in _STD if x in out.columns)]:
        out[c] = pd.Series(out[c].to_numpy(np.float64)).groupby(group).transform("mean").to_numpy()
    return out.iloc[np.sort(first)].reset_index(drop=True)
