"""`corl-warp cfd sample` and `drag-errors`: deterministic, resumable tables; the error table."""

import numpy as np
import pytest
import pandas as pd

from corl_warp import model_from_effects
from corl_warp.cfd.drag_errors import drag_errors
from corl_warp.cfd.sample import sample_velocities, sample_wrench_table
from corl_warp.cli import main
from corl_warp.io.tables import read_wrench_table


def test_kinds_and_ranges():
    lin = sample_velocities("linear", 500, seed=1)
    ang = sample_velocities("angular", 500, seed=1)
    cpl = sample_velocities("coupled", 500, seed=1)
    assert np.all(lin[:, 3:] == 0) and np.abs(lin[:, :3]).max() <= 1.0
    assert np.all(ang[:, :3] == 0) and np.abs(ang[:, 3:]).max() <= 1.5
    assert np.all(cpl != 0) and np.abs(ang[:, 3:]).max() > 1.4
    np.testing.assert_array_equal(lin, sample_velocities("linear", 500, seed=1))


def test_sampling_is_deterministic_and_resumes(tmp_path):
    model = model_from_effects(["hull_drag"])
    whole = sample_wrench_table(model, "coupled", 700, tmp_path / "a.csv", seed=3, chunk=200, progress=False)
    out = tmp_path / "b.csv"
    assert sample_wrench_table(model, "coupled", 700, out, seed=3, chunk=200, progress=False, max_chunks=2) is None
    assert not out.exists() and (tmp_path / "b.csv.partial.npz").is_file()  # nothing half-written
    resumed = sample_wrench_table(model, "coupled", 700, out, seed=3, chunk=200, progress=False)
    assert not (tmp_path / "b.csv.partial.npz").exists()
    cols = ["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
    np.testing.assert_array_equal(resumed[cols].to_numpy(), whole[cols].to_numpy())
    t = read_wrench_table(out)
    assert set(t["kind"]) == {"coupled"} and len(t) == 700


def test_drag_errors_of_the_true_model_are_zero_and_of_another_are_not(tmp_path, capsys):
    model = model_from_effects(["hull_drag"])
    table = sample_wrench_table(model, "coupled", 300, tmp_path / "c.csv", seed=4, progress=False)
    res = drag_errors(table, {"truth": model, "box": model_from_effects(["inertia_box"])})
    t = res.table.set_index(["model", "load"])
    assert t.loc[("truth", "force N"), "rmse_all"] < 1e-3
    assert t.loc[("box", "force N"), "rmse_all"] > 5.0
    # RMSE >= MAE, and the low-speed subset has lower errors for a quadratic-ish mismatch
    assert np.all(t.rmse_all >= t.mae_all - 1e-12)
    assert t.loc[("box", "force N"), "rmse_low75"] < t.loc[("box", "force N"), "rmse_all"]
    # by hand: the force error norm of the box model on row 0
    from corl_warp import Simulator

    w = Simulator(model_from_effects(["inertia_box"]), num_worlds=300, device="cpu", check_every=0).hydro_wrench(
        table[["u", "v", "w", "p", "q", "r"]].to_numpy())
    e = np.linalg.norm(w[:, :3] - table[["Fx", "Fy", "Fz"]].to_numpy(), axis=1)
    np.testing.assert_allclose(t.loc[("box", "force N"), "rmse_all"], np.sqrt(np.mean(e ** 2)), rtol=1e-9)
    np.testing.assert_allclose(t.loc[("box", "force N"), "mae_all"], e.mean(), rtol=1e-9)


def test_drag_errors_cli_writes_csv_markdown_png(tmp_path):
    model = model_from_effects(["hull_drag"])
    sample_wrench_table(model, "coupled", 200, tmp_path / "c.csv", seed=5, progress=False)
    assert main(["drag-errors", "--table", str(tmp_path / "c.csv"), "--model", "assets/models/box.toml",
                 "--model", "assets/models/hull_drag.toml", "--out", str(tmp_path / "de")]) == 0
    assert (tmp_path / "de" / "drag_errors.png").stat().st_size > 10_000
    md = (tmp_path / "de" / "drag_errors.md").read_text()
    assert "| box | force N |" in md and "box / hull_drag, force" in md
    assert len(pd.read_csv(tmp_path / "de" / "drag_errors.csv")) == 4


def test_rmse_ratio_interval():
    """Paired bootstrap of RMSE(a) / RMSE(b): exact where the ratio is the same on every row, and equal to
    a plain loop over resamples (same generator) otherwise; a real difference excludes 1, none does not."""
    from corl_warp.cfd.drag_errors import rmse_ratio_interval

    rng = np.random.default_rng(3)
    b = rng.uniform(1.0, 3.0, 200)
    lo, hi = rmse_ratio_interval(0.5 * b, b)
    assert lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    a = b * rng.uniform(0.4, 0.8, 200)  # clearly lower
    lo, hi = rmse_ratio_interval(a, b, replicates=500, seed=7)
    idx = np.random.default_rng(7).integers(0, 200, size=(500, 200))
    ref = [np.sqrt(np.mean(a[i] ** 2) / np.mean(b[i] ** 2)) for i in idx]
    assert (lo, hi) == pytest.approx(tuple(np.percentile(ref, [2.5, 97.5])), rel=1e-12)
    assert hi < 1.0
    c = b[rng.permutation(200)]  # same distribution, different rows: no real difference
    lo, hi = rmse_ratio_interval(c, b)
    assert lo < 1.0 < hi
