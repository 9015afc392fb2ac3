"""Waypoint missions: pattern geometry, switching logic and metrics against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from corl_warp.missions import (FIELD_POS_TOL, TANK_ANG_TOL, TANK_POS_TOL, Mission, PDController, control_effort,
                                cross_track, field_u, make_pattern, observation, orientation_error, reached,
                                tank_box, track)
from corl_warp.rotations import yaw_quat
from corl_warp.thrust import thrust_curve, thrust_to_command

TOL = 1e-9


def yaw_of(q):
    return 2 * np.arctan2(q[2], q[3])


def legs(pattern):
    p = pattern.path()
    return p[1:] - p[:-1]


def test_tank_box_geometry():
    pat = tank_box()
    assert pat.num_segments == 4 and pat.report == (1, 2, 3)
    assert pat.pos_tol == TANK_POS_TOL == 0.20 and np.isclose(pat.ang_tol, np.deg2rad(25))
    d = legs(pat)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.7)
    assert np.allclose(pat.waypoints[-1].position, pat.start.position)  # a closed box
    assert np.allclose(d[:, 2], 0)  # level
    for a, b in zip(d, np.roll(d, -1, axis=0)):
        assert abs(a @ b) < TOL  # right angles
        assert np.cross(a, b)[2] < 0  # clockwise seen from above
    # a 1.7 m square centred on the origin at z = -1
    corners = pat.path()[:4]
    assert np.allclose(corners.mean(axis=0), [0, 0, -1.0])
    # target yaw = direction of the leg that arrives at the waypoint
    for w, leg in zip(pat.waypoints, d):
        assert np.isclose(np.cos(yaw_of(w.quat)), leg[0] / 1.7) and np.isclose(np.sin(yaw_of(w.quat)), leg[1] / 1.7)


def test_field_u_geometry_and_placement():
    pat = field_u(origin=(1.0, 2.0, -3.0), heading=np.pi / 2)
    assert pat.num_segments == 3 and pat.report == (0, 1, 2) and pat.ang_tol is None
    assert pat.pos_tol == FIELD_POS_TOL == 0.5
    p = pat.path()
    # heading +y: up 4 m, right (clockwise) 4 m along +x, back down 4 m
    assert np.allclose(p, [[1, 2, -3], [1, 6, -3], [5, 6, -3], [5, 2, -3]])
    assert np.allclose(yaw_of(pat.start.quat), np.pi / 2)
    assert np.allclose([np.cos(yaw_of(w.quat)) for w in pat.waypoints], [0, 1, 0], atol=1e-12)
    with pytest.raises(Exception, match="unknown pattern"):
        make_pattern("circle")


def test_reached_and_orientation_error():
    tank, field = tank_box(), field_u()
    w = tank.waypoints[0]
    q0 = w.quat
    near = w.position + [0.19, 0, 0]
    assert reached(tank, w, near, q0)
    assert not reached(tank, w, w.position + [0.21, 0, 0], q0)
    yaw0 = yaw_of(q0)
    assert reached(tank, w, near, yaw_quat(yaw0 + np.deg2rad(24.0)))
    assert not reached(tank, w, near, yaw_quat(yaw0 + np.deg2rad(26.0)))
    assert np.isclose(orientation_error(yaw_quat(0.3), -yaw_quat(0.3)), 0.0)  # q and -q
    assert np.isclose(orientation_error(yaw_quat(0.0), yaw_quat(np.pi / 2)), np.pi / 2)
    fw = field.waypoints[0]
    assert reached(field, fw, fw.position + [0, 0.49, 0], yaw_quat(np.pi))  # orientation not checked
    assert not reached(field, fw, fw.position + [0, 0.51, 0], fw.quat)


def test_observation_layout_and_body_frame():
    w = tank_box().waypoints[0]
    s = np.zeros(13)
    s[0:3] = w.position - [1.0, 0.0, 0.5]  # goal 1 m ahead along world x, 0.5 m above
    s[3:7] = yaw_quat(np.pi / 2)  # vehicle faces world +y
    s[7:13] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    obs = observation(w, s)
    assert obs.shape == (17,) and obs.dtype == np.float32
    assert np.allclose(obs[0:4], w.quat) and np.allclose(obs[4:8], s[3:7])
    assert np.allclose(obs[8:14], s[7:13])
    # world +x is the body's -y (right side); world +z stays +z
    assert np.allclose(obs[14:17], [0.0, -1.0, 0.5], atol=1e-6)


def _walk(path, speed, dt, t_end):
    """Positions moving along a polyline at constant speed (then stopping at its end)."""
    t = np.round(np.arange(0, t_end + dt / 2, dt), 10)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0], np.cumsum(seg)])
    s = np.minimum(speed * t, cum[-1])
    x = np.stack([np.interp(s, cum, path[:, k]) for k in range(3)], axis=1)
    return t, x


def test_field_switching_and_metrics_by_hand():
    pat = field_u()  # (-2, 2) -> (2, 2) -> (2, -2) -> (-2, -2) at z = -2
    dt = 0.1
    t, x = _walk(pat.path(), 0.4, dt, 32.0)
    q = np.tile(yaw_quat(0.0), (len(t), 1))
    k = np.arange(len(t))
    cmd = np.zeros((len(t), 6))
    cmd[:, 0] = np.where(k < 50, 1.0, 0.5)  # full for 5 s, then half
    res = track(pat, t, x, q, cmd)
    assert res.done and res.success
    s0, s1, s2 = res.segments
    # within 0.5 m of a corner 3.5 m into each 4 m leg: s = 3.5, 7.5, 11.5 m at 0.4 m/s
    # -> t = 8.75, 18.75, 28.75 s -> the next 0.1 s samples
    assert np.allclose([s0.t_end, s1.t_end, s2.t_end], [8.8, 18.8, 28.8])
    assert np.allclose([s.traversal_time for s in res.segments], [8.8, 10.0, 10.0])
    # cross-track: 0 on leg 1; segment 2 starts 0.48 m short of the corner, off its line by
    # 2 - x(t), falling linearly to 0 over 1.2 s: (0.5 * 0.48 * 1.2) / 10 s; leg 3 likewise
    assert s0.mean_cross_track == pytest.approx(0.0, abs=1e-12)
    assert s1.mean_cross_track == pytest.approx(0.5 * 0.48 * 1.2 / 10.0, abs=1e-9)
    assert s2.mean_cross_track == pytest.approx(0.5 * 0.48 * 1.2 / 10.0, abs=1e-9)
    # control effort: ZOH integral of sum cmd^2 = 5 s * 1 + 3.8 s * 0.25; then 10 s * 0.25
    assert s0.control_effort == pytest.approx(5.0 + 3.8 * 0.25, abs=1e-9)
    assert s1.control_effort == pytest.approx(2.5, abs=1e-9)
    assert s2.control_effort == pytest.approx(2.5, abs=1e-9)
    assert res.summary()["segments"] == 3 and res.summary()["traversal_time"] == pytest.approx(28.8)

    # the live Mission, fed sample by sample, switches at the same samples with the same metrics
    m = Mission(pat)
    done = [m.update(ti, np.r_[xi, qi, np.zeros(6)], ci) for ti, xi, qi, ci in zip(t, x, q, cmd)]
    live = [d for d in done if d is not None]
    assert m.done and [s.rows for s in live] == [s.rows for s in res.segments]
    for a, b in zip(live, res.segments):
        assert a.mean_cross_track == pytest.approx(b.mean_cross_track, abs=1e-12)
        assert a.control_effort == pytest.approx(b.control_effort, abs=1e-12)


def test_tank_waits_for_orientation_and_reports_last_three():
    pat = tank_box()
    c = pat.path()
    dt = 0.1
    # leg 1 at yaw 0 (matches goal 1), then leg 2 still at yaw 0 (goal 2 wants -90 deg),
    # then turn in place at 12 deg/s (rates chosen so that no sample sits on a tolerance)
    t1, x1 = _walk(c[0:2], 0.34, dt, 5.0)  # 1.7 m in 5 s
    t2, x2 = _walk(c[1:3], 0.34, dt, 5.0)
    turn = np.arange(1, 101) * dt
    t = np.concatenate([t1, 5.0 + t2[1:], 10.0 + turn])
    x = np.concatenate([x1, x2[1:], np.tile(c[2], (len(turn), 1))])
    yaw = np.concatenate([np.zeros(len(t1) + len(t2) - 1), -np.deg2rad(12.0) * turn])
    q = np.array([yaw_quat(a) for a in yaw])
    res = track(pat, t, x, q, np.zeros((len(t), 6)))
    assert len(res.segments) == 2
    # goal 1: within 0.2 m after 1.5 m -> t = 4.41 s -> the 4.5 s sample
    assert res.segments[0].t_end == pytest.approx(4.5)
    # goal 2: position reached at 9.5 s but the yaw error is 90 deg; it drops to 25 deg
    # after 65 deg of turning at 12 deg/s (5.42 s) -> the sample 5.5 s into the turn
    assert res.segments[1].t_end == pytest.approx(10.0 + 5.5)
    assert res.segments[1].reached
    assert [s.index for s in res.reported()] == [1]  # the tank reports segments 1..3


def test_timeout_moves_on_without_reaching():
    pat = field_u()
    t = np.arange(0, 70.0, 0.5)
    x = np.tile(pat.start.position, (len(t), 1))  # never moves
    res = track(pat, t, x, np.tile(yaw_quat(0), (len(t), 1)), np.zeros((len(t), 6)))
    assert len(res.segments) >= 1
    s = res.segments[0]
    assert not s.reached and s.t_end == pytest.approx(60.5)  # the first sample past 60 s
    assert not res.success


def test_metric_helpers():
    assert control_effort([0.0, 1.0, 3.0], [[1.0, 0.0], [0.5, 0.5], [9.0, 9.0]]) == pytest.approx(1.0 + 0.5 * 2)
    assert control_effort([0.0], [[1.0]]) == 0.0
    a, b = np.zeros(3), np.array([2.0, 0, 0])
    assert np.allclose(cross_track([[1, 1, 0], [1, 1, 1], [5, 0, 0]], a, b), [1, np.sqrt(2), 0])


def test_pd_stand_in_and_thrust_inverse():
    from corl_warp.assets import REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    v = load_vehicle(REFERENCE_VEHICLE)
    w = tank_box().waypoints[0]
    at_goal = np.r_[w.position, w.quat, np.zeros(6)]
    assert np.allclose(PDController(v)(observation(w, at_goal)), 0.0)
    thrust = np.array([[-40.2, -10.0, 0.0, 1.0, 20.0, 51.5]])
    assert np.allclose(thrust_curve(v, thrust_to_command(v, thrust)), thrust, atol=1e-4)
    # ahead of the vehicle -> both drive thrusters push forward
    behind = at_goal.copy()
    behind[0:3] -= 1.0 * np.array([np.cos(yaw_of(w.quat)), np.sin(yaw_of(w.quat)), 0])
    cmd = PDController(v)(observation(w, behind))[0]
    assert cmd[0] > 0.08 and cmd[1] > 0.08
