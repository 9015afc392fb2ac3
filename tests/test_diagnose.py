"""Model diagnosis on simulator logs with a hidden effect, on wrench tables, and through the CLI.

Logs are excitation trials of a "true" model (corl_warp.diagnose.synthetic: the nominal plus one
hidden effect) with realistic sensor noise (5 mm, 5 mm/s, 3 mrad/s, 2 mrad). For every hidden effect
the diagnosis must rank it first and significant, flag no other missing effect, and adding it must
cut the held-out error at least in half; the correct model must come back clean. One seed per case
here; benchmarks/diagnosis_confusion.py runs several seeds and excitation sequences.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corl_warp.cli import main
from corl_warp.assets import EXAMPLE_NOMINAL_MODEL
from corl_warp.diagnose import add_effect, add_effect_table, diagnose_logs, diagnose_table
from corl_warp.diagnose.candidates import VOCABULARY
from corl_warp.diagnose.select import make_folds
from corl_warp.diagnose.synthetic import COUPLED, HIDDEN, M_A, C, D, hidden_effect_case
from corl_warp.model import model_from_effects
from corl_warp.sysid.lag import lag_states
from corl_warp.sysid.replay import Trial, load_trials
from corl_warp.sysid.weakform import WeakForm

SEED = 1
HALF = 0.5  # adding the top effect must cut the held-out error at least in half
EXAMPLES = EXAMPLE_NOMINAL_MODEL.parent
# recovered parameters of the added effect (fitted on all the data): (tolerance kind, value)
PARAM_TOL = {"quadratic_drag": ("rtol", 0.1), "added_mass": ("rtol", 0.1), "current": ("atol", 0.01),
             "net_buoyancy": ("rtol", 0.05), "cob_offset": ("atol", 3e-4), "thruster_lag": ("rtol", 0.05),
             "thruster_asymmetry": ("atol", 0.02), "coupled_drag": ("rtol", 0.2)}
RANKING_KEYS = {"effect", "explained_fraction", "significant", "params", "status", "null_threshold"}


# --------------------------------------------------------------------------- pieces

def test_weak_residual_of_the_generating_model_is_small():
    """Noise-free data of the model itself (fine physics steps): the integral residual is a small part of the
    thrust it balances, and a missing effect is not."""
    from corl_warp.sysid.trials import excitation_trials

    truth = model_from_effects(["buoyancy", ("linear_drag", {"d": D}), ("quadratic_drag", {"c": C}),
                                ("added_mass", {"m_a": M_A})])
    logs = excitation_trials(truth, 1, 12.0, kind="steps", noise="none", seed=3, substeps=8)
    wf = WeakForm(load_trials([logs["excitation"]], 6))
    scale = np.abs(wf.integrate_thrust(truth.vehicle, wf.thrust_nodes(truth.vehicle, 0.0, 1.0))).mean(axis=0)
    rel = np.abs(wf.residual(truth)).mean(axis=0) / scale
    assert np.all(rel < 0.01), rel
    rel_missing = np.abs(wf.residual(truth.without("quadratic_drag"))).mean(axis=0) / scale
    assert np.all(rel_missing > 5 * rel), rel_missing


def test_heldout_energy_follows_the_columns_not_their_id():
    """The scorer caches Gram matrices per set of column arrays; a column array made after an earlier one
    was freed may get its id. Each held-out energy must be that of its own columns (numpy lstsq per fold;
    the cache once returned a freed array's Gram for a new one, which made the thruster choice of
    thruster_gain depend on the hash seed)."""
    from corl_warp.diagnose.candidates import Group
    from corl_warp.diagnose.select import Scorer

    rng = np.random.default_rng(0)
    n = 60
    y = rng.normal(size=(n, 6))
    folds = [(np.arange(n) % 3 != f, np.arange(n) % 3 == f) for f in range(3)]
    scorer = Scorer(y, np.ones(6), None, fold_masks=folds)
    g = Group("net_buoyancy", "missing", "delta_B", ["delta_B"], np.zeros(1), np.zeros((n, 6, 1)))
    for k in range(40):
        g.X = rng.normal(size=(n, 6, 1))  # the previous array is freed here
        ref = 0.0
        for train, test in folds:
            beta = np.linalg.lstsq(g.X[train].reshape(-1, 1), y[train].reshape(-1), rcond=None)[0]
            ref += float(np.sum((y[test] - g.X[test] @ beta) ** 2))
        assert scorer.energy([g]) == pytest.approx(ref, rel=1e-9), k


def test_lag_state_and_folds():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(40, 6))
    for t in (0.02 * np.arange(40), np.cumsum(rng.uniform(0.01, 0.05, 40))):
        np.testing.assert_allclose(lag_states(t, target, 0.15), _lag_loop(t, target, 0.15), atol=1e-12)
    still = np.zeros(13)
    still[6] = 1.0
    trials = [Trial("s", str(i), 0.02 * np.arange(n), np.tile(still, (n, 1)), np.zeros((n, 6)), np.arange(n))
              for i, n in enumerate((600, 400))]
    win = WeakForm(trials).win
    folds = make_folds(win, 5)
    assert len(folds) == 5
    tested = np.zeros(len(win), dtype=int)
    for train, test in folds:
        tested += test
        assert not (train & test).any()
        for j in np.flatnonzero(test):  # windows overlapping a test window are not trained on
            same = win.trial == win.trial[j]
            assert not (train & same & (np.abs(win.k - win.k[j]) == 1)).any()
    assert np.all(tested == 1)
    first = [np.flatnonzero(test & (win.k == 0)) for _, test in folds]
    assert sum(len(f) == 2 for f in first) == 0  # the trials' starts are held out in different folds


def _lag_loop(t, target, tau):
    """T' = (target - T) / tau with the targets held over each interval, exactly, row by row."""
    out = np.zeros_like(target)
    for k in range(1, len(t)):
        a = np.exp(-(t[k] - t[k - 1]) / tau)
        out[k] = target[k - 1] + (out[k - 1] - target[k - 1]) * a
    return out


# --------------------------------------------------------------------------- hidden effects

def _params_close(effect, fitted, truth):
    kind, tol = PARAM_TOL[effect]
    fitted, truth = np.asarray(fitted, float).reshape(-1), np.asarray(truth, float).reshape(-1)
    if effect == "added_mass":  # the translational added masses; the rotational ones are small
        fitted, truth = fitted[:3], truth[:3]
    if effect == "coupled_drag":
        nz = np.flatnonzero(truth)
        fitted, truth = fitted[nz], truth[nz]
    if kind == "rtol":
        return np.allclose(fitted, truth, rtol=tol, atol=0.0), (fitted, truth)
    return np.allclose(fitted, truth, rtol=0.0, atol=tol), (fitted, truth)


@pytest.mark.parametrize("effect", list(HIDDEN))
def test_hidden_effect_ranked_first_and_added(effect):
    nominal, truth, trials = hidden_effect_case(effect, SEED)
    d = diagnose_logs(nominal, trials=trials, seed=SEED, velocity_errors=False)
    top = d.ranking[0]
    assert top["effect"] == effect and top["significant"] and top["status"] == "missing", d.summary()
    assert [r["effect"] for r in d.ranking if r["significant"] and r["status"] == "missing"] == [effect], d.summary()
    assert d.verdict == "missing" and d.best == effect
    assert top["explained_fraction"] > top["null_threshold"] and 0.0 <= top["explained_fraction"] <= 1.0
    assert {r["effect"] for r in d.ranking} >= set(VOCABULARY) - {"linear_drag"}
    assert all(RANKING_KEYS <= set(r) for r in d.ranking)

    added = add_effect(nominal, trials, "best", d)
    assert added.effect == effect and added.model.has(effect)
    ratio_res, ratio_vel = added.improvement("residual_error_norm"), added.improvement("velocity_error_norm")
    print(f"{effect}: explained {top['explained_fraction']:.4f} (threshold {top['null_threshold']:.3f}); held-out "
          f"error after/before: residual {ratio_res:.3f}, velocity {ratio_vel:.3f}")
    assert ratio_res <= HALF and ratio_vel <= HALF, added.summary()
    worst = max(added.before["residual_rms"], key=lambda a: added.before["residual_rms"][a] /
                added.noise["residual"][a])
    assert added.after["residual_rms"][worst] <= HALF * added.before["residual_rms"][worst]
    e = added.model.effect(effect)
    key = {"quadratic_drag": "c", "added_mass": "m_a", "coupled_drag": "C"}.get(effect, next(iter(HIDDEN[effect])))
    ok, detail = _params_close(effect, e.values[key][0], HIDDEN[effect][key])
    assert ok, detail


@pytest.mark.parametrize("vehicle,thruster", [("reference", 3), ("bluerov2_heavy", 5)])
def test_failed_thruster_is_named(vehicle, thruster):
    """One failed thruster (gain 0) on the reference AUV (6 thrusters) and the BlueROV2 Heavy (8): the
    diagnosis names thruster_gain, and that thruster, and adding it brings the gain back near 0."""
    nominal, truth, trials = hidden_effect_case("thruster_gain", SEED, n_trials=3, vehicle=vehicle, thruster=thruster)
    T = nominal.vehicle.num_thrusters
    d = diagnose_logs(nominal, trials=trials, seed=SEED, replicates=2, velocity_errors=False)
    top = d.ranking[0]
    assert top["effect"] == "thruster_gain" and top["significant"] and top["status"] == "missing", d.summary()
    assert [r["effect"] for r in d.ranking if r["significant"] and r["status"] == "missing"] == ["thruster_gain"]
    gains = np.asarray(top["params"]["gain"])
    assert gains.shape == (T,) and abs(gains[thruster]) < 0.05
    assert np.allclose(np.delete(gains, thruster), 1.0, atol=0.05), gains
    assert f"thruster {thruster}: gain" in d.message and f"thruster {thruster}: gain" in " ".join(top["notes"])
    assert sum(n.count("thruster ") for n in top["notes"] if n.startswith("thruster ")) == 1  # only that one
    added = add_effect(nominal, trials, "best", d)
    g = added.model.effect("thruster_gain").values["gain"][0]
    assert abs(g[thruster]) < 0.03 and added.improvement("residual_error_norm") < HALF, added.summary()


def _loop_adds_exactly(hidden, seed):
    from corl_warp.diagnose import diagnose_loop

    nominal, truth, trials = hidden_effect_case(hidden, seed, n_trials=3)
    loop = diagnose_loop(nominal, trials, seed=seed, replicates=2, log=print)
    first = loop.rounds[0].diagnosis
    # the hidden ones first; one pass scores each against the model as it is, so a proxy of their interaction
    # (e.g. a small net buoyancy for the current's vertical part seen through the missing drag) may follow
    assert set(first.significant[:len(hidden)]) == set(hidden) and first.verdict == "missing", first.summary()
    assert sorted(loop.added) == sorted(hidden), loop.added
    assert loop.verdict == "clean" and "explains these data to within the noise" in loop.message, loop.message
    return loop.model


def test_compound_pair_found_and_added_until_nothing_is_missing():
    """Two effects missing at once (a thruster lag and quadratic drag): the loop adds exactly those two, with
    their parameters, and ends "within the noise"."""
    m = _loop_adds_exactly(("thruster_lag", "quadratic_drag"), 3)
    np.testing.assert_allclose(m.effect("thruster_lag").values["tau_lag"][0], 0.15, rtol=0.05)
    np.testing.assert_allclose(m.effect("quadratic_drag").values["c"][0][:3], C[:3], rtol=0.1)


@pytest.mark.slow
def test_compound_triple_found_and_added_until_nothing_is_missing():
    """Three at once, interacting (the current acts through the missing drag): a current, quadratic drag and
    a thruster lag (about 2 minutes; the pair above covers the loop)."""
    m = _loop_adds_exactly(("current", "quadratic_drag", "thruster_lag"), 2)
    np.testing.assert_allclose(m.effect("current").values["v_c"][0], HIDDEN["current"]["v_c"], atol=0.01)
    np.testing.assert_allclose(m.effect("thruster_lag").values["tau_lag"][0], 0.15, rtol=0.05)
    np.testing.assert_allclose(m.effect("quadratic_drag").values["c"][0][:3], C[:3], rtol=0.1)


@pytest.mark.parametrize("noise", ["none", "realistic"])
def test_weak_form_current_estimate_against_the_truth(noise):
    """The weak-form estimate of a present current (variable projection, the linear effects solved at each
    step) from a start 1 cm/s off per component: within 0.1 mm/s of the true current on noise-free logs (what
    is left is the weak form's own discretisation error against the simulator's integrator); with sensor
    noise within 0.5 mm/s and 4 of its standard errors (which run about 1.3x small: docs/diagnosis.md). This
    seed's shooting estimate is off by 1.2 mm/s."""
    from corl_warp.diagnose.add import weak_form_nonlinear

    nominal, truth, trials = hidden_effect_case("current", 204, kind="multisine", vehicle="bluerov2_heavy",
                                                noise=noise)
    v_true = np.asarray(HIDDEN["current"]["v_c"])
    start = truth.with_effect("current", v_c=v_true + np.array([-0.01, 0.01, -0.01]))
    fitted, se = weak_form_nonlinear(start, trials, ["current"])
    err = fitted.effect("current").values["v_c"][0] - v_true
    if noise == "none":
        assert np.all(np.abs(err) < 1e-4), err
    else:
        assert np.all(np.abs(err) < 5e-4) and np.all(np.abs(err) < 4 * se["current"]), (err, se)
        assert np.all((se["current"] > 1e-5) & (se["current"] < 1e-3)), se


def test_loop_on_a_hidden_current_adds_only_the_current():
    """The BlueROV2 Heavy with a hidden current (seed 200, multisine): the loop adds the current and ends
    clean. When the add step left the current at its shooting estimate (1.3 mm/s off vertically), the next
    diagnosis found a spurious net buoyancy of -0.13 N to make up for it."""
    from corl_warp.diagnose import diagnose_loop

    nominal, truth, trials = hidden_effect_case("current", 200, kind="multisine", vehicle="bluerov2_heavy")
    loop = diagnose_loop(nominal, trials, seed=200, replicates=3)
    assert loop.added == ["current"] and loop.verdict == "clean", [r.diagnosis.summary() for r in loop.rounds]
    fit = loop.rounds[0].added.fit
    cur = [p for p in fit.params if p.effect == "current"]
    assert "weak-form variable projection (current)" in fit.method
    v_true = np.asarray(HIDDEN["current"]["v_c"])
    assert len(cur) == 3
    for p in cur:
        assert abs(p.value - v_true[p.index[0]]) < 4 * p.se < 4e-3 and p.ci_high - p.ci_low > 2 * p.se, p
    np.testing.assert_allclose(loop.model.effect("current").values["v_c"][0], v_true, atol=5e-4)


def test_correct_model_comes_back_clean():
    nominal, truth, trials = hidden_effect_case("none", SEED)
    d = diagnose_logs(nominal, trials=trials, seed=SEED)
    assert not any(r["significant"] for r in d.ranking), d.summary()
    assert d.verdict == "clean" and d.best is None and "nothing is missing" in d.message
    with pytest.raises(Exception, match="no significant effect"):
        add_effect(nominal, trials, "best", d)
    b = d.baseline
    assert set(b["residual_rms"]) == {"Fx", "Fy", "Fz", "Mx", "My", "Mz"} and b["velocity_rmse"]["u"] < 0.01
    assert set(d.where["per_manoeuvre"]) == {"coasting", "turning", "accelerating", "steady"}


def test_irregular_rows():
    """Irregularly sampled logs (rows dropped where the held command does not change): the same answer."""
    nominal, truth, trials = hidden_effect_case("current", SEED, n_trials=2, kind="steps")
    rng = np.random.default_rng(SEED)
    irregular = []
    for tr in trials:
        same = np.r_[False, np.all(tr.cmd[1:] == tr.cmd[:-1], axis=1)]
        keep = ~(same & (rng.uniform(size=len(tr.t)) < 0.5))
        keep[-1] = True
        irregular.append(Trial(tr.source, tr.trial, tr.t[keep], tr.states[keep], tr.cmd[keep], tr.rows[keep]))
    assert irregular[0].uniform_step() is None
    d = diagnose_logs(nominal, trials=irregular, seed=SEED, velocity_errors=False)
    assert d.ranking[0]["effect"] == "current" and d.ranking[0]["significant"], d.summary()
    # missing effects only: the null of an irregular log runs on a 0.01 s grid with 0.005 s physics steps, finer
    # than these synthetic data (0.01 s), whose discretisation then looks like a slightly wrong added mass
    assert [r["effect"] for r in d.ranking if r["significant"] and r["status"] == "missing"] == ["current"]
    np.testing.assert_allclose(d.ranking[0]["params"]["v_c"], HIDDEN["current"]["v_c"], atol=0.01)


def test_too_short_says_so():
    nominal, truth, trials = hidden_effect_case("current", SEED, n_trials=1, duration=6.0)
    d = diagnose_logs(nominal, trials=trials)
    assert d.verdict == "too_short" and d.ranking == [] and "too short to tell" in d.message


def test_coastdown_only_does_not_report_added_mass():
    """Coast-down data (thrust off): added mass and drag are confounded (only drag / mass is observable);
    the diagnosis says so and reports no added mass (diagnosis.md, failure mode 4)."""
    from corl_warp.sysid.trials import coastdown_trials

    nominal, truth = model_from_effects(["buoyancy", ("linear_drag", {"d": D}), ("quadratic_drag", {"c": C})]), \
        model_from_effects(["buoyancy", ("linear_drag", {"d": D}), ("quadratic_drag", {"c": C}),
                            ("added_mass", {"m_a": M_A})])
    logs = coastdown_trials(truth, axes="uvw", n_per_direction=2, drive_time=4.0, coast_time=6.0, seed=SEED)
    cut = []
    for tr in load_trials(list(logs.values()), 6):
        k = int(np.searchsorted(tr.t, 4.0))
        cut.append(Trial(tr.source, tr.trial, tr.t[k:], tr.states[k:], tr.cmd[k:], tr.rows[k:]))
    d = diagnose_logs(nominal, trials=cut, seed=SEED, velocity_errors=False)
    am = next(r for r in d.ranking if r["effect"] == "added_mass")
    assert not am["significant"] and any("only drag / mass is observable" in n for n in am["notes"])
    assert not any(r["significant"] and r["status"] == "missing" for r in d.ranking), d.summary()
    assert "cannot tell" in d.message


# --------------------------------------------------------------------------- wrench tables

def _table(model, n=900, seed=0) -> pd.DataFrame:
    from corl_warp.cfd.sample import sample_velocities
    from corl_warp.diagnose.table import model_table_wrench

    kinds = ("linear", "angular", "coupled")
    nu = np.concatenate([sample_velocities(k, n // 3, seed + i) for i, k in enumerate(kinds)])
    w = model_table_wrench(model, nu)
    df = pd.DataFrame(np.concatenate([nu, w], 1), columns=[*"uvwpqr", "Fx", "Fy", "Fz", "Mx", "My", "Mz"])
    df["kind"] = np.repeat(kinds, n // 3)
    return df


LIN, QUAD, CPL = ("linear_drag", {"d": D}), ("quadratic_drag", {"c": C}), ("coupled_drag", {"C": COUPLED.tolist()})


@pytest.mark.parametrize("case,truth,nominal", [("quadratic_drag", [LIN, QUAD], [LIN]),
                                                ("coupled_drag", [LIN, QUAD, CPL], [LIN, QUAD]),
                                                ("none", [LIN, QUAD], [LIN, QUAD])])
def test_table_diagnosis(case, truth, nominal):
    df = _table(model_from_effects(truth))
    d = diagnose_table(model_from_effects(nominal), df)
    if case == "none":
        assert d.verdict == "clean" and not any(r["significant"] for r in d.ranking), d.summary()
        return
    assert d.ranking[0]["effect"] == case and d.ranking[0]["significant"], d.summary()
    assert d.ranking[0]["explained_fraction"] > 0.99
    new, report = add_effect_table(d, "best")
    assert new.has(case) and report["heldout"]["ratio"] < 0.01
    again = diagnose_table(new, df)
    assert again.verdict == "clean", again.summary()
    if case == "coupled_drag":  # the heat maps show the products the model misses
        assert d.where["per_axis"]["Mz"]["heatmap"] == ["u", "v"] and d.where["per_axis"]["Fx"]["heatmap"] == ["v", "w"]


# --------------------------------------------------------------------------- command line

def test_cli_loop_on_the_example_logs(tmp_path, capsys):
    """The tutorial's first steps: the shipped example logs (a current and quadratic drag the nominal lacks)."""
    logs = [str(EXAMPLES / "logs" / "steps.csv")]
    out = tmp_path / "d1"
    rc = main(["diagnose", *logs, "--model", str(EXAMPLES / "nominal.toml"), "--out", str(out), "--add", "best",
               "--replicates", "2"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "where it fails" in text and "verdict: missing: current" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["ranking"][0]["effect"] == "current" and rep["ranking"][0]["significant"]
    assert all(RANKING_KEYS <= set(r) for r in rep["ranking"])
    assert set(rep["baseline"]["residual_rms"]) == {"Fx", "Fy", "Fz", "Mx", "My", "Mz"}
    assert rep["added"]["effect"] == "current" and rep["added"]["heldout"]["ratio_residual"] < HALF
    for name in ("report.html", "residual_vs_velocity.png", "residual_time.png", "manoeuvres.png", "ranking.png",
                 "traces.png", "add_current.png", "model_plus_current.toml", "model_plus_current.fit.json"):
        assert (out / name).is_file(), name
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Which effect is missing" in html
    from corl_warp.model import load_model

    assert load_model(out / "model_plus_current.toml").has("current")


def test_cli_table_and_errors(tmp_path, capsys):
    from corl_warp.io.tables import write_wrench_table

    table = tmp_path / "t.csv"
    write_wrench_table(_table(model_from_effects([LIN, QUAD, CPL]), n=600), table)
    nominal = tmp_path / "nominal.toml"
    model_from_effects([LIN, QUAD]).save(nominal)
    out = tmp_path / "t1"
    assert main(["diagnose", "--table", str(table), "--model", str(nominal), "--out", str(out), "--add", "best"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["kind"] == "table" and rep["ranking"][0]["effect"] == "coupled_drag"
    assert rep["added"]["effect"] == "coupled_drag"
    for name in ("report.html", "table_heatmaps.png", "table_residual_vs_velocity.png", "model_plus_coupled_drag.toml"):
        assert (out / name).is_file(), name
    capsys.readouterr()
    out2 = tmp_path / "t2"
    assert main(["diagnose", "--table", str(table), "--model", str(out / "model_plus_coupled_drag.toml"),
                 "--out", str(out2), "--add", "best"]) == 0
    text = capsys.readouterr().out
    assert "nothing to add" in text and "nothing is missing" in text
    assert not (out2 / "model_plus_coupled_drag.toml").exists()
    assert main(["diagnose", str(table), "--table", str(table), "--model", str(nominal), "--out", str(out2)]) == 1
    assert "not both" in capsys.readouterr().err
    assert main(["diagnose", "--table", str(table), "--model", str(nominal), "--out", str(out2),
                 "--add", "thruster_lag"]) == 1
    assert "thrusters are not part of a wrench table" in capsys.readouterr().err


def test_confusion_table_counts_every_run():
    """A run whose top effect is not one of the hidden cases (a thruster gain) gets its own column: each
    row of the confusion table adds up to its runs."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("diagnosis_confusion", Path(__file__).resolve().parents[1]
                                                  / "benchmarks" / "diagnosis_confusion.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    runs = [{"case": "current", "top": t, "first_and_significant": t == "current", "clean": t == "-", "seconds": 1.0}
            for t in ("current", "thruster_gain", "-")]
    lines, summary = mod.tabulate(runs, ["current"], 3, 1.0, False, 3.0)
    assert summary["current"]["counts"] == {**{c: 0 for c in summary["current"]["counts"]}, "current": 1,
                                            "thruster_gain": 1, "-": 1}
    head = next(ln for ln in lines if ln.startswith("hidden"))
    row = next(ln for ln in lines if ln.startswith("current"))
    columns = head.split()[1:-1]
    assert "gain" in columns and sum(int(v) for v in row.split()[1:1 + len(columns)]) == 3


def test_confusion_benchmark_default_suite_runs_and_writes_its_table(tmp_path):
    """benchmarks/diagnosis_confusion.py's default (single-effect) suite, one case and seed: it runs to the
    end and its JSON records the planted effect found first and significant."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("diagnosis_confusion", Path(__file__).resolve().parents[1]
                                                  / "benchmarks" / "diagnosis_confusion.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "confusion.json"
    assert mod.main(["--cases", "current", "--seeds", "1", "--replicates", "1", "--out", str(out)]) == 0
    body = json.loads(out.read_text())
    (run,) = body["runs"]
    assert run["case"] == "current" and run["top"] == "current" and run["first_and_significant"]
    assert body["summary"]["current"]["rate"] == 1.0 and "current" in body["table"]
    assert not list(tmp_path.glob("*.partial.json"))
