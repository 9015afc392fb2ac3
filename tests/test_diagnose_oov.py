"""Diagnosis on data from elsewhere and of forces outside the vocabulary.

Logs here are flown by the independent RK4 plant (corl_warp.diagnose.plant: numpy, Fossen's equations,
RK4 at 5 ms, 50 Hz logging, realistic sensor noise), not by the simulator the diagnosis' null is
calibrated on. The right model must come back clean (no effect, no ``unexplained``); a tether pulling
towards a point and a drag growing with the cube of the speed must raise ``unexplained`` without any
vocabulary effect claimed, and the cubic drag's proposed terms, added as ``polynomial_drag``, must
leave nothing missing.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from corl_warp.cli import main
from corl_warp.diagnose import diagnose_logs
from corl_warp.diagnose.synthetic import case_models, out_of_vocabulary, plant_case
from corl_warp.sysid.replay import load_trials
from corl_warp.sysid.trials import excitation_trials

SEED = 1
SHORT = dict(n_trials=3, duration=20.0)


def _diagnose(nominal, trials):
    return diagnose_logs(nominal, trials=trials, seed=SEED, replicates=2, velocity_errors=False)


def _no_claim(d):
    assert not [r["effect"] for r in d.ranking if r["significant"]], d.summary()


def test_rk4_plant_agrees_with_the_simulator():
    """The plant and the simulator fly the same commands to the same velocities (noise-free, fine steps): the
    plant follows the model's conventions, so its logs differ from the simulator's by the integrator only."""
    from corl_warp.diagnose.plant import rk4_logs

    nominal, _ = case_models("none")
    sim = excitation_trials(nominal, n_trials=2, duration=8.0, kind="mixed", seed=3, noise="none", substeps=8)
    plant = rk4_logs(nominal, sim["excitation"], noise="none")
    a = sim["excitation"][["u", "v", "w", "p", "q", "r"]].to_numpy()
    b = plant[["u", "v", "w", "p", "q", "r"]].to_numpy()
    scale = np.sqrt(np.mean(a ** 2, axis=0))
    err = np.sqrt(np.mean((a - b) ** 2, axis=0)) / scale
    assert np.all(err < 0.02), err


@pytest.mark.parametrize("vehicle", ["reference", "bluerov2_heavy"])
def test_clean_rk4_data_come_back_clean(vehicle):
    nominal, trials = plant_case("clean", SEED, vehicle=vehicle, **SHORT)
    d = _diagnose(nominal, trials)
    _no_claim(d)
    assert d.verdict == "clean" and not d.unexplained and "nothing is missing" in d.message, d.summary()
    assert d.to_json()["unexplained"] == {}


def test_tether_is_unexplained_and_claims_nothing():
    nominal, trials = plant_case("tether", SEED, **SHORT)
    d = _diagnose(nominal, trials)
    _no_claim(d)
    u = d.unexplained
    assert d.verdict == "unexplained" and u, d.summary()
    assert set(u["axes"]) >= {"Fx", "Fy", "Fz"} and not set(u["axes"]) & {"Mx", "My", "Mz"}  # a force at the COM
    # it follows where the vehicle is, not how fast it goes
    assert any(p["correlates_with"].startswith(("position", "depth")) for p in u["per_axis"].values()), u["per_axis"]
    assert u["residual_to_noise"] > 5 * u["null_residual_to_noise"]


def test_cubic_drag_proposed_and_added_through_the_cli(tmp_path, capsys):
    """A drag ~ nu^3 on every axis: ``unexplained`` in report.json, no vocabulary effect claimed, the cube
    proposed on the moments; ``--add best`` adds it as polynomial_drag and the next diagnosis is clean."""
    from corl_warp.diagnose.plant import rk4_logs

    nominal, _ = case_models("none")
    cmds = excitation_trials(nominal, seed=SEED, kind="mixed", noise="none", **SHORT)["excitation"]
    log = rk4_logs(nominal, cmds, [out_of_vocabulary("cubic_drag")], seed=SEED)
    log.to_csv(tmp_path / "log.csv", index=False)
    nominal.save(tmp_path / "nominal.toml")
    out = tmp_path / "d1"
    assert main(["diagnose", str(tmp_path / "log.csv"), "--model", str(tmp_path / "nominal.toml"), "--out", str(out),
                 "--replicates", "2", "--add", "best", "--seed", str(SEED)]) == 0
    text = capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "unexplained" and not any(r["significant"] for r in rep["ranking"]), text
    u = rep["unexplained"]
    assert {"axes", "per_axis", "terms", "explained_fraction"} <= set(u) and u["explained_fraction"] > 0.5
    cubes = {(t["axis"], t["term"]): t["coefficient"] for t in u["terms"]}
    k = out_of_vocabulary("cubic_drag").k
    for axis, term, true in (("Mz", "r^3", k[5]), ("My", "q^3", k[4])):
        assert (axis, term) in cubes and abs(cubes[(axis, term)] - true) < 0.3 * true, u["terms"]
    assert "unexplained (outside the vocabulary" in text and "add polynomial_drag" in text
    new = out / "model_plus_polynomial_drag.toml"
    assert new.exists()
    trials = load_trials([log], 6)
    from corl_warp.model import load_model

    d2 = _diagnose(load_model(new), trials)
    assert d2.verdict == "clean" and not d2.unexplained, d2.summary()
