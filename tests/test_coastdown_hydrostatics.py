"""Coast-down fits with the vehicle's hydrostatics, on logs of an independent full 6-DOF plant.

The plant (tests/_rigid_body_ref.py) is the reference vehicle of docs/spec/vehicle.md with linear
drag, its restoring moment (COB 1 cm above the COM, as its USD says; 2 cm with added mass in the
second set), the rigid-body and added-mass Coriolis terms and a small net buoyancy, integrated by
RK4 at 2 ms and logged at 50 Hz with the realistic sensor noise. Every trial is released at speed
along one axis from a slightly tilted attitude (up to 3 deg) with small rates on the other axes,
then coasts: roll and pitch decays are damped oscillations.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

import _rigid_body_ref as plant_ref
from corl_warp.assets import REFERENCE_VEHICLE
from corl_warp.io.logs import write_log
from corl_warp.sysid.coastdown import AXES, fit_coastdown, write_model_toml

# the reference vehicle's figures (docs/spec/vehicle.md), written out: the plant does not read the USD
MASS = 25.90
INERTIA = np.diag([0.4317, 1.1439, 1.4029])
VOLUME = 0.025977
TRUE_D_POS = np.array([20.0, 35.0, 65.0, 0.40, 0.80, 2.5])  # [N s/m x3, N m s/rad x3]
TRUE_D_NEG = np.array([24.0, 33.0, 60.0, 0.35, 0.90, 2.3])
DELTA_B = 1.5  # [N] net buoyancy beyond the vehicle's
ADDED = np.array([4.0, 12.0, 20.0, 0.05, 0.15, 0.10])  # [kg x3, kg m^2 x3] (second set)
TRANS = (0.2, 1.0)  # [m/s] release speeds
ROT = (0.3, 1.3)  # [rad/s] release rates
REL_TOL = 0.05  # every coefficient within 5 %
NO_HYDRO_MIN_ERR = 0.05  # without the hydrostatics, roll and pitch are off by more than this


def make_logs(out, cob_z: float, m_a=None, seed: int = 0, n: int = 4):
    """One log per axis (``full_<axis>.csv``), ``n`` trials per direction, all integrated at once."""
    rng = np.random.default_rng(seed)
    plant = plant_ref.Plant(MASS, INERTIA, VOLUME, np.array([0.0, 0.0, cob_z]), m_a=np.zeros(6) if m_a is None else m_a,
                            d_pos=TRUE_D_POS, d_neg=TRUE_D_NEG, delta_B=DELTA_B)
    x0, ids, axes = [], [], []
    for axis, name in enumerate(AXES):
        lo, hi = TRANS if axis < 3 else ROT
        for sign in (+1, -1):
            for k, speed in enumerate(np.linspace(lo, hi, n)):
                tilt = rng.uniform(-np.radians(3), np.radians(3), 2)  # a small tilt, then a random heading
                half = 0.5 * np.r_[tilt, 0.0]
                ang = np.linalg.norm(half)
                qt = np.r_[np.sin(ang) * half / max(ang, 1e-12), np.cos(ang)]
                yaw = rng.uniform(-np.pi, np.pi)
                qy = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
                nu = rng.normal(0.0, [0.01, 0.01, 0.01, 0.02, 0.02, 0.02])
                nu[axis] = sign * speed
                x0.append(np.r_[rng.uniform(-3, 3, 3), plant_ref._qmul(qy, qt), nu])
                ids.append(f"{name}{'+' if sign > 0 else '-'}{k}")
                axes.append(axis)
    states = plant_ref.rk4(plant, np.array(x0), 8.0, 2e-3, 10)  # RK4 at 2 ms, logged at 50 Hz
    axes = np.array(axes)
    paths = []
    for axis, name in enumerate(AXES):
        idx = np.flatnonzero(axes == axis)
        df = plant_ref.coast_log(states[:, idx], 50.0, rng, [ids[i] for i in idx], 6)
        paths.append(write_log(df, out / f"full_{name}.csv"))
    return paths


@pytest.fixture(scope="module")
def full_logs(tmp_path_factory):
    return make_logs(tmp_path_factory.mktemp("full"), 0.01, seed=3)


@pytest.fixture(scope="module")
def full_fit(full_logs):
    return fit_coastdown(full_logs, REFERENCE_VEHICLE)


@pytest.fixture(scope="module")
def paper_fit(full_logs):
    return fit_coastdown(full_logs, REFERENCE_VEHICLE, hydrostatics=False, coupling=False)


def rel_errors(r):
    return np.r_[r.d_pos / TRUE_D_POS - 1, r.d_neg / TRUE_D_NEG - 1]


def test_full_model_recovers_all_six_axes(full_fit):
    r = full_fit
    err = rel_errors(r)
    print("coast-down with hydrostatics, errors [%] (d_pos u..r, d_neg u..r):", np.round(100 * err, 2).tolist())
    assert np.all(np.abs(err) < REL_TOL), err
    assert abs(r.buoyancy_bias - DELTA_B) < 0.1
    for axis in (3, 4):  # the COB height the roll and pitch trials give: the USD's 1 cm
        z, se = r.cob_z[axis]
        assert abs(z - 0.01) < 5e-4 and se < 2e-4, (axis, z, se)
    assert not r.flags, [f.message() for f in r.flags]
    for f in r.trials:
        assert f.rmse < 1.5 * f.noise, f  # each trial reproduced to its noise


def test_cob_taken_from_the_usd_also_recovers(full_logs):
    r = fit_coastdown(full_logs[3:5], REFERENCE_VEHICLE, fill=1.0, fit_cob=False)
    assert not r.cob_z
    err = np.r_[r.d_pos[3:5] / TRUE_D_POS[3:5] - 1, r.d_neg[3:5] / TRUE_D_NEG[3:5] - 1]
    assert np.all(np.abs(err) < REL_TOL), err


def test_dropping_the_restoring_moment_fails_roll_and_pitch(paper_fit, full_fit):
    """The paper's literal 1-DOF model on the same logs: roll and pitch fitted as exponentials are far
    off (and flagged, naming the missing restoring moment); the other axes stay close."""
    r = paper_fit
    err = np.abs(rel_errors(r)).reshape(2, 6)
    print("coast-down without hydrostatics, errors [%]:", np.round(100 * rel_errors(r), 1).tolist())
    assert np.all(err[:, 3:5] > NO_HYDRO_MIN_ERR), err
    assert np.all(err[:, [0, 1, 5]] < REL_TOL), err
    flagged = {(f.axis, f.direction) for f in r.flags}
    assert {(3, 1), (3, -1), (4, 1), (4, -1)} <= flagged, flagged
    for f in r.flags:
        if f.axis in (3, 4):
            assert f.ratio > 5 and "restoring moment" in f.cause, f
    table = r.table()
    assert "FLAGGED" in table and "restoring moment" in table
    assert "FLAGGED" not in full_fit.table()


def test_flags_reach_the_model_file(paper_fit, tmp_path):
    path = write_model_toml(paper_fit, tmp_path / "paper.toml")
    text = path.read_text()
    assert "# FLAGGED p+ (roll)" in text and "restoring moment" in text
    assert [e["name"] for e in tomllib.loads(text)["effect"]] == ["buoyancy", "linear_drag"]


def test_added_mass_given_and_cob_refined(tmp_path):
    """The paper's protocol with added mass given, on a vehicle whose COB is 2 cm above the COM while
    its USD says 1 cm: the roll and pitch trials find the 2 cm, the model file carries it, and the drag
    is recovered. Without the added mass the drag comes out scaled by m / (m + m_a)."""
    logs = make_logs(tmp_path, 0.02, m_a=ADDED, seed=4)
    r = fit_coastdown(logs, REFERENCE_VEHICLE, added_mass=ADDED)
    err = rel_errors(r)
    print("coast-down with added mass given, COB refined, errors [%]:", np.round(100 * err, 2).tolist(),
          "COB heights:", {AXES[a]: round(z, 5) for a, (z, _) in r.cob_z.items()})
    assert np.all(np.abs(err) < REL_TOL), err
    for axis in (3, 4):
        assert abs(r.cob_z[axis][0] - 0.02) < 1e-3
    doc = tomllib.loads(write_model_toml(r, tmp_path / "m.toml").read_text())
    assert doc["effect"][0]["name"] == "buoyancy" and doc["effect"][0]["cob"][2] == pytest.approx(0.02, abs=1e-3)
    without = fit_coastdown(logs[:1], REFERENCE_VEHICLE, fill=1.0)
    assert without.d_pos[0] / TRUE_D_POS[0] == pytest.approx(MASS / (MASS + ADDED[0]), rel=0.03)


def test_cli_flags_and_hydrostatics_switch(full_logs, tmp_path, capsys):
    from corl_warp.cli import main

    out = tmp_path / "fit.toml"
    assert main(["sysid", "coastdown", *map(str, full_logs[3:5]), "--fill", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "hydrostatics" in text and "FLAGGED" not in text and "COB height above the COM from roll" in text
    assert main(["sysid", "coastdown", *map(str, full_logs[3:5]), "--fill", "1", "--no-hydrostatics",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "FLAGGED" in text and "restoring moment" in text
    assert main(["sysid", "coastdown", *map(str, full_logs[3:5]), "--fill", "1", "--no-hydrostatics", "--strict",
                 "--out", str(out)]) == 3


def test_simulator_trials_with_the_restoring_moment(tmp_path, capsys):
    """`corl-warp trials coastdown` on the reference vehicle as it is (COB 1 cm above the COM) with
    linear drag, rates up to 1.3 rad/s, then `corl-warp sysid coastdown`: all six axes within 5 %;
    with --no-hydrostatics roll and pitch are far off."""
    from corl_warp.cli import main

    model = tmp_path / "truth.toml"
    d = TRUE_D_POS.tolist()
    model.write_text(f'vehicle = "assets/usd/reference_auv.usda"\n\n[[effect]]\nname = "buoyancy"\n\n'
                     f'[[effect]]\nname = "linear_drag"\nd = {d}\n')
    trials = tmp_path / "trials"
    assert main(["trials", "coastdown", "--model", str(model), "--n-per-direction", "2", "--rates", "0.5", "1.3",
                 "--drive", "4", "--coast", "8", "--out", str(trials), "--seed", "5"]) == 0
    logs = [str(p) for p in sorted(trials.glob("coastdown_*.csv"))]
    errors = {}
    for tag, extra in (("hydrostatics", []), ("none", ["--no-hydrostatics"])):
        out = tmp_path / f"{tag}.toml"
        assert main(["sysid", "coastdown", *logs, "--out", str(out), *extra]) == 0
        drag = tomllib.loads(out.read_text())["effect"][1]
        errors[tag] = np.r_[np.array(drag["d_pos"]) / TRUE_D_POS - 1, np.array(drag["d_neg"]) / TRUE_D_POS - 1]
    capsys.readouterr()
    print("simulator trials, errors [%] with hydrostatics:", np.round(100 * errors["hydrostatics"], 2).tolist(),
          "without:", np.round(100 * errors["none"], 1).tolist())
    assert np.all(np.abs(errors["hydrostatics"]) < REL_TOL), errors
    assert np.all(np.abs(errors["none"].reshape(2, 6)[:, 3:5]) > NO_HYDRO_MIN_ERR), errors
