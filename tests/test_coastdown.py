"""Coast-down system ID against the numpy reference data of tests/_coastdown_ref.py."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

import _coastdown_ref as ref
from corl_warp.errors import InputError
from corl_warp.sysid.coastdown import (AXES, detect_coast, fit_coastdown, model_toml, rk4_coast,
                                       write_model_toml)
from corl_warp.assets import REFERENCE_VEHICLE

REL_TOL = 0.05  # recovered linear coefficients within 5 % of the truth
Z_MAX = 5.0  # ... and within 5 standard errors (errors are calibrated when v0 is fitted)
BIAS_TOL = 0.1  # [N] buoyancy bias
RK4_TOL = 1e-7  # [m/s] RK4 vs the exact solution at 50 Hz
CROSS_TOL = 0.20  # linear-vs-quadratic drag error that defines the crossover speed
LOW_SPEED_ABS = 0.05  # below the crossover: |drag error| < this fraction of the top-speed drag


@pytest.fixture(scope="module")
def usd():
    return REFERENCE_VEHICLE


@pytest.fixture(scope="module")
def linear_logs(tmp_path_factory):
    return ref.make_logs(tmp_path_factory.mktemp("linear"), model="linear", seed=1)


@pytest.fixture(scope="module")
def linear_fit(linear_logs, usd):
    return fit_coastdown(linear_logs, usd)


@pytest.fixture(scope="module")
def quadratic_logs(tmp_path_factory):
    return ref.make_logs(tmp_path_factory.mktemp("quadratic"), model="quadratic", seed=2)


@pytest.fixture(scope="module")
def quadratic_fit(quadratic_logs, usd):
    return fit_coastdown(quadratic_logs, usd)


def test_rk4_matches_exact_solution():
    t = np.arange(0, 400) * 0.02
    t_irregular = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.005, 0.09, 150)])  # 10 to 200 Hz
    m, dp, dn, b = 25.9, 20.0, 24.0, 2.0
    for tt in (t, t_irregular):
        for v0 in (0.8, -0.8):  # -0.8: the bias pushes it through zero onto d_pos
            pred = rk4_coast(tt[None], np.array([v0]), dp, dn, m, bias=b)[0, 0]
            np.testing.assert_allclose(pred, ref.linear_coast(tt, v0, dp, dn, m, b), rtol=0, atol=RK4_TOL)


def test_recovers_linear_model(linear_fit):
    r = linear_fit
    for est, se, true in ((r.d_pos, r.d_pos_se, ref.TRUE_D_POS), (r.d_neg, r.d_neg_se, ref.TRUE_D_NEG)):
        np.testing.assert_allclose(est, true, rtol=REL_TOL)
        assert np.all(np.abs(est - true) < Z_MAX * se), (est, true, se)
    assert not r.filled_pos.any() and not r.filled_neg.any()
    np.testing.assert_allclose(r.m_eff, ref.M_DIAG, rtol=1e-6)
    assert len(r.trials) == 3 * 20 + 3 * 10
    # every trial is reproduced to the noise level
    for f in r.trials:
        noise = ref.NOISE_VEL if f.axis < 3 else ref.NOISE_RATE
        assert f.rmse < 1.3 * noise, f


def test_buoyancy_bias_recovered(linear_fit):
    r = linear_fit
    assert abs(r.buoyancy_bias - ref.TRUE_BIAS) < BIAS_TOL
    assert abs(r.buoyancy_bias - ref.TRUE_BIAS) < Z_MAX * r.buoyancy_bias_se


def test_ignoring_bias_biases_heave(linear_logs, usd):
    heave = [p for p in linear_logs if p.stem.endswith("_w")]
    fit = fit_coastdown(heave, usd, fill=0.0)
    no_bias = fit_coastdown(heave, usd, fill=0.0, fit_bias=False)
    assert fit.filled_pos[[0, 1, 3, 4, 5]].all() and not fit.filled_pos[2]
    err = abs(fit.d_neg[2] / ref.TRUE_D_NEG[2] - 1)
    err_no_bias = abs(no_bias.d_neg[2] / ref.TRUE_D_NEG[2] - 1)
    assert err < 0.01 < err_no_bias
    assert no_bias.buoyancy_bias == 0.0


def test_fixed_initial_velocity_also_recovers(linear_logs, usd):
    r = fit_coastdown(linear_logs[:1], usd, fill=1.0, fit_v0=False)  # surge only, paper's literal protocol
    np.testing.assert_allclose([r.d_pos[0], r.d_neg[0]], [ref.TRUE_D_POS[0], ref.TRUE_D_NEG[0]], rtol=REL_TOL)


def test_detect_coast_segment_axis_direction():
    rng = np.random.default_rng(3)
    df = ref.simulate_trial(4, -1, 0.9, rng, trial="q-")  # pitch, negative
    seg = detect_coast(df, 0.08, source="mem")
    first_zero = int(np.flatnonzero((df.index > 30) & (df[[f"cmd{k}" for k in range(6)]].abs().max(axis=1) == 0))[0])
    assert seg.start_row == first_zero + 1
    assert (seg.axis, seg.direction, seg.trial) == (4, -1, "q-")
    assert seg.v0 == pytest.approx(-0.9, abs=0.02)
    # small commands inside the dead band still coast; with no dead band the drive never ends
    df.loc[first_zero:, "cmd3"] = 0.05
    assert detect_coast(df, 0.08, source="mem").start_row == seg.start_row
    with pytest.raises(InputError, match=r"mem: trial 'q-': row 1: coasting starts at rest"):
        detect_coast(df, 0.0, source="mem")


def test_missing_axes_error_or_fill(linear_logs, usd):
    surge = linear_logs[:1]
    with pytest.raises(InputError, match=r"no coast-down trials for v\+ \(sway\)"):
        fit_coastdown(surge, usd)
    r = fit_coastdown(surge, usd, fill=7.5)
    assert np.all(r.d_pos[1:] == 7.5) and np.all(np.isnan(r.d_neg_se[1:]))
    assert r.filled_neg[1:].all() and not r.filled_neg[0]
    assert "(filled)" in r.table()


def test_model_file(linear_fit, tmp_path):
    path = write_model_toml(linear_fit, tmp_path / "sub" / "linear.toml")
    doc = tomllib.loads(path.read_text())
    assert doc["vehicle"] == "assets/usd/reference_auv.usda"  # the packaged vehicle, by its user-facing name
    assert [e["name"] for e in doc["effect"]] == ["buoyancy", "linear_drag"]
    np.testing.assert_allclose(doc["effect"][1]["d_pos"], linear_fit.d_pos, rtol=1e-6)
    np.testing.assert_allclose(doc["effect"][1]["d_neg"], linear_fit.d_neg, rtol=1e-6)
    assert [p.name for p in path.parent.iterdir()] == ["linear.toml"]  # no temporary left
    from corl_warp.model import load_model

    model = load_model(path)
    assert model.effect_names == ["buoyancy", "linear_drag"]
    np.testing.assert_allclose(np.ravel(model.effect("linear_drag").values["d_neg"]), linear_fit.d_neg, rtol=1e-6)
    kept = tomllib.loads(model_toml(linear_fit, "v.usda", net_buoyancy=True))
    assert kept["effect"][2] == {"name": "net_buoyancy", "delta_B": pytest.approx(linear_fit.buoyancy_bias, rel=1e-6)}


def test_cli(linear_logs, tmp_path, capsys):
    from corl_warp.cli import main

    out = tmp_path / "linear.toml"
    assert main(["sysid", "coastdown", *map(str, linear_logs), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "buoyancy bias" in text and f"wrote {out}" in text
    assert sum(line.split()[0] in AXES for line in text.splitlines() if line.strip()) == 12
    assert tomllib.loads(out.read_text())["effect"][1]["name"] == "linear_drag"
    assert main(["sysid", "coastdown", str(linear_logs[0]), "--out", str(tmp_path / "x.toml")]) == 1
    assert "no coast-down trials for v+" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def crossover_speed(d: float, c: float, v_max: float, tol: float = CROSS_TOL) -> tuple[float, np.ndarray, np.ndarray]:
    """Speed above which the linear drag d v is off the quadratic c v^2 by more than ``tol``
    (relative to the true drag), searched above the speed where the two agree."""
    v = np.linspace(v_max / 2000, v_max, 4000)
    err = np.abs(d * v - c * v * v) / (c * v * v)
    above = (v > v[np.argmin(err)]) & (err > tol)
    return (float(v[above][0]) if above.any() else np.inf), v, err


def test_linear_fit_of_quadratic_drag_has_a_crossover(quadratic_fit):
    r = quadratic_fit
    assert abs(r.buoyancy_bias) < BIAS_TOL  # no bias in these data
    report = []
    for i in range(6):
        for sign, d in ((+1, r.d_pos[i]), (-1, r.d_neg[i])):
            trials = [f for f in r.trials if f.axis == i and f.direction == sign]
            v_max = max(abs(f.v0) for f in trials)  # the data span 0 (at rest) .. v_max
            c = ref.QUAD_C[i]
            v_x, v, err = crossover_speed(d, c, v_max)
            report.append(f"{AXES[i]}{'+' if sign > 0 else '-'} {v_x:.3f}")
            assert 0.05 < v_x < v_max
            beyond = v > v_x
            assert np.all(np.diff(err[beyond]) > 0) and err[-1] > 0.5  # increasingly wrong above it
            force_err = np.abs(d * v - c * v * v)
            assert force_err[~beyond].max() < LOW_SPEED_ABS * c * v_max ** 2  # accurate at low speed
            # the fastest trials are reproduced worst
            by_speed = sorted(trials, key=lambda f: abs(f.v0))
            assert np.mean([f.rmse for f in by_speed[-2:]]) > 1.3 * np.mean([f.rmse for f in by_speed[:2]])
    print("crossover speeds [m/s, rad/s] at", CROSS_TOL, "drag error:", ", ".join(report))


def test_trial_id_names_the_excited_axis():
    """A sway coast-down whose roll rate (rad/s) exceeds its sway speed (m/s) is still a sway trial
    when its id says so ("v+0", as `corl-warp trials coastdown` names them)."""
    import pandas as pd

    from corl_warp.sysid.coastdown import detect_coast

    n = 30
    t = np.arange(n) * 0.02
    df = pd.DataFrame({"trial": "v+0", "t": t, "x": 0.0, "y": 0.0, "z": 0.0, "qx": 0.0, "qy": 0.0, "qz": 0.0,
                       "qw": 1.0, "u": 0.0, "v": 0.4 * np.exp(-t), "w": 0.0, "p": 0.6 * np.exp(-t), "q": 0.0,
                       "r": 0.0, **{f"cmd{k}": 0.0 for k in range(6)}})
    assert detect_coast(df).axis == 1
    assert detect_coast(df.assign(trial="7")).axis == 3  # unnamed: the largest component
