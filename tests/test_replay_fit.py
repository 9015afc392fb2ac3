"""Replay, compare, fit and trial generation on synthetic logs made by the Simulator.

Truth models run through the Simulator with realistic sensor noise (5 mm, 5 mm/s, 3 mrad/s,
2 mrad); the fits must bring the coefficients back within REL_TOL or inside their 95%
interval. Data are generated with 4 physics substeps so that the simulator's own
(semi-implicit Euler) discretisation stays well below the tolerances.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pandas as pd
import pytest

from corl_warp.cli import main
from corl_warp.errors import InputError, SimulationDiverged
from corl_warp.model import load_model, model_from_effects
from corl_warp.sysid.compare import compare_models, crossover_speed, drag_curve, write_comparison
from corl_warp.sysid.fit import fit_model, parse_free, save_fit, sidecar_path
from corl_warp.sysid.replay import AXES, replay
from corl_warp.sysid.trials import REALISTIC_NOISE, coastdown_trials, excitation_trials, write_trials

REL_TOL = 0.05  # recovered coefficients within 5 % (or inside their 95 % interval)
CURRENT_TOL = 0.05  # current components within 5 % of |v_c|
NOISE = np.r_[[REALISTIC_NOISE["velocity"]] * 3, [REALISTIC_NOISE["rate"]] * 3]  # [m/s, rad/s]
ONE_STEP_BAND = (1.2, 1.6)  # one-step RMSE / noise: start and end noise, sqrt(2) ~ 1.41
EXACT_TOL = 1e-5  # [m/s, rad/s] noise-free replay of the generating model
CROSS_TOL = 0.20  # relative drag error defining the crossover speed
LOW_SPEED_ABS = 0.05  # below the crossover: |drag error| < this fraction of the top-speed drag
SUBSTEPS = 4

D = [20.0, 35.0, 65.0, 1.5, 3.0, 2.5]
C = [40.0, 70.0, 140.0, 1.0, 2.5, 3.0]
M_A = [8.0, 15.0, 25.0, 0.2, 0.5, 0.5]
DELTA_B = 3.0
V_C = [0.2, -0.1, 0.05]
TRUTH = {"linear_drag.d": D, "quadratic_drag.c": C, "added_mass.m_a": M_A, "net_buoyancy.delta_B": [DELTA_B],
         "current.v_c": V_C}
LINEAR = [("linear_drag", {"d": D}), ("quadratic_drag", {"c": C}), ("added_mass", {"m_a": M_A}),
          ("net_buoyancy", {"delta_B": DELTA_B})]


def toml(effects: list[tuple[str, dict]]) -> str:
    out = ['vehicle = "assets/usd/reference_auv.usda"']
    for name, values in effects:
        out += ["", "[[effect]]", f'name = "{name}"'] + [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    return "\n".join(out) + "\n"


@pytest.fixture(scope="module")
def truth():
    return model_from_effects(["buoyancy", *LINEAR, ("current", {"v_c": V_C})])


@pytest.fixture(scope="module")
def data(truth, tmp_path_factory):
    """Excitation logs (steps and multisines, coasting segments) with noise and without (same trajectories)."""
    d = tmp_path_factory.mktemp("excitation")
    kw = dict(n_trials=4, duration=30.0, kind="mixed", seed=3, substeps=SUBSTEPS)
    noisy = write_trials(excitation_trials(truth, noise="realistic", **kw), d / "noisy")[0]
    clean = write_trials(excitation_trials(truth, noise="none", **kw), d / "clean")[0]
    return noisy, clean


def within(est, se, true, scale=None) -> bool:
    scale = abs(true) if scale is None else scale
    return abs(est - true) <= REL_TOL * scale or abs(est - true) <= 1.96 * se


def report(fit) -> dict[str, float]:
    out = {}
    for p in fit.params:
        vals = TRUTH[f"{p.effect}.{p.param}"]
        out[p.name] = 100 * (p.value - vals[p.index[0] if p.index else 0]) / vals[p.index[0] if p.index else 0]
    return out


# --------------------------------------------------------------------------- fits

def test_linear_effects_recovered(data):
    start = model_from_effects(["buoyancy", ("current", {"v_c": V_C})])
    fit = fit_model(start, [data[0]], ["linear_drag", "quadratic_drag", "added_mass", "net_buoyancy"])
    assert fit.method == "weak-form linear least squares" and not fit.collinear and fit.condition_number < 100
    for p in fit.params:
        true = TRUTH[f"{p.effect}.{p.param}"][p.index[0] if p.index else 0]
        assert p.identifiable and np.isfinite(p.se) and p.ci_low < p.value < p.ci_high
        assert within(p.value, p.se, true), (p.name, p.value, true, p.se)
    print("linear recovery errors [%]:", {k: round(v, 2) for k, v in report(fit).items()})
    np.testing.assert_allclose(fit.values("quadratic_drag", "c"), C, rtol=REL_TOL)


def test_current_recovered_by_multiple_shooting(data):
    start = model_from_effects(["buoyancy", *LINEAR])  # the model lacks the current: --free adds it
    fit = fit_model(start, [data[0]], ["current"], horizon=2.0, substeps=SUBSTEPS)
    assert fit.method == "multiple-shooting nonlinear least squares"
    assert fit.model.effect_names[-1] == "current"
    norm = float(np.linalg.norm(V_C))
    for p in fit.params:
        assert within(p.value, p.se, V_C[p.index[0]], scale=CURRENT_TOL / REL_TOL * norm), (p.name, p.value)
    print("current recovery errors [% of |v_c|]:",
          {p.name: round(100 * (p.value - V_C[p.index[0]]) / norm, 2) for p in fit.params})


def test_thruster_and_cob_effects_recovered_jointly():
    lag, k_rev, dr = 0.15, 0.8, [0.004, -0.002, 0.0]
    base = ["buoyancy", *LINEAR]
    truth = model_from_effects([*base, ("thruster_lag", {"tau_lag": lag}), ("thruster_asymmetry", {"k_rev": k_rev}),
                                ("cob_offset", {"delta_r": dr})])
    df = excitation_trials(truth, 2, 30.0, kind="mixed", seed=4, substeps=SUBSTEPS)["excitation"]
    fit = fit_model(model_from_effects(base), [df], ["thruster_lag", "thruster_asymmetry", "cob_offset"],
                    substeps=SUBSTEPS)
    assert [p.name for p in fit.params][:2] == ["thruster_lag.tau_lag", "thruster_asymmetry.k_rev"]
    assert within(fit.params[0].value, fit.params[0].se, lag) and within(fit.params[1].value, fit.params[1].se, k_rev)
    for p in fit.params[2:]:  # COB offset: within 5 % of its size
        assert within(p.value, p.se, dr[p.index[0]], scale=float(np.linalg.norm(dr))), p
    assert 0.8 < fit.rms < 1.5  # residuals at the noise level
    print("thruster/cob recovery:", {p.name: round(p.value, 5) for p in fit.params})


def test_cob_offset_and_reverse_factor_by_the_weak_form_alone():
    """Both are linear in their coefficients: without a nonlinear effect free, the weak form fits them."""
    k_rev, dr = 0.8, [0.004, -0.002, 0.0]
    base = ["buoyancy", *LINEAR]
    truth = model_from_effects([*base, ("thruster_asymmetry", {"k_rev": k_rev}), ("cob_offset", {"delta_r": dr})])
    df = excitation_trials(truth, 2, 30.0, kind="mixed", seed=4, substeps=SUBSTEPS)["excitation"]
    fit = fit_model(model_from_effects(base), [df], ["thruster_asymmetry", "cob_offset"])
    assert fit.method == "weak-form linear least squares"
    assert fit.params[0].name == "thruster_asymmetry.k_rev" and within(fit.params[0].value, fit.params[0].se, k_rev)
    for p in fit.params[1:]:  # COB offset: within 5 % of its size
        assert p.identifiable and within(p.value, p.se, dr[p.index[0]], scale=float(np.linalg.norm(dr))), p
    print("weak-form thruster/cob recovery:", {p.name: round(p.value, 5) for p in fit.params})


def test_parse_free_and_unknown_effects():
    assert parse_free(["linear_drag,current.v_c", "linear_drag.d"]) == [("linear_drag", "d"), ("current", "v_c")]
    with pytest.raises(InputError, match="effect 'buoyancy' cannot be fitted"):
        parse_free(["buoyancy"])
    with pytest.raises(InputError, match="no fittable parameter 'x'"):
        parse_free(["current.x"])
    with pytest.raises(InputError, match="exclude each other"):
        parse_free(["linear_drag.d", "linear_drag.d_pos"])


def test_coastdown_only_data_flag_added_mass(tmp_path):
    """diagnosis.md failure mode 4: unforced coasting leaves added mass and drag confounded."""
    truth = model_from_effects([("buoyancy", {"cob": [0, 0, 0]}), ("linear_drag", {"d": D}),
                                ("added_mass", {"m_a": M_A})])
    logs = coastdown_trials(truth, "uvwpqr", 2, substeps=SUBSTEPS)
    coasting = []
    for df in logs.values():
        cmds = df[[f"cmd{j}" for j in range(6)]].abs().max(axis=1)
        coasting.append(df[cmds == 0].reset_index(drop=True))
    fit = fit_model(model_from_effects([("buoyancy", {"cob": [0, 0, 0]})]), coasting, ["linear_drag", "added_mass"])
    flagged = {p.name for p in fit.params if not p.identifiable}
    assert flagged == {f"added_mass.m_a[{a}]" for a in AXES}
    assert "confounded" in " ".join(fit.warnings) and fit.collinear
    assert np.all(fit.values("added_mass", "m_a") == 0)  # kept at the input value, not reported
    # with the drive phases (known thrust) the same trials identify both
    fit2 = fit_model(model_from_effects([("buoyancy", {"cob": [0, 0, 0]})]), list(logs.values()),
                     ["linear_drag", "added_mass"])
    assert all(p.identifiable for p in fit2.params)
    np.testing.assert_allclose(fit2.values("added_mass", "m_a"), M_A, rtol=REL_TOL)


# --------------------------------------------------------------------------- replay and compare

def test_one_step_replay_is_at_noise_level(truth, data):
    r = replay(truth, [data[0]], "step", substeps=SUBSTEPS)
    ratio = np.array([r.velocity_rmse()[a] for a in AXES]) / NOISE
    assert np.all((ratio > ONE_STEP_BAND[0]) & (ratio < ONE_STEP_BAND[1])), ratio
    # noise-free: the generating model is reproduced exactly, for any horizon
    for h in (0.0, 1.0, None):
        r = replay(truth, [data[1]], h, substeps=SUBSTEPS)
        assert max(r.velocity_rmse().values()) < EXACT_TOL, (h, r.velocity_rmse())
    rows = r.rows
    assert {"u_pred", "du", "Fx_model", "Fx_res"} <= set(rows.columns)
    assert rows["start"].sum() == 4 and rows.loc[rows["start"], "u_pred"].isna().all()


def test_residual_wrench_of_the_true_model_is_unbiased(truth, data):
    """tau_res = M nu_dot + C terms - tau_model: for the truth only filter error and noise remain,
    far below the residual of a model without drag."""
    good = replay(truth, [data[1]], 1.0, substeps=SUBSTEPS, sg_window=9, sg_order=3)
    bad = replay(model_from_effects(["buoyancy", ("added_mass", {"m_a": M_A})]), [data[1]], 1.0, substeps=SUBSTEPS)
    res = good.rows[[f"{a}_res" for a in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]].to_numpy()
    scale = np.abs(good.rows[[f"{a}_model" for a in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")]].to_numpy()).mean(0)
    assert np.all(np.abs(np.median(res, axis=0)) < 0.02 * scale)
    for a in ("Fx", "Fy", "Fz", "Mx", "My", "Mz"):
        assert good.wrench_rmse()[a] < 0.25 * bad.wrench_rmse()[a]


def test_irregular_logs_are_resampled(truth, tmp_path):
    """Irregular rows (kept wherever a command changes): ZOH commands on a 0.01 s grid,
    predictions interpolated back to the log times."""
    df = excitation_trials(truth, 2, 20.0, kind="steps", noise="none", seed=3, dt=0.01, substeps=2)["excitation"]
    cmds = df[[f"cmd{j}" for j in range(6)]].to_numpy()
    change = np.r_[True, np.any(cmds[1:] != cmds[:-1], axis=1)]
    ends = np.r_[df.trial.to_numpy()[1:] != df.trial.to_numpy()[:-1], True]
    keep = change | ends | (np.random.default_rng(0).uniform(size=len(df)) < 0.3)
    irregular = df[keep].reset_index(drop=True)
    assert np.ptp(np.diff(irregular.t)) > 0.05
    r = replay(truth, [irregular], 1.0)
    assert (r.dt, r.substeps) == (0.01, 2)
    assert max(r.velocity_rmse().values()) < EXACT_TOL
    known = model_from_effects(["buoyancy", ("added_mass", {"m_a": M_A}), ("net_buoyancy", {"delta_B": DELTA_B}),
                                ("current", {"v_c": V_C})])
    fit = fit_model(known, [irregular], ["linear_drag", "quadratic_drag"])
    np.testing.assert_allclose(fit.values("linear_drag", "d"), D, rtol=REL_TOL)
    np.testing.assert_allclose(fit.values("quadratic_drag", "c"), C, rtol=REL_TOL)


def test_compare_ranks_the_true_model_first(truth, data, tmp_path):
    wrong = model_from_effects(["buoyancy", ("linear_drag", {"d": list(0.5 * np.array(D))}),
                                ("added_mass", {"m_a": M_A}), ("net_buoyancy", {"delta_B": DELTA_B}),
                                ("current", {"v_c": V_C})])
    comp = compare_models([data[0]], [truth, wrong], 1.0, names=["true", "wrong"], substeps=SUBSTEPS)
    m = comp.metrics()
    for a in AXES:
        assert m["true"]["velocity_rmse"][a] < 0.5 * m["wrong"]["velocity_rmse"][a]
    for a in ("Fx", "Fy", "Fz", "Mx", "My", "Mz"):
        assert m["true"]["wrench_rmse"][a] < m["wrong"]["wrench_rmse"][a]
    assert "true" in comp.table() and "wrong" in comp.table()
    files = write_comparison(comp, tmp_path / "cmp")
    assert sorted(p.name for p in (tmp_path / "cmp").iterdir()) == ["compare.json", "errors.png", "traces.png"]
    assert [p.read_bytes()[:4] for p in files if p.suffix == ".png"] == [b"\x89PNG"] * 2
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert doc["models"]["true"]["velocity_rmse"]["u"] == pytest.approx(m["true"]["velocity_rmse"]["u"])


def test_compare_and_fit_cli(truth, data, tmp_path, capsys):
    (tmp_path / "true.toml").write_text(toml([("buoyancy", {}), *LINEAR, ("current", {"v_c": V_C})]))
    (tmp_path / "start.toml").write_text(toml([("buoyancy", {}), ("current", {"v_c": V_C})]))
    out = tmp_path / "fit" / "fitted.toml"
    assert main(["fit", str(data[0]), "--model", str(tmp_path / "start.toml"), "--free", "linear_drag,quadratic_drag",
                 "--free", "added_mass", "--free", "net_buoyancy", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "linear_drag.d[u]" in text and "95% CI" in text and f"wrote {out}" in text
    fitted = load_model(out)
    assert fitted.effect_names == ["buoyancy", "current", "linear_drag", "quadratic_drag", "added_mass",
                                   "net_buoyancy"]
    side = json.loads(sidecar_path(out).read_text())
    assert side["model"] == "fitted.toml" and len(side["params"]) == 19
    p = next(p for p in side["params"] if p["name"] == "added_mass.m_a[w]")
    assert p["ci95"][0] < p["value"] < p["ci95"][1] and abs(p["value"] / M_A[2] - 1) < REL_TOL
    assert sorted(x.name for x in out.parent.iterdir()) == ["fitted.fit.json", "fitted.toml"]

    cmp = tmp_path / "cmp"
    assert main(["compare", str(data[0]), "--model", str(tmp_path / "true.toml"), "--model", str(out),
                 "--model", str(tmp_path / "start.toml"), "--horizon", "1", "--out", str(cmp),
                 "--substeps", str(SUBSTEPS)]) == 0
    text = capsys.readouterr().out
    assert "velocity RMSE" in text and "wrote" in text
    doc = json.loads((cmp / "compare.json").read_text())["models"]
    assert doc["fitted"]["velocity_rmse"]["u"] < 1.2 * doc["true"]["velocity_rmse"]["u"]
    assert doc["start"]["velocity_rmse"]["u"] > 10 * doc["true"]["velocity_rmse"]["u"]


# --------------------------------------------------------------------------- bad input, atomic output

def test_bad_logs_give_clear_errors(truth, data, tmp_path, capsys):
    df = pd.read_csv(data[1])
    bad = tmp_path / "no_r.csv"
    df.drop(columns=["r"]).to_csv(bad, index=False)
    with pytest.raises(InputError, match=r"no_r.csv: missing column 'r'"):
        replay(truth, [bad])
    with pytest.raises(InputError, match=r"missing column 'r'"):
        fit_model(truth, [bad], ["linear_drag"])
    five = tmp_path / "five.csv"
    df.drop(columns=["cmd5"]).to_csv(five, index=False)
    with pytest.raises(InputError, match=r"five.csv: the log has 5 command columns .* has 6 thrusters"):
        replay(truth, [five])
    back = tmp_path / "back.csv"
    d2 = df.copy()
    d2.loc[10, "t"] = d2.loc[8, "t"]
    d2.to_csv(back, index=False)
    model = tmp_path / "m.toml"
    model.write_text(toml([("buoyancy", {}), ("linear_drag", {"d": D})]))
    out = tmp_path / "out"
    assert main(["compare", str(back), "--model", str(model), "--out", str(out)]) == 1
    assert "row 11, column 't'" in capsys.readouterr().err
    assert not out.exists()
    assert main(["fit", str(bad), "--model", str(model), "--free", "linear_drag", "--out", str(out / "f.toml")]) == 1
    assert "missing column 'r'" in capsys.readouterr().err and not out.exists()
    assert main(["fit", str(data[1]), "--model", str(model), "--free", "buoyancy", "--out", str(out / "f.toml")]) == 1
    assert "cannot be fitted" in capsys.readouterr().err and not out.exists()


def test_diverging_model_and_failed_writes_leave_nothing(truth, data, tmp_path, capsys, monkeypatch):
    unstable = np.zeros((6, 21))
    unstable[0, 0] = -2000.0  # Fx = +2000 u^2: runaway
    model = tmp_path / "unstable.toml"
    model.write_text(toml([("buoyancy", {}), ("coupled_drag", {"C": unstable.tolist()})]))
    with pytest.raises(SimulationDiverged, match=r"diverged replaying .*trial '"):
        replay(load_model(model), [data[1]], None)
    out = tmp_path / "cmp"
    assert main(["compare", str(data[1]), "--model", str(model), "--horizon", "trial", "--out", str(out)]) == 1
    assert "diverged" in capsys.readouterr().err and not out.exists()

    # an error while the figures are made: nothing is written
    import corl_warp.sysid.compare as cmp_mod

    comp = compare_models([data[1]], [truth], 1.0, substeps=SUBSTEPS)
    monkeypatch.setattr(cmp_mod, "_errors_figure", lambda c: (_ for _ in ()).throw(RuntimeError("boom")))
    with pytest.raises(RuntimeError):
        write_comparison(comp, out)
    assert not out.exists() or not any(out.iterdir())
    # a fit whose model file cannot be made: neither the model nor its sidecar appears
    fit = fit_model(model_from_effects(["buoyancy", ("current", {"v_c": V_C})]), [data[1]], ["linear_drag"])
    monkeypatch.setattr(type(fit.model), "to_toml", lambda self, relative_to=None: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        save_fit(fit, tmp_path / "f" / "fitted.toml")
    assert not (tmp_path / "f").exists() or not any((tmp_path / "f").iterdir())


# --------------------------------------------------------------------------- coast-down trials + sysid

def test_coastdown_trials_recover_linear_drag_through_the_cli(tmp_path, capsys):
    model = tmp_path / "linear.toml"
    model.write_text(toml([("buoyancy", {"cob": [0.0, 0.0, 0.0]}), ("linear_drag", {"d": D})]))
    trials = tmp_path / "trials"
    assert main(["trials", "coastdown", "--model", str(model), "--axes", "u,v,w,p,q,r", "--n-per-direction", "3",
                 "--noise", "realistic", "--out", str(trials), "--seed", "1", "--substeps", str(SUBSTEPS)]) == 0
    logs = sorted(trials.glob("coastdown_*.csv"))
    assert len(logs) == 12 and json.loads((trials / "trials.json").read_text())["kind"] == "coastdown"
    out = tmp_path / "fitted.toml"
    capsys.readouterr()
    assert main(["sysid", "coastdown", *map(str, logs), "--out", str(out)]) == 0
    doc = tomllib.loads(out.read_text())
    drag = doc["effect"][1]
    errors = {}
    for key in ("d_pos", "d_neg"):
        est = np.array(drag[key])
        se = np.array([float(x) for x in [ln for ln in out.read_text().splitlines()
                                          if ln.startswith(f"# standard errors {key}")][0]
                       .split("[")[1].rstrip("]").split(",")])
        ok = (np.abs(est - D) <= REL_TOL * np.array(D)) | (np.abs(est - D) <= 1.96 * se)
        assert ok.all(), (key, est, se)
        errors[key] = np.round(100 * (est / D - 1), 2).tolist()
    print("coast-down linear_drag recovery errors [%]:", errors)


def test_quadratic_drag_vehicle_linear_fit_crossover(tmp_path, capsys):
    true = tmp_path / "quadratic.toml"
    true.write_text(toml([("buoyancy", {"cob": [0.0, 0.0, 0.0]}), ("quadratic_drag", {"c": C})]))
    trials = tmp_path / "trials"
    assert main(["trials", "coastdown", "--model", str(true), "--n-per-direction", "3", "--out", str(trials),
                 "--seed", "2", "--substeps", str(SUBSTEPS)]) == 0
    out = tmp_path / "linear.toml"
    assert main(["sysid", "coastdown", *map(str, sorted(trials.glob("*.csv"))), "--out", str(out)]) == 0
    capsys.readouterr()
    truth, fitted = load_model(true), load_model(out)
    report = []
    for i in range(6):
        for sign in (+1, -1):
            v_max = 1.0 if i < 3 else 1.2  # the trials' top speeds (heave saturates lower; still within)
            v_x, v, err = crossover_speed(fitted, truth, i, sign, v_max, tol=CROSS_TOL)
            report.append(f"{AXES[i]}{'+' if sign > 0 else '-'} {v_x:.3f}")
            assert 0.05 < v_x < v_max
            beyond = v > v_x
            assert np.all(np.diff(err[beyond]) > 0) and err[-1] > 0.5  # increasingly wrong above it
            f_err = np.abs(drag_curve(fitted, i, sign * v) - drag_curve(truth, i, sign * v))
            assert f_err[~beyond].max() < LOW_SPEED_ABS * C[i] * v_max ** 2  # accurate at low speed
    print(f"crossover speeds [m/s, rad/s] at {CROSS_TOL:.0%} drag error:", ", ".join(report))


@pytest.mark.parametrize("usd", ["reference", "bluerov2_heavy"])
def test_thruster_gains_recovered_by_the_weak_form(usd):
    """One gain per thruster (a fouled, a failed and a reversed one) from a simulated log, on 6 and 8
    thrusters: each recovered within 0.05 (or inside its 95 % interval)."""
    from corl_warp.assets import BLUEROV2_HEAVY, BLUEROV2_HEAVY_MODEL, REFERENCE_VEHICLE

    if usd == "reference":
        base = model_from_effects(["buoyancy", *LINEAR], vehicle=REFERENCE_VEHICLE)
    else:
        base = load_model(BLUEROV2_HEAVY_MODEL)
    T = base.vehicle.num_thrusters
    gain = np.ones(T)
    gain[0], gain[2], gain[T - 1] = 0.6, 0.0, -1.0
    truth = base.with_effect("thruster_gain", gain=gain.tolist())
    df = excitation_trials(truth, 2, 30.0, kind="mixed", seed=5, substeps=SUBSTEPS)["excitation"]
    fit = fit_model(base, [df], ["thruster_gain"])
    assert [p.name for p in fit.params] == [f"thruster_gain.gain[{j}]" for j in range(T)]
    for p in fit.params:
        assert p.identifiable and within(p.value, p.se, gain[p.index[0]], scale=1.0), (p.name, p.value, p.se)
    print(f"{usd} gains:", [round(p.value, 4) for p in fit.params])
