"""corl-warp mission: per-segment metrics against hand computations, the live flight loop's timeouts and
effort, the output files, and bad input refused with the file and field named."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from corl_warp.errors import InputError
from corl_warp.missions import TANK_ANG_TOL, TANK_POS_TOL, field_u, reached, tank_box, track
from corl_warp.rotations import yaw_quat


def _flight_from(pattern, t, x, q, cmd):
    """A Flight of one run made from a given trajectory (the switching logic of corl_warp.missions.track)."""
    from corl_warp.study.fly import Flight, FlightConfig

    res = track(pattern, t, x, q, cmd)
    states = np.concatenate([x, q, np.zeros((len(t), 6))], axis=1)
    return Flight(pattern, FlightConfig(runs=1), [res], [t], [states], [cmd], states[:1], np.array([0.025977]),
                  np.zeros((1, 3)))


def test_straight_constant_speed_segment_by_hand(tmp_path):
    """A straight path 0.3 m beside the first field leg at 0.4 m/s: cross-track 0.3 m; the waypoint (0.5 m)
    is reached at t = 9.0 s, exactly at the tolerance (0.4^2 + 0.3^2 = 0.5^2), and counts; the effort of a
    known PWM sequence is its zero-order-hold integral."""
    from corl_warp.study.fly import segment_rows
    from corl_warp.study.mission import summarize, write_flight

    pat = field_u()  # (-2, 2, -2) -> (2, 2, -2) first
    dt = 0.1
    t = np.round(np.arange(0, 12.0 + dt / 2, dt), 10)
    x = np.stack([-2.0 + 0.4 * t, np.full_like(t, 2.0 - 0.3), np.full_like(t, -2.0)], axis=1)
    q = np.tile(yaw_quat(0.0), (len(t), 1))
    cmd = np.zeros((len(t), 6))
    cmd[t < 5.0 - 1e-9, 0] = 1.0  # full on one thruster for 5 s ...
    cmd[t >= 5.0 - 1e-9] = 0.5  # ... then half on all six
    flight = _flight_from(pat, t, x, q, cmd)
    rows = segment_rows(flight)
    s0 = rows[0]
    assert s0["reached"] and s0["segment"] == 0 and s0["reported"]
    assert s0["traversal_time_s"] == pytest.approx(9.0, abs=1e-9)
    assert s0["mean_cross_track_m"] == pytest.approx(0.3, abs=1e-9)
    # ZOH: 5 s of 1^2, then 4 s of 6 x 0.5^2 (the command at the 9.0 s sample is held after the segment)
    assert s0["control_effort_s"] == pytest.approx(5.0 * 1.0 + 4.0 * 6 * 0.25, abs=1e-9)
    # the run stops short of the second waypoint: not reached, metrics empty, but counted
    assert [r["reached"] for r in rows] == [True, False, False]
    assert summarize(rows) == {"reported_segments": 3, "waypoints_reached": 1,
                               "median_mean_cross_track_m": pytest.approx(0.3),
                               "median_traversal_time_s": pytest.approx(9.0),
                               "median_control_effort_s": pytest.approx(11.0)}

    doc = write_flight(tmp_path, flight, {"policy": "hand", "model": "none"})
    csv = pd.read_csv(tmp_path / "segments.csv")
    assert list(csv.columns) == ["run", "segment", "reported", "reached", "traversal_time_s", "mean_cross_track_m",
                                 "control_effort_s", "t_start_s", "t_end_s"]
    assert csv.loc[0, "mean_cross_track_m"] == pytest.approx(0.3) and np.isnan(csv.loc[1, "traversal_time_s"])
    on_disk = json.loads((tmp_path / "mission.json").read_text())
    assert on_disk["summary"]["waypoints_reached"] == 1 and on_disk["segments"][1]["traversal_time_s"] is None
    assert doc["logs"] == ["logs/run_0.csv"] and (tmp_path / "paths.png").stat().st_size > 0
    # the trajectory log is in the log format and reads back as written
    from corl_warp.io.logs import read_log

    log = read_log(tmp_path / "logs" / "run_0.csv")
    assert np.allclose(log["x"], x[:, 0]) and np.allclose(log["cmd0"], cmd[:, 0])


def test_waypoint_exactly_at_the_tolerance_counts():
    pat = tank_box()
    w = pat.waypoints[1]
    # 0.12^2 + 0.16^2 = 0.20^2: a position error of exactly the tolerance, whatever the rounding of the sum
    at = w.position + np.array([0.12, 0.16, 0.0])
    assert np.linalg.norm(at - w.position) == pytest.approx(TANK_POS_TOL, abs=1e-15)
    assert reached(pat, w, at, w.quat)
    assert not reached(pat, w, w.position + np.array([0.12, 0.16 + 1e-6, 0.0]), w.quat)
    yaw = 2 * np.arctan2(w.quat[2], w.quat[3])
    assert reached(pat, w, w.position, yaw_quat(yaw + TANK_ANG_TOL))  # exactly 25 deg
    assert not reached(pat, w, w.position, yaw_quat(yaw + TANK_ANG_TOL + 1e-6))


class ConstantPolicy:
    def __init__(self, value, n=6):
        self.value, self.n = value, n

    def __call__(self, obs):
        return np.full((len(obs), self.n), self.value)


def test_live_flight_timeouts_move_on_and_effort_is_the_zoh_integral():
    """fly() on the inertia-box model: a policy that commands nothing leaves the vehicle at the start, so
    every tank segment times out (not reached), the mission moves on, and each segment's cross-track error
    is the start's distance from the segment's line (0, 1.7, 1.7, 0 m); a constant command c on six
    thrusters gives an effort of 6 c^2 times each segment's duration."""
    from dataclasses import replace

    from corl_warp import model_from_effects
    from corl_warp.study.fly import FlightConfig, fly, segment_rows

    model = model_from_effects(["buoyancy", "inertia_box"])
    pat = replace(tank_box(), timeout=1.01)  # ends at the first sample more than 1.01 s after the segment began
    cfg = FlightConfig(runs=2, jitter_pos=0.0, jitter_yaw_deg=0.0, dr_volume_frac=0.0, dr_cob_radius=0.0)
    flight = fly(ConstantPolicy(0.0), model, pat, cfg, device="cpu")
    rows = segment_rows(flight)
    assert len(rows) == 8 and not any(r["reached"] for r in rows)
    for r in rows:
        assert r["traversal_time_s"] == pytest.approx(1.02, abs=1e-9)  # 51 steps of 0.02 s
        assert r["control_effort_s"] == 0.0
    # the vehicle stays at the start (it sinks by millimetres: rho V g is 0.009 N short of m g); the distance
    # from each leg's line by hand: legs along y = 0.85, x = 0.85, y = -0.85, x = -0.85, all at z = -1
    x = flight.states[0]
    assert np.max(np.linalg.norm(x[:, :3] - pat.start.position, axis=1)) < 5e-3
    lines = [lambda p: np.hypot(p[:, 1] - 0.85, p[:, 2] + 1), lambda p: np.hypot(p[:, 0] - 0.85, p[:, 2] + 1),
             lambda p: np.hypot(p[:, 1] + 0.85, p[:, 2] + 1), lambda p: np.hypot(p[:, 0] + 0.85, p[:, 2] + 1)]
    for k, (r, dist) in enumerate(zip(rows[:4], lines)):
        i0, i1 = 51 * k, 51 * (k + 1)
        e, tt = dist(x[i0:i1 + 1]), flight.times[0][i0:i1 + 1]
        expected = np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(tt)) / (tt[-1] - tt[0])
        assert r["mean_cross_track_m"] == pytest.approx(expected, abs=1e-9)
    assert [r["mean_cross_track_m"] for r in rows[:4]] == pytest.approx([0.0, 1.7, 1.7, 0.0], abs=5e-3)
    assert [r["t_end_s"] for r in rows[:4]] == pytest.approx([1.02, 2.04, 3.06, 4.08], abs=1e-9)
    assert len(flight.times[0]) == 205  # samples 0 .. 4.08 s

    c = 0.3
    flight = fly(ConstantPolicy(c), model, pat, replace(cfg, runs=1), device="cpu")
    for r in segment_rows(flight):
        assert r["control_effort_s"] == pytest.approx(6 * c * c * r["traversal_time_s"], rel=1e-9)


def test_runs_differ_in_start_and_buoyancy_and_payload_shifts_the_mass():
    from corl_warp import model_from_effects
    from corl_warp.study.fly import FlightConfig, _simulator, _start_states

    pat = tank_box()
    cfg = FlightConfig(runs=4, payload_mass=0.907)
    rng = np.random.default_rng(3)
    s = _start_states(pat, cfg, rng)
    d = np.linalg.norm(s[:, :3] - pat.start.position, axis=1)
    assert np.all(d <= cfg.jitter_pos) and len(set(np.round(d, 9))) == 4
    sim, vol, cob = _simulator(model_from_effects(["buoyancy", "inertia_box"]), cfg, rng, "cpu")
    v0 = 0.025977
    assert np.all(np.abs(vol / v0 - 1) <= cfg.dr_volume_frac) and len(set(np.round(vol, 12))) == 4
    mass = sim.newton_model.body_mass.numpy()
    assert np.allclose(mass, 25.9 + 0.907)
    # COM moves aft by m_p / (m + m_p) * 0.35 m (the payload 0.35 m behind the nominal COM)
    com = sim.newton_model.body_com.numpy()
    assert np.allclose(com[:, 0], -0.907 / (25.9 + 0.907) * 0.35, atol=1e-6)


# -- bad input ---------------------------------------------------------------------------------
def _script(module, path):
    import torch

    torch.jit.script(module).save(str(path))
    return path


def test_policy_with_the_wrong_observation_size_is_refused(tmp_path):
    import torch

    from corl_warp.study.policy import load_checked_policy

    bad = _script(torch.nn.Sequential(torch.nn.Linear(18, 64), torch.nn.ELU(), torch.nn.Linear(64, 6)),
                  tmp_path / "obs18.pt")
    with pytest.raises(InputError, match=r"obs18\.pt: observation size: .* 18 inputs.* 17"):
        load_checked_policy(bad, 6)
    four = _script(torch.nn.Linear(17, 4), tmp_path / "act4.pt")
    with pytest.raises(InputError, match=r"act4\.pt: action size: .*\(1, 4\).* 6 thrusters"):
        load_checked_policy(four, 6)
    ok = load_checked_policy(_script(torch.nn.Linear(17, 6), tmp_path / "ok.pt"), 6)
    assert ok(np.zeros((3, 17), np.float32)).shape == (3, 6)


def test_mission_cli_refuses_bad_input_naming_file_and_field(tmp_path, capsys):
    import torch

    from corl_warp.cli import main

    pol = _script(torch.nn.Linear(17, 6), tmp_path / "p.pt")
    base = ["--device", "cpu", "mission", "--policy", str(pol), "--out", str(tmp_path / "m"), "--runs", "1"]
    assert main(base + ["--model", "box", "--pattern", "circle"]) == 1
    assert "--pattern: unknown pattern 'circle' (allowed: tank, field)" in capsys.readouterr().err
    bad_model = tmp_path / "plant.toml"
    bad_model.write_text('vehicle = "assets/usd/reference_auv.usda"\n[[effect]]\nname = "hull_drag"\ncp = 7.0\n')
    assert main(base + ["--model", str(bad_model), "--pattern", "tank"]) == 1
    err = capsys.readouterr().err
    assert "plant.toml" in err and "cp" in err
    wrong = _script(torch.nn.Linear(12, 6), tmp_path / "obs12.pt")
    assert main(base[:3] + ["--policy", str(wrong)] + base[5:] + ["--model", "box", "--pattern", "tank"]) == 1
    assert "obs12.pt: observation size" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()  # nothing flown, nothing written


def test_study_refuses_a_plant_that_does_not_load_before_training(tmp_path, capsys):
    from corl_warp.cli import main

    bad = tmp_path / "myplant.toml"
    bad.write_text('vehicle = "assets/usd/reference_auv.usda"\n[[effect]]\nname = "no_such_effect"\n')
    out = tmp_path / "study"
    assert main(["--device", "cpu", "study", "--quick", "--out", str(out), "--plant", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "--plant" in err and "myplant.toml" in err and "no_such_effect" in err
    assert not (out / "cells").exists()
    assert main(["--device", "cpu", "study", "--quick", "--out", str(out), "--model", "sdm=" + str(tmp_path / "none.toml")]) == 1
    assert "drag model 'sdm'" in capsys.readouterr().err and not (out / "cells").exists()
