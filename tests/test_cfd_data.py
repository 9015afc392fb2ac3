"""The shipped OpenFOAM data set (corl_warp/assets/data/cfd): its size, provenance and physics."""

import json

import numpy as np
import pandas as pd
import pytest

from corl_warp.assets import resolve_asset

CFD = resolve_asset("assets/data/cfd/linear/wrench_table.parquet").parents[1]


@pytest.mark.parametrize("kind,n", [("linear", 150), ("angular", 80), ("coupled", 40)])
def test_size_and_provenance(kind, n):
    t = pd.read_parquet(CFD / kind / "wrench_table.parquet")
    prov = json.loads((CFD / kind / "provenance.json").read_text())
    assert len(t) >= n and t["case"].is_unique and prov["cases_finished"] == len(t)
    assert prov["openfoam"].startswith("v") and prov["mesh"]["cells"] > 10_000 and prov["cpu_s_per_case"]["median"] > 0
    assert set(t["kind"]) == {kind} and np.isfinite(t[["Fx", "Fy", "Fz", "Mx", "My", "Mz"]].to_numpy()).all()
    assert (t["iterations"] > 0).all() and t["converged"].mean() >= 0.85


def test_drag_opposes_the_motion():
    """Dissipation: a hull moving through still water feels a force against its velocity (linear cases)
    and a moment against its rotation (angular cases): F . v < 0 and M . w < 0 in every case."""
    lin = pd.read_parquet(CFD / "linear" / "wrench_table.parquet")
    power = np.einsum("ij,ij->i", lin[["Fx", "Fy", "Fz"]].to_numpy(), lin[["u", "v", "w"]].to_numpy())
    assert (power < 0).all()
    ang = pd.read_parquet(CFD / "angular" / "wrench_table.parquet")
    power = np.einsum("ij,ij->i", ang[["Mx", "My", "Mz"]].to_numpy(), ang[["p", "q", "r"]].to_numpy())
    assert (power < 0).all()


def test_drag_grows_about_quadratically():
    """Quadratic drag: the least-squares slope of log |F| on log |v| over the linear cases (above 0.2 m/s)
    lies between 1.5 and 2.5 (2 for a pure quadratic law; the plan's spread of directions widens it)."""
    lin = pd.read_parquet(CFD / "linear" / "wrench_table.parquet")
    v = np.linalg.norm(lin[["u", "v", "w"]].to_numpy(), axis=1)
    f = np.linalg.norm(lin[["Fx", "Fy", "Fz"]].to_numpy(), axis=1)
    keep = v > 0.2
    slope = np.polyfit(np.log(v[keep]), np.log(f[keep]), 1)[0]
    assert 1.5 < slope < 2.5
