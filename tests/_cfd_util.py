"""Shared settings of the OpenFOAM tests: a coarse mesh (about 4k cells) and short runs."""

from __future__ import annotations

import pytest

from corl_warp.cfd.case import SolverSettings
from corl_warp.cfd.mesh import MeshSpec

# Level 3 on a 12-cell background: 58 mm cells on the hull, ~3,800 cells; ~2-3 CPU s per case.
SPEC = MeshSpec(level=3, background=12)
SOLVER = SolverSettings(iterations=120, average=40, timeout=300.0)
CLI_ARGS = ["--background", "12", "--level", "3", "--iterations", "120", "--average", "40"]


def openfoam_or_skip():
    from corl_warp.cfd.foam import OpenFOAMNotFound, find_openfoam

    try:
        return find_openfoam()
    except OpenFOAMNotFound as e:
        pytest.skip(f"OpenFOAM is not installed here ({e})")
