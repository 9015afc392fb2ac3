"""Every workflow on the BlueROV2 Heavy (8 thrusters), by naming its USD or model file: simulate,
wrench, trials + sysid coastdown, fit, diagnose, train, evaluate, view (scene build with its 8
thrust arrows). Nothing about the number or layout of thrusters may be assumed anywhere.
"""

from __future__ import annotations

import json
import threading
import time
import tomllib

import numpy as np
import pandas as pd
import pytest

from corl_warp.cli import main

USD = "assets/usd/bluerov2_heavy.usda"
MODEL = "assets/models/bluerov2_heavy.toml"
T = 8
# the published model (von Benzon et al. 2022, Table 2), written out for the references below
D_LIN = np.array([13.7, 0.0, 33.0, 0.0, 0.8, 0.0])
C_QUAD = np.array([141.0, 217.0, 190.0, 1.19, 0.47, 1.5])
M_A = np.array([6.36, 7.12, 18.68, 0.189, 0.135, 0.222])


def test_simulate_takes_eight_command_columns(tmp_path, capsys):
    cmds = pd.DataFrame({"t": [0.0, 1.0, 2.0], **{f"cmd{k}": [0.0, 0.4 * (-1) ** k, 0.0] for k in range(T)}})
    cmds.to_csv(tmp_path / "cmds.csv", index=False)
    out = tmp_path / "log.csv"
    assert main(["simulate", "--model", MODEL, "--commands", str(tmp_path / "cmds.csv"), "--out", str(out)]) == 0
    log = pd.read_csv(out)
    assert [c for c in log.columns if c.startswith("cmd")] == [f"cmd{k}" for k in range(T)]
    assert np.abs(log[["x", "y", "z", "u", "v", "w"]].to_numpy()).max() > 0.01  # the thrust did something
    six = cmds.drop(columns=["cmd6", "cmd7"])
    six.to_csv(tmp_path / "six.csv", index=False)
    assert main(["simulate", "--model", MODEL, "--commands", str(tmp_path / "six.csv"), "--out",
                 str(tmp_path / "x.csv")]) == 1
    assert "cmd6" in capsys.readouterr().err


def test_wrench_is_the_published_damping(tmp_path):
    """corl-warp wrench: the drag effects plus the steady added-mass load -C_A(nu) nu (docs/spec/effects.md),
    against D(nu) nu and C_A(nu) nu written from the published coefficients."""
    rng = np.random.default_rng(0)
    nu = rng.uniform(-0.8, 0.8, (20, 6))
    pd.DataFrame(nu, columns=list("uvwpqr")).to_csv(tmp_path / "t.csv", index=False)
    assert main(["wrench", "--model", MODEL, "--table", str(tmp_path / "t.csv"), "--out", str(tmp_path / "w.csv")]) == 0
    got = pd.read_csv(tmp_path / "w.csv")[["Fx", "Fy", "Fz", "Mx", "My", "Mz"]].to_numpy()
    v, w = nu[:, :3], nu[:, 3:]
    a1, a2 = M_A[:3] * v, M_A[3:] * w
    ca = np.concatenate([np.cross(w, a1), np.cross(v, a1) + np.cross(w, a2)], axis=1)
    want = -(D_LIN + C_QUAD * np.abs(nu)) * nu - ca
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


@pytest.fixture(scope="module")
def excitation(tmp_path_factory):
    out = tmp_path_factory.mktemp("bluerov_excitation")
    assert main(["trials", "excitation", "--model", MODEL, "--n-trials", "3", "--duration", "20", "--kind", "mixed",
                 "--out", str(out), "--seed", "2"]) == 0
    return out / "excitation.csv"


@pytest.fixture(scope="module")
def nominal(tmp_path_factory):
    """The published model without its quadratic damping."""
    path = tmp_path_factory.mktemp("bluerov_nominal") / "nominal.toml"
    path.write_text(f'vehicle = "{USD}"\n\n[[effect]]\nname = "buoyancy"\n\n[[effect]]\nname = "linear_drag"\n'
                    f'd = {D_LIN.tolist()}\n\n[[effect]]\nname = "added_mass"\nm_a = {M_A.tolist()}\n')
    return path


def test_fit_recovers_the_quadratic_damping(excitation, nominal, tmp_path):
    out = tmp_path / "fitted.toml"
    assert main(["fit", str(excitation), "--model", str(nominal), "--free", "quadratic_drag", "--out", str(out)]) == 0
    doc = tomllib.loads(out.read_text())
    c = np.array(next(e for e in doc["effect"] if e["name"] == "quadratic_drag")["c"])
    print("BlueROV2 quadratic damping fitted / published:", np.round(c / C_QUAD, 3).tolist())
    big = C_QUAD > 1.0  # the well-excited ones (translations, yaw)
    np.testing.assert_allclose(c[big], C_QUAD[big], rtol=0.15)


def test_diagnose_finds_the_missing_quadratic_damping(excitation, nominal, tmp_path):
    out = tmp_path / "diag"
    assert main(["diagnose", str(excitation), "--model", str(nominal), "--out", str(out), "--replicates", "2"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["ranking"][0]["effect"] == "quadratic_drag" and rep["ranking"][0]["significant"], rep["ranking"][:3]


def test_coastdown_trials_and_sysid(tmp_path, capsys):
    """Coast-down trials of the published model and the linear fit with the BlueROV2's own mass,
    hydrostatics and added mass: its quadratic damping shows as a speed-dependent misfit."""
    trials = tmp_path / "cd"
    assert main(["trials", "coastdown", "--model", MODEL, "--n-per-direction", "3", "--drive", "4", "--coast", "6",
                 "--out", str(trials), "--seed", "1"]) == 0
    logs = sorted(str(p) for p in trials.glob("coastdown_*.csv"))
    assert len(pd.read_csv(logs[0]).filter(like="cmd").columns) == T
    out = tmp_path / "linear.toml"
    capsys.readouterr()
    assert main(["sysid", "coastdown", *logs, "--vehicle", USD, "--added-mass", ",".join(map(str, M_A)),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert tomllib.loads(out.read_text())["vehicle"] == USD
    assert "m_eff = [19.86" in out.read_text()  # 13.5 kg + 6.36 kg
    assert "FLAGGED" in text and "the drag depends on the speed" in text


def test_train_and_evaluate_act_on_eight_thrusters(tmp_path, capsys):
    from corl_warp.train.policy import load_policy

    out = tmp_path / "run"
    assert main(["train", "--model", MODEL, "--envs", "8", "--iterations", "2", "--steps-per-env", "8",
                 "--out", str(out), "--no-verbose"]) == 0
    policy = load_policy(out / "exported" / "policy.pt", "cpu")
    import torch

    assert tuple(policy(torch.zeros(3, 17)).shape) == (3, T)
    rep_path = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", str(out / "exported" / "policy.pt"), "--model", MODEL, "--episodes", "4",
                 "--out", str(rep_path)]) == 0
    rep = json.loads(rep_path.read_text())
    assert rep["episodes"] == 4 and rep["effects"] == ["buoyancy", "linear_drag", "quadratic_drag", "added_mass"]
    # a six-thruster policy is refused on it, by name
    from corl_warp.viewer.pd_policy import export_pd_policy

    six = export_pd_policy(tmp_path / "pd6.pt")  # the reference vehicle's PD stand-in
    capsys.readouterr()
    assert main(["evaluate", "--policy", str(six), "--model", MODEL, "--episodes", "2"]) == 1
    err = capsys.readouterr().err
    assert "pd6.pt" in err and "(B, 8)" in err  # the file, and the thruster count it must match


def test_pd_stand_in_flies_it_and_the_viewer_draws_eight_thrusters(tmp_path):
    """The missions' PD controller allocates over the 8 thrusters; the viewer's scene (vehicle, mission,
    trail, thrust arrows: one per thruster) builds and streams, as tests/test_viewer.py checks it."""
    pytest.importorskip("viser")
    from test_viewer import assert_has, collect_names, http_ok, port_open

    from corl_warp import Simulator
    from corl_warp.missions import make_pattern
    from corl_warp.model import load_model
    from corl_warp.scenes.reef import read_scene
    from corl_warp.viewer import VehicleViewer, export_pd_policy, policy_controller
    from corl_warp.viewer.core import thruster_lines
    from corl_warp.viewer.live import LiveApp

    model = load_model(MODEL)
    vehicle = model.vehicle
    starts, ends, colors = thruster_lines(vehicle, np.r_[np.zeros(3), 0, 0, 0, 1, np.zeros(6)], np.arange(1.0, 9.0))
    assert starts.shape == ends.shape == colors.shape == (T, 3)
    np.testing.assert_allclose(np.linalg.norm(ends - starts, axis=1), 0.03 * np.arange(1.0, 9.0), rtol=1e-6)

    policy = policy_controller(export_pd_policy(tmp_path / "pd.pt", vehicle), T)
    sim = Simulator(model, 1, device="cpu")
    scene = read_scene("tank")
    pattern = make_pattern("tank", origin=scene.pattern_origin, heading=scene.pattern_heading)
    viewer = VehicleViewer(port=0, verbose=False)
    port = viewer.port
    app = LiveApp(viewer, sim, scene, pattern, controller=policy)
    result = {}
    runner = threading.Thread(target=lambda: result.update(app.run(duration=40.0, speed=4.0)), daemon=True)
    runner.start()
    try:
        http_ok(port)
        wanted = ["/scene/tank", "/model/shapes", "/goals/wp_3", "/path", "/trail/0", "/thrust/0"]
        _, strings = collect_names(port, wanted)
        assert_has(strings, wanted)
        end = time.monotonic() + 40.0
        while app.mission.index < 1 and runner.is_alive() and time.monotonic() < end:
            time.sleep(0.2)
    finally:
        viewer.close()
        runner.join(timeout=30)
    assert not runner.is_alive()
    assert result["steps"] > 0 and app.mission.index >= 1, result  # the PD reached the first corner
    assert app.mission.result.segments[0].reached
    assert not port_open(port)
