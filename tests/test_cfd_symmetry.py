"""Mirror images of wrench-table rows, and hull_drag compared with / fit to a table."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from corl_warp import model_from_effects
from corl_warp.cfd.calibrate import compare_components, fit_hull_drag
from corl_warp.cfd.drag_errors import model_wrench
from corl_warp.cfd.hull import Hull, hull_from_vehicle
from corl_warp.cfd.sample import sample_velocities
from corl_warp.cfd.symmetry import mirror_axes, mirror_table

COLS = ["Fx", "Fy", "Fz", "Mx", "My", "Mz"]


def _table(model, nu):
    w, _ = model_wrench(model, nu)
    df = pd.DataFrame(nu, columns=list("uvwpqr"))
    df[COLS] = w
    df["case"] = [f"c{i}" for i in range(len(nu))]
    return df


def test_reference_hull_is_symmetric_in_three_planes_and_a_shifted_one_is_not(vehicle):
    hull = hull_from_vehicle(vehicle)
    assert mirror_axes(hull) == (0, 1, 2)
    moved = Hull(hull.vertices + np.array([0.0, 0.03, 0.0]), hull.faces, "shifted")
    assert mirror_axes(moved) == (0, 2)


def test_mirrored_rows_are_the_model_at_the_mirrored_velocities(vehicle):
    """hull_drag on the (symmetric) reference hull is an independent check of the pseudovector rules."""
    model = model_from_effects(["hull_drag"], vehicle=vehicle)
    df = _table(model, sample_velocities("coupled", 40, seed=3))
    m = mirror_table(df, (0, 1, 2))
    assert len(m) == 8 * len(df) and m["case"].is_unique
    w, _ = model_wrench(model, m[list("uvwpqr")].to_numpy())
    scale = np.abs(df[COLS].to_numpy()).max(axis=0)
    np.testing.assert_allclose(m[COLS].to_numpy() / scale, w / scale, atol=2e-5)
    # a pure surge mirrored in y or z is itself: one row, the mean of the images (no side force)
    surge = _table(model, np.array([[0.7, 0, 0, 0, 0, 0.0]]))
    surge.loc[0, "Fy"] = 0.3  # a mesh asymmetry
    m = mirror_table(surge, (0, 1, 2))
    assert len(m) == 2 and sorted(m["u"]) == [-0.7, 0.7]
    assert m.loc[0, "Fy"] == 0.0 and m.loc[0, "Fx"] == surge.loc[0, "Fx"]
    spin = mirror_table(_table(model, np.array([[0, 0, 0, 0.4, -0.2, 0.9]])), (0, 1, 2))
    assert len(spin) == 4 and np.all(spin[["Fx", "Fy", "Fz"]].to_numpy() == 0.0)  # F = -F through the COM


def test_fit_recovers_known_coefficients(vehicle):
    truth = {"cp": 0.45, "cb": 0.2, "cf": 0.012, "k_pot": 0.5}
    model = model_from_effects([("hull_drag", truth)], vehicle=vehicle)
    nu = np.vstack([sample_velocities(k, 30, seed=s) for s, k in enumerate(("linear", "angular", "coupled"))])
    df = _table(model, nu)
    fit = fit_hull_drag(df, vehicle)
    for k, v in truth.items():
        assert fit[k] == pytest.approx(v, rel=2e-3, abs=1e-5)
    assert fit["fit_rms"] < 1e-4 < fit["default_rms"]
    cmp = compare_components(df, model_from_effects(["hull_drag"], vehicle=vehicle)).set_index("component")
    assert cmp.loc["Fx", "ratio"] > 1.5  # the default coefficients are stronger than these
