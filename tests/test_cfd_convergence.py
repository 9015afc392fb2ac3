"""Mesh study: the Richardson estimate against an analytic sequence, and `corl-warp cfd convergence`."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from corl_warp.cfd.convergence import richardson
from corl_warp.cli import main

from _cfd_util import openfoam_or_skip


@pytest.mark.parametrize("p", [1.0, 1.6, 2.0])
def test_richardson_recovers_order_and_limit(p):
    h = 0.1 / 2.0 ** np.arange(3)  # r = 2
    f = 3.0 + 0.8 * h ** p  # f(h) = f_inf + C h^p
    r = richardson(f)
    assert r["order_observed"] and r["order"] == pytest.approx(p, rel=1e-9)
    assert r["extrapolated"] == pytest.approx(3.0, rel=1e-12)
    np.testing.assert_allclose(r["errors"], (f - 3.0) / 3.0, rtol=1e-9)
    # Roache's GCI of the finest level: 1.25 |f3 - f2| / |f3| / (2^p - 1)
    assert r["gci"] == pytest.approx(1.25 * abs(f[2] - f[1]) / f[2] / (2 ** p - 1))


def test_richardson_oscillating_two_levels_and_bad_input():
    r = richardson([1.0, 1.2, 1.1])
    assert math.isnan(r["order"]) and math.isnan(r["extrapolated"]) and "oscillatory" in r["note"]
    two = richardson([10.0, 7.0])  # order 2 assumed: 7 + (7 - 10) / 3
    assert not two["order_observed"] and two["extrapolated"] == pytest.approx(6.0) and "assumed" in two["note"]
    from corl_warp.errors import InputError

    with pytest.raises(InputError):
        richardson([1.0])


def test_convergence_cli_two_coarse_levels(tmp_path, capsys):
    openfoam_or_skip()
    out = tmp_path / "study"
    rc = main(["cfd", "convergence", "--velocity", "0.6", "0", "0", "0", "0", "0", "--levels", "2", "3",
               "--background", "12", "--iterations", "80", "--average", "30", "--out", str(out),
               "--mesh-cache", str(tmp_path / "meshes")])
    assert rc == 0
    lv = pd.read_csv(out / "mesh_study_levels.csv")
    assert list(lv["level"]) == [2, 3] and lv["cells"].is_monotonic_increasing
    assert np.all(lv["Fx"] < 0)
    rich = pd.read_csv(out / "mesh_study_richardson.csv").set_index("component")
    fx = lv["Fx"].to_numpy()
    assert rich.loc["Fx", "extrapolated"] == pytest.approx(fx[1] + (fx[1] - fx[0]) / 3.0)
    assert "| level | cells |" in capsys.readouterr().out and (out / "mesh_study.md").is_file()
