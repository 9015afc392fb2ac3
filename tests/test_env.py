"""The pose env against rsl-rl's VecEnv contract, the rewards against numpy, DR statistics, payloads, PPO."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.spatial.transform import Rotation

from corl_warp.model import model_from_effects
from corl_warp.train.config import PoseEnvConfig
from corl_warp.train.env import FAIL_RANGE, FAIL_UNHEALTHY, AUVPoseEnv
from corl_warp.train.randomization import MassProperties, payload_mass_properties
from corl_warp.train.rewards import (REWARDS, orientation_error_numpy, reward_numpy, reward_spec, reward_warp)

REWARD_TOL = 2e-5  # float32 kernel vs float64 reference, rewards of order 1-30
STATE_TOL = 1e-6


@pytest.fixture(scope="module")
def model():
    return model_from_effects(["buoyancy", "inertia_box"])


def make_env(model, n=32, **kw) -> AUVPoseEnv:
    return AUVPoseEnv(model, PoseEnvConfig(num_envs=n, **kw), device="cpu")


def actions(n, seed=0):
    return torch.randn(n, 6, generator=torch.Generator().manual_seed(seed)) * 0.7


# -- the VecEnv contract -------------------------------------------------------------------
def test_attributes_and_shapes(model):
    env = make_env(model)
    assert env.num_envs == 32 and env.num_actions == 6
    assert isinstance(env.max_episode_length, int) and env.max_episode_length == 500
    assert env.device == "cpu" and isinstance(env.cfg, dict) and env.cfg["num_envs"] == 32
    td = env.get_observations()
    assert tuple(td.batch_size) == (32,) and list(td.keys()) == ["policy"]
    assert td["policy"].shape == (32, 17) and td["policy"].dtype == torch.float32
    obs, rew, done, extras = env.step(actions(32))
    assert obs["policy"].shape == (32, 17) and obs["policy"].dtype == torch.float32
    assert rew.shape == (32,) and rew.dtype == torch.float32 and torch.isfinite(rew).all()
    assert done.shape == (32,) and done.dtype == torch.bool
    assert extras["time_outs"].shape == (32,) and extras["time_outs"].dtype == torch.bool
    for key, value in extras["log"].items():
        assert "/" in key and isinstance(value, torch.Tensor) and value.numel() >= 1
    assert env.episode_length_buf.dtype == torch.int32 and (env.episode_length_buf == 1).all()


def test_observations_are_fresh_tensors(model):
    env = make_env(model)
    o1, o2 = env.get_observations()["policy"], env.get_observations()["policy"]
    assert torch.equal(o1, o2) and o1.data_ptr() != o2.data_ptr()
    assert o1.data_ptr() != env._obs_t.data_ptr()
    kept = o1.clone()
    obs, rew, done, extras = env.step(actions(32))
    assert torch.equal(o1, kept), "a held observation changed when the env stepped (aliasing)"
    assert not torch.equal(obs["policy"], kept)
    before = env.get_observations()["policy"].clone()
    obs["policy"].zero_()
    rew.fill_(7.0)
    extras["time_outs"].fill_(True)
    assert torch.equal(env.get_observations()["policy"], before)
    assert not env._time_out_t.all() and not (env._rew_t == 7.0).all()


def test_observation_layout_matches_states(model):
    env = make_env(model, n=16)
    for _ in range(5):
        obs, *_ = env.step(actions(16, 1))
    s = env.states()
    gp, gq = env.goal_poses()
    o = obs["policy"].numpy().astype(np.float64)
    canon = lambda q: q * np.where(q[:, 3:4] < 0, -1.0, 1.0)  # noqa: E731
    np.testing.assert_allclose(o[:, 0:4], canon(gq), atol=1e-6)
    np.testing.assert_allclose(o[:, 4:8], canon(s[:, 3:7]), atol=1e-6)
    np.testing.assert_allclose(o[:, 8:14], s[:, 7:13], atol=1e-6)
    off = Rotation.from_quat(s[:, 3:7]).inv().apply(gp - s[:, 0:3])
    np.testing.assert_allclose(o[:, 14:17], off, atol=1e-5)


def test_episode_length_setter_and_time_outs(model):
    env = make_env(model)
    n, T = env.num_envs, env.max_episode_length
    new = torch.randint_like(env.episode_length_buf, high=T)  # what rsl-rl does (a new tensor)
    env.episode_length_buf = new
    assert np.array_equal(env._ep_len.numpy(), new.numpy()), "the setter must copy into the Warp buffer"
    lengths = torch.full((n,), 10, dtype=torch.int32)
    lengths[:5] = T - 1
    env.episode_length_buf = lengths
    _, _, done, extras = env.step(torch.zeros(n, 6))
    to = extras["time_outs"]
    assert to[:5].all() and not to[5:].any()
    assert (done & to).equal(to), "time-outs must also be dones"
    assert not done[5:].any()
    assert (env.episode_length_buf[:5] == 0).all() and (env.episode_length_buf[5:] == 11).all()
    # only at the maximum length: nothing else times out within a few steps
    for _ in range(3):
        _, _, done, extras = env.step(torch.zeros(n, 6))
        assert not extras["time_outs"].any() and not done.any()


def test_failures_are_not_time_outs_and_resets_are_masked(model):
    env, twin = make_env(model, seed=3), make_env(model, seed=3)
    n = env.num_envs
    a = actions(n, 2)
    for e in (env, twin):
        e.step(a)
    s = env.states()
    far = s[0].copy()
    far[0:3] = [env.config.fail_radius + 1.0, 0.0, 0.0]  # goal at the origin
    nan = s[1].copy()
    nan[7] = np.nan
    env.sim.set_states(np.stack([far, nan]), worlds=[0, 1])
    env.episode_length_buf = torch.full((n,), env.max_episode_length - 1, dtype=torch.int32) * \
        (torch.arange(n) == 2).int()  # world 2 times out now, the rest are young
    twin.episode_length_buf = env.episode_length_buf.clone()
    _, rew, done, extras = env.step(a)
    _, rew_t, done_t, _ = twin.step(a)
    to = extras["time_outs"]
    assert done[0] and done[1] and done[2] and not done[3:].any()
    assert not to[0] and not to[1] and to[2]
    assert env._fail_code_t[0] == FAIL_RANGE and env._fail_code_t[1] == FAIL_UNHEALTHY
    assert torch.isfinite(rew).all() and rew[1] == 0.0
    assert extras["log"]["Episode/nan_resets"] == 1 and extras["log"]["Episode/out_of_range"] == 1
    assert env.episode_stats()["nan_resets"] == 1
    s_env, s_twin = env.states(), twin.states()
    assert np.isfinite(s_env).all()
    np.testing.assert_allclose(s_env[3:], s_twin[3:], atol=STATE_TOL)  # untouched worlds: as if nothing happened
    np.testing.assert_allclose(rew[3:].numpy(), rew_t[3:].numpy(), atol=STATE_TOL)
    # the reset worlds start over: at rest, within the spawn ball, healthy
    assert (env.episode_length_buf[:3] == 0).all()
    gp, _ = env.goal_poses()
    assert np.all(np.linalg.norm(s_env[:3, 0:3] - gp[:3], axis=1) <= env.config.spawn_radius + 1e-5)
    assert np.all(s_env[:3, 7:13] == 0.0)
    assert (env.sim.bad_step.numpy() < 0).all()


def test_step_logs_and_episode_stats_match_the_per_world_results(model):
    """The device-side reductions (no host sync in step) against torch over the per-world buffers."""
    # wide tolerances: the still worlds drift and turn (no thrust) but stay within them
    env = make_env(model, n=64, seed=5, success_pos=1.0, success_ori_deg=90.0)
    T = env.max_episode_length
    lengths = torch.randint(0, T, (64,), dtype=torch.int32, generator=torch.Generator().manual_seed(1))
    lengths[:8] = T - 55  # worlds 0-7 held at the goal pose: they time out as successes at step 55
    env.episode_length_buf = lengths
    goal_pos, goal_quat = env.goal_poses()
    s = env.states()
    s[:8, 0:3], s[:8, 3:7], s[:8, 7:] = goal_pos[:8], goal_quat[:8], 0.0
    s[8, 0:3] = goal_pos[8] + [env.config.fail_radius + 1.0, 0.0, 0.0]  # out of range at the first step
    s[9, 7] = np.nan  # unhealthy at the first step
    env.sim.set_states(s[:10], worlds=list(range(10)))
    still = torch.ones(64, 1)
    still[:8] = 0.0
    clip = 2.0 * env.config.fail_radius
    want = {"episodes": 0, "timeouts": 0, "successes": 0, "failures": 0, "pos": 0.0, "ori": 0.0, "effort": 0.0}
    env.episode_stats(reset=True)
    tol_pos, tol_ori = env.config.success_pos, math.radians(env.config.success_ori_deg)
    inside = torch.zeros(64, dtype=torch.int64)  # consecutive steps within both tolerances (host reference)
    for k in range(60):
        _, rew, done, extras = env.step(actions(64, seed=k) * 2.0 * still)
        log, res = extras["log"], env.episode_results()
        ok = (env._err_pos_t <= tol_pos) & (env._err_ori_t <= tol_ori)
        inside = torch.where(ok, inside + 1, torch.zeros_like(inside))
        # the success rule: timed out, and within the tolerances over the last hold_steps steps
        ended = res["done"]
        torch.testing.assert_close(res["success"][ended], (res["time_out"] & (inside >= env.hold_steps))[ended])
        inside[ended] = 0
        assert set(log) == {"Metrics/step_reward", "Metrics/pos_err", "Episode/nan_resets", "Episode/out_of_range"}
        torch.testing.assert_close(log["Metrics/step_reward"], rew.mean(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(log["Metrics/pos_err"], env._err_pos_t.clamp(max=clip).mean(), rtol=1e-5, atol=1e-6)
        assert float(log["Episode/out_of_range"]) == float((res["fail_code"] == FAIL_RANGE).sum())
        assert float(log["Episode/nan_resets"]) == float((res["fail_code"] == FAIL_UNHEALTHY).sum())
        d = res["done"]
        want["episodes"] += int(d.sum())
        want["timeouts"] += int(res["time_out"][d].sum())
        want["successes"] += int(res["success"][d].sum())
        want["failures"] += int((res["fail_code"][d] != 0).sum())
        want["pos"] += float(res["pos_err"][d].clamp(max=clip).double().sum())
        want["ori"] += float(torch.rad2deg(res["ori_err"][d].double()).sum())
        want["effort"] += float(res["effort"][d].double().sum())
    got = env.episode_stats(reset=True)
    assert want["successes"] == 8 and want["failures"] >= 2 and want["episodes"] > 12, want
    assert got["nan_resets"] == 1 and got["out_of_range"] >= 1
    for key in ("episodes", "timeouts", "successes", "failures"):
        assert got[key] == want[key], key
    n = want["episodes"]
    assert got["success"] == pytest.approx(want["successes"] / n)
    assert got["fail_frac"] == pytest.approx(want["failures"] / n)
    assert got["final_pos_err"] == pytest.approx(want["pos"] / n, rel=1e-5)
    assert got["final_ori_err_deg"] == pytest.approx(want["ori"] / n, rel=1e-5)
    assert got["control_effort"] == pytest.approx(want["effort"] / n, rel=1e-5)
    again = env.episode_stats()
    assert again["episodes"] == 0 and math.isnan(again["success"]), "reset=True starts the sums again"


def test_randomness_per_world_and_by_seed(model):
    a, b, c = make_env(model, seed=5), make_env(model, seed=5), make_env(model, seed=6)
    sa, sb, sc = a.states(), b.states(), c.states()
    np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(a.goal_poses()[1], b.goal_poses()[1])
    assert not np.allclose(sa[:, 0:3], sc[:, 0:3])
    assert len(np.unique(np.round(sa[:, 0:3], 6), axis=0)) == a.num_envs  # every world differs
    assert len(np.unique(np.round(a.goal_poses()[1], 6), axis=0)) == a.num_envs
    # the evaluation stream differs from the training stream for the same seed
    e = make_env(model, seed=5, seed_stream=1)
    assert not np.allclose(e.states()[:, 0:3], sa[:, 0:3])
    # a world reset twice gets a new draw (the seed changes every step)
    a.reset([0])
    first = a.states()[0].copy()
    a.reset([0])
    assert not np.allclose(a.states()[0, 0:3], first[0:3])
    np.testing.assert_array_equal(a.states()[1:], sa[1:])


def test_step_seeds_are_counted_on_the_device_and_equal_the_host_formula(model):
    """The kernels seed each step from a counter in device memory (so a step can be replayed from a CUDA
    graph): the counter advances once per step and per reset, and the device's seed for a counter is the
    64-bit splitmix formula computed in Python."""
    import warp as wp

    from corl_warp.train.env import counter_seed, seed_key, step_seed

    env = make_env(model, n=4, seed=11)
    assert int(env._seed_counter.numpy()[0]) == 1  # the reset in the constructor
    for k in range(3):
        env.step(actions(4, seed=k))
    env.reset()
    assert int(env._seed_counter.numpy()[0]) == 5

    @wp.kernel
    def seeds(key: wp.uint64, counters: wp.array[wp.uint64], out: wp.array[int]):
        i = wp.tid()
        out[i] = counter_seed(key, counters[i:i + 1])

    counters = [0, 1, 2, 7, 2 ** 32 + 5, 2 ** 63 + 3, 2 ** 64 - 1]
    for seed, stream in ((0, 0), (11, 0), (11, 1), (2 ** 40 + 3, 1)):
        out = wp.zeros(len(counters), dtype=int)
        wp.launch(seeds, dim=len(counters), inputs=[seed_key(seed, stream), wp.array(counters, dtype=wp.uint64), out])
        assert out.numpy().tolist() == [step_seed(seed, stream, c) for c in counters]
        assert all(0 <= v < 2 ** 31 for v in out.numpy().tolist())


def test_spawn_and_goal_distribution(model):
    env = make_env(model, n=2000, dr_volume_frac=0.0, dr_cob_radius=0.0)
    s = env.states()
    gp, gq = env.goal_poses()
    r = np.linalg.norm(s[:, 0:3] - gp, axis=1)
    assert r.max() <= 5.0 + 1e-5
    assert stats.kstest((r / 5.0) ** 3, "uniform").pvalue > 1e-3
    # Z-Y-X: roll and pitch each within +/-15 deg
    eul = Rotation.from_quat(s[:, 3:7]).as_euler("ZYX")
    assert np.abs(eul[:, 1:]).max() <= math.radians(15.0) + 1e-5
    geul = Rotation.from_quat(gq).as_euler("ZYX")
    assert np.abs(geul[:, 1:]).max() < 1e-5 and np.abs(geul[:, 0]).max() > 3.0
    assert np.all(s[:, 7:13] == 0.0)


# -- rewards -------------------------------------------------------------------------------
def _random_inputs(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, 3)) * 1.5, Rotation.random(n, random_state=seed + 1).as_quat(),
            Rotation.random(n, random_state=seed + 2).as_quat(), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
            rng.uniform(-1, 1, size=(n, 6)))


@pytest.mark.parametrize("name", list(REWARDS))
def test_reward_kernels_match_numpy(name):
    args = _random_inputs()
    np.testing.assert_allclose(reward_warp(name, *args), reward_numpy(name, *args), atol=REWARD_TOL, rtol=1e-5)


def test_rewards_by_hand():
    z3, ident = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]])
    z6 = np.zeros((1, 6))
    yaw90 = Rotation.from_euler("z", 90, degrees=True).as_quat()[None]
    assert orientation_error_numpy(yaw90, ident)[0] == pytest.approx(math.pi / 2)
    # at the goal, at rest, no thrust: every Gaussian term is 1
    for name, total in (("conservative", 0.95), ("balanced", 1.5), ("aggressive", 1.28)):
        assert reward_warp(name, z3, ident, ident, z3, z3, z6)[0] == pytest.approx(total, abs=1e-6)
    # balanced, 1 m off, 90 deg off, v = 2 m/s (lambda_v = 0), all six commands at 0.5
    p, v, a = np.array([[0.0, 1.0, 0.0]]), np.array([[2.0, 0, 0]]), np.full((1, 6), 0.5)
    want = 0.4 * math.exp(-1) + 0.9 * math.exp(-(math.pi / 2) ** 2) + 0.2 * math.exp(-1.5)
    assert reward_warp("balanced", p, yaw90, ident, v, z3, a)[0] == pytest.approx(want, abs=1e-6)
    want_c = 0.2 * math.exp(-1) + 0.5 * math.exp(-(math.pi / 2) ** 2) + 0.05 * math.exp(-4) + 0.2 * math.exp(-1.5)
    assert reward_warp("conservative", p, yaw90, ident, v, z3, a)[0] == pytest.approx(want_c, abs=1e-6)
    # survey at the goal, level, at rest: r_p = 1 * (1 + 2) + 1 + 1, r_stable = 2
    assert reward_warp("survey", z3, ident, ident, z3, z3, z6)[0] == pytest.approx(5 * 5 + 2, abs=1e-5)
    # 2 m short of the goal along +x (p = x - x_g = (-2, 0, 0)), yaw 0.75 rad off the bearing: gate = e^-1
    p = np.array([[-2.0, 0.0, 0.0]])
    q = Rotation.from_euler("z", 0.75).as_quat()[None]
    w, a = np.array([[0.0, 0.0, 0.5]]), np.full((1, 6), 0.5)
    r_p = math.exp(-1) * (math.exp(-1) + 2.0) + math.exp(-(2 / 0.35) ** 2) + math.exp(-(2 / 0.12) ** 2)
    want = 5.0 * r_p + 1.0 * 2.0 - 0.10 * 4.0 - 0.10 * 0.25 - 0.08 * 1.5
    got = reward_warp("survey", p, q, ident, v, w, a)[0]
    assert got == pytest.approx(want, abs=1e-5)
    assert reward_numpy("survey", p, q, ident, v, w, a)[0] == pytest.approx(want, abs=1e-9)
    # the optional wide position term (0 in the paper's set): lambda_pw exp(-(2 m / 4 m)^2) on top
    wide = reward_spec("survey", "lambda_pw=5.0,pw_scale=4.0")
    assert reward_warp(wide, p, q, ident, v, w, a)[0] == pytest.approx(want + 5.0 * math.exp(-0.25), abs=1e-5)
    assert reward_numpy(wide, p, q, ident, v, w, a)[0] == pytest.approx(want + 5.0 * math.exp(-0.25), abs=1e-9)
    # within the gate distance the heading does not matter
    p = np.array([[-0.5, 0.0, 0.0]])
    q180 = Rotation.from_euler("z", 180, degrees=True).as_quat()[None]
    assert reward_warp("survey", p, q180, ident, z3, z3, z6)[0] == pytest.approx(
        reward_warp("survey", p, ident, ident, z3, z3, z6)[0], abs=1e-5)
    with pytest.raises(ValueError):
        reward_spec("nope")


@pytest.mark.parametrize("name", ["balanced", "survey"])
def test_env_reward_matches_reference(model, name):
    env = make_env(model, n=24, reward=name)
    a = actions(24, 4) * 2.0
    for _ in range(3):
        _, rew, done, _ = env.step(a)
    assert not done.any()
    s = env.states()
    gp, gq = env.goal_poses()
    want = reward_numpy(name, s[:, 0:3] - gp, s[:, 3:7], gq, s[:, 7:10], s[:, 10:13], a.clamp(-1, 1).numpy())
    np.testing.assert_allclose(rew.numpy(), want, atol=REWARD_TOL * 10, rtol=1e-5)


# -- domain randomisation and payload -------------------------------------------------------
def test_buoyancy_randomisation_statistics(model):
    n, frac, radius = 4000, 0.01, 0.01
    env = make_env(model, n=n, dr_volume_frac=frac, dr_cob_radius=radius)
    v0, cob0 = model.vehicle.volume, model.vehicle.cob_from_com
    vol, cob = env.buoyancy_values()
    assert np.all(np.abs(vol / v0 - 1.0) <= frac * (1 + 1e-5))
    assert stats.kstest((vol / v0 - 1.0) / frac, "uniform", args=(-1, 2)).pvalue > 1e-3
    d = cob.astype(np.float64) - cob0
    r = np.linalg.norm(d, axis=1)
    assert r.max() <= radius * (1 + 1e-4)
    assert stats.kstest((r / radius) ** 3, "uniform").pvalue > 1e-3  # radial CDF r^3: uniform in the ball
    sigma = radius / math.sqrt(5.0)  # std of one coordinate of a uniform ball point
    assert np.all(np.abs(d.mean(axis=0)) < 4 * sigma / math.sqrt(n))
    # resampled at every reset; only for the reset worlds
    env.reset(np.arange(n) < n // 2)
    vol2, cob2 = env.buoyancy_values()
    assert np.all(vol2[: n // 2] != vol[: n // 2]) and np.array_equal(vol2[n // 2:], vol[n // 2:])
    # the caller's model is untouched (the env widened a private copy)
    assert model.effect("buoyancy").values["volume"].shape == (1,)
    off = make_env(model, n=8, dr_volume_frac=0.0, dr_cob_radius=0.0)
    vol, cob = off.buoyancy_values()
    np.testing.assert_allclose(vol, v0, rtol=1e-7)
    np.testing.assert_allclose(cob, np.tile(cob0, (8, 1)), atol=1e-8)


def test_payload_parallel_axis(vehicle):
    base = MassProperties(vehicle.mass, np.zeros(3), vehicle.inertia, vehicle.volume, vehicle.cob_from_com)
    mp, r = 0.907, np.array([-0.35, 0.02, -0.05])
    out = payload_mass_properties(base, mp, r)
    m = vehicle.mass + mp
    c = mp * r / m
    assert out.mass == pytest.approx(m)
    np.testing.assert_allclose(out.com, c, atol=1e-12)
    # independent route: both parts' inertia about the body origin, then Steiner back to the new COM
    about_origin = vehicle.inertia + mp * (r @ r * np.eye(3) - np.outer(r, r))
    want = about_origin - m * (c @ c * np.eye(3) - np.outer(c, c))
    np.testing.assert_allclose(out.inertia, want, atol=1e-12)
    np.testing.assert_allclose(out.cob_from_com, vehicle.cob_from_com - c, atol=1e-12)  # COB fixed, COM moved
    assert out.volume == vehicle.volume
    # a payload with its own displaced volume moves the COB towards it
    vp = 0.0005
    out2 = payload_mass_properties(base, mp, r, volume=vp)
    cob_abs = (vehicle.volume * vehicle.cob_from_com + vp * r) / (vehicle.volume + vp)
    np.testing.assert_allclose(out2.cob_from_com, cob_abs - c, atol=1e-12)
    assert out2.volume == pytest.approx(vehicle.volume + vp)


def test_payload_in_env(model):
    env = make_env(model, n=4, payload_mass=0.907, dr_volume_frac=0.0, dr_cob_radius=0.0, spawn_tilt_range=0.0)
    mp = env.mass_properties
    np.testing.assert_allclose(env.sim.newton_model.body_mass.numpy(), 25.90 + 0.907, rtol=1e-6)
    np.testing.assert_allclose(env.sim.newton_model.body_com.numpy(), np.tile(mp.com, (4, 1)), atol=1e-7)
    np.testing.assert_allclose(env.sim.newton_model.body_inertia.numpy(), np.tile(mp.inertia, (4, 1, 1)), rtol=1e-6)
    assert mp.com[0] == pytest.approx(-0.35 * 0.907 / 26.807)
    vol, cob = env.buoyancy_values()
    np.testing.assert_allclose(cob, mp.cob_from_com, atol=1e-7)
    # the heavy stern sinks: nose-up (negative) pitch with the thrusters off
    for _ in range(50):
        env.step(torch.zeros(4, 6))
    pitch = Rotation.from_quat(env.states()[:, 3:7]).as_euler("ZYX")[:, 1]
    assert np.all(pitch < -0.01)


# -- PPO, checkpoints, export, evaluation ----------------------------------------------------
def test_short_ppo_run_learns_and_exports(model, tmp_path):
    from corl_warp.train.config import PolicyConfig, TrainConfig
    from corl_warp.train.evaluate import EvalConfig, evaluate
    from corl_warp.train.runner import train

    lines = []
    cfg = TrainConfig(env=PoseEnvConfig(num_envs=256, seed=0), iterations=20, out=str(tmp_path / "run"),
                      device="cpu", policy=PolicyConfig(obs_normalization=True), save_interval=10)
    res = train(cfg, model=model, print_fn=lambda *a, **k: lines.append(" ".join(map(str, a))))
    r = np.array([h["step_reward"] for h in res.history])
    assert len(r) == 20 and np.isfinite(r).all()
    # iteration 0 starts from rest; iterations 2-4 are the random policy's level
    assert r[-3:].mean() > r[2:5].mean() + 0.03, r
    assert sum(line.startswith("it ") for line in lines) == 20
    assert res.checkpoint.is_file() and (tmp_path / "run" / "model_10.pt").is_file()
    assert res.exported["jit"].is_file()
    events = [p for p in (tmp_path / "run").iterdir() if p.name.startswith("events.out.tfevents")]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(events[0]))
    acc.Reload()
    fails = acc.Scalars("Episode/fail_frac")  # per-episode figures, written by the trainer once per iteration
    assert len(fails) >= 10 and all(0.0 <= e.value <= 1.0 for e in fails)
    assert {"Metrics/step_reward", "Episode/final_pos_err", "Episode/success"} <= set(acc.Tags()["scalars"])
    # resume continues the iteration count
    cfg2 = TrainConfig(env=PoseEnvConfig(num_envs=64), iterations=1, out=str(tmp_path / "resumed"),
                       resume=str(res.checkpoint), device="cpu", policy=PolicyConfig(obs_normalization=True),
                       export=False)
    res2 = train(cfg2, model=model, print_fn=lambda *a, **k: None)
    assert res2.history[0]["it"] == 20 and res2.checkpoint.name == "model_20.pt"
    # the exported policy on held-out episodes
    report = evaluate(EvalConfig(policy=str(res.exported["jit"]), episodes=16, out=str(tmp_path / "eval.json"),
                                 device="cpu"), model=model)
    saved = json.loads((tmp_path / "eval.json").read_text())
    assert saved["episodes"] == 16 and 0.0 <= saved["success_rate"] <= 1.0
    for key in ("final_pos_err_m", "final_ori_err_deg", "control_effort_s"):
        assert set(saved[key]) >= {"mean", "median"}
    assert report["control_effort_s"]["mean"] > 0


def test_cli_commands_registered():
    from corl_warp.cli import build_parser

    parser = build_parser()
    a = parser.parse_args(["train", "--drag", "linear", "--reward", "survey", "--envs", "8", "--iterations", "2",
                           "--out", "x"])
    assert a.command == "train" and a.drag == "linear" and a.envs == 8
    b = parser.parse_args(["evaluate", "--policy", "p.pt", "--model", "m.toml", "--episodes", "3"])
    assert b.command == "evaluate" and b.episodes == 3


def test_reward_overrides():
    spec = reward_spec("balanced", "p_scale=3, lambda_p=0.5")
    assert spec.coeffs["p_scale"] == 3.0 and spec.coeffs["lambda_p"] == 0.5 and spec.coeffs["lambda_q"] == 0.9
    p = np.array([[0.0, 3.0, 0.0]])
    z3, ident, z6 = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]]), np.zeros((1, 6))
    want = 0.5 * math.exp(-1) + 0.9 + 0.2
    assert reward_warp(spec, p, ident, ident, z3, z3, z6)[0] == pytest.approx(want, abs=1e-6)
    assert reward_numpy(spec, p, ident, ident, z3, z3, z6)[0] == pytest.approx(want, abs=1e-12)
    for bad in ("p_scale", "nope=1", "p_scale=0"):
        with pytest.raises(ValueError):
            reward_spec("balanced", bad)


def test_reward_shaping_terms():
    """The wide and fine position Gaussians: off in the paper's sets, exact by hand when on."""
    for name in ("conservative", "balanced", "aggressive"):
        assert REWARDS[name][1]["lambda_pw"] == 0.0 and REWARDS[name][1]["lambda_pf"] == 0.0
    spec = reward_spec("balanced", "lambda_pw=1.0, pw_scale=3, lambda_pf=0.5, pf_scale=0.2")
    z3, ident, z6 = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]]), np.zeros((1, 6))
    for d in (0.0, 0.1, 0.3, 2.0):
        p = np.array([[0.0, 0.0, d]])
        want = (0.4 * math.exp(-d * d) + 0.9 + 0.2 + 1.0 * math.exp(-(d / 3) ** 2)
                + 0.5 * math.exp(-(d / 0.2) ** 2))
        assert reward_warp(spec, p, ident, ident, z3, z3, z6)[0] == pytest.approx(want, abs=1e-6)
        assert reward_numpy(spec, p, ident, ident, z3, z3, z6)[0] == pytest.approx(want, abs=1e-12)
    for bad in ("pw_scale=0", "pf_scale=-1"):
        with pytest.raises(ValueError):
            reward_spec("balanced", bad)


def test_reward_scale(model):
    """PPO gets reward_scale * reward; the logs keep the unscaled reward."""
    a = actions(8, seed=3)
    r1, r2 = [], []
    for scale, out in ((1.0, r1), (0.25, r2)):
        env = make_env(model, n=8, seed=4, reward_scale=scale)
        _, rew, _, extras = env.step(a)
        out += [rew, extras["log"]["Metrics/step_reward"]]
    torch.testing.assert_close(r2[0], 0.25 * r1[0])
    torch.testing.assert_close(r2[1], r1[1])
    with pytest.raises(ValueError):
        PoseEnvConfig(reward_scale=0.0).validate()


def test_std_cap_schedule(model, tmp_path):
    """final_std caps the action std from std_anneal_start on, down to final_std at the last iteration."""
    from corl_warp.train.config import PolicyConfig, PPOConfig, TrainConfig
    from corl_warp.train.runner import train

    cfg = TrainConfig(env=PoseEnvConfig(num_envs=32), iterations=4, out=str(tmp_path / "run"), device="cpu",
                      policy=PolicyConfig(init_std=0.8, final_std=0.1, std_anneal_start=0.5), export=False,
                      ppo=PPOConfig(num_steps_per_env=4, use_clipped_value_loss=False, entropy_coef=0.01))
    res = train(cfg, model=model, print_fn=lambda *a, **k: None)
    std = [h["action_std"] for h in res.history]  # as used in each iteration's last mini-batch (before the cap)
    assert std[0] > 0.7 and std[1] > 0.7 and std[2] > 0.7  # no cap before half-way
    assert std[3] == pytest.approx(0.45, abs=0.02)  # capped after iteration 2: half-way from ~0.8 to 0.1
    ckpt = torch.load(res.checkpoint, map_location="cpu", weights_only=False)
    std_param = [v for k, v in ckpt["actor_state_dict"].items() if k.endswith("std_param")][0]
    torch.testing.assert_close(std_param, torch.full_like(std_param, 0.1))
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["rsl_rl"]["algorithm"]["use_clipped_value_loss"] is False


def test_on_iteration_stops_training_and_in_memory_policy_matches_export(model, tmp_path):
    """on_iteration returning True ends training there (checkpoint + export), as bench_train uses it."""
    from corl_warp.train.config import PolicyConfig, PPOConfig, TrainConfig
    from corl_warp.train.runner import train

    seen, policies = [], []

    def hook(runner, rec):
        seen.append(rec["it"])
        policies.append(runner.alg.get_policy().as_jit().eval())
        return rec["it"] == 2

    cfg = TrainConfig(env=PoseEnvConfig(num_envs=32), iterations=10, ppo=PPOConfig(num_steps_per_env=4),
                      out=str(tmp_path / "run"), device="cpu", policy=PolicyConfig(obs_normalization=True))
    res = train(cfg, model=model, print_fn=lambda *a, **k: None, on_iteration=hook)
    assert seen == [0, 1, 2] and len(res.history) == 3 and not res.interrupted
    assert res.checkpoint.name == "model_2.pt" and res.checkpoint.is_file()
    exported = torch.jit.load(str(res.exported["jit"]))
    obs = torch.randn(8, 17, generator=torch.Generator().manual_seed(3))
    with torch.inference_mode():
        torch.testing.assert_close(policies[-1](obs), exported(obs))


def test_std_cap_reaches_final_std_at_std_anneal_end(model, tmp_path):
    """std_anneal_end: the cap reaches final_std at that fraction of the iterations, then stays there."""
    from corl_warp.train.config import PolicyConfig, PPOConfig, TrainConfig
    from corl_warp.train.runner import train

    cfg = TrainConfig(env=PoseEnvConfig(num_envs=32), iterations=4, out=str(tmp_path / "run"), device="cpu",
                      policy=PolicyConfig(init_std=0.8, final_std=0.1, std_anneal_start=0.25, std_anneal_end=0.5),
                      export=False,
                      ppo=PPOConfig(num_steps_per_env=4, use_clipped_value_loss=False, entropy_coef=0.01))
    res = train(cfg, model=model, print_fn=lambda *a, **k: None)
    std = [h["action_std"] for h in res.history]
    assert std[0] > 0.7 and std[1] > 0.7  # the cap starts after iteration 1 (k = 1) ...
    assert std[2] == pytest.approx(0.1, abs=0.02) and std[3] == pytest.approx(0.1, abs=0.02)  # ... and is final at once
    ckpt = torch.load(res.checkpoint, map_location="cpu", weights_only=False)
    std_param = [v for k, v in ckpt["actor_state_dict"].items() if k.endswith("std_param")][0]
    assert float(std_param.max()) <= 0.1 + 1e-6 and float(std_param.min()) > 0.09  # capped (an update may go below)


def test_other_rsl_rl_major_version_is_refused_with_the_fix(monkeypatch):
    """The trainer subclasses rsl-rl 6.x's runner, PPO and Logger (5.x differs): say so, with the fix."""
    import importlib.metadata

    from corl_warp.errors import InputError
    from corl_warp.train import runner

    runner._check_rsl_rl_version()  # the installed one is supported
    monkeypatch.setattr(importlib.metadata, "version", lambda name: "5.5.1")
    with pytest.raises(InputError, match=r"needs rsl-rl-lib 6\.x, found 5\.5\.1.*<7"):
        runner._check_rsl_rl_version()


def test_ppo_settings_and_top_level_names_import_without_warp():
    """corl_warp's top-level names load on first use, so the PPO settings (and bench_ppo_host.py)
    work where Warp is absent; the names themselves still resolve."""
    import subprocess
    import sys

    code = ("import sys; sys.modules['warp'] = None\n"
            "from corl_warp.train.config import TrainConfig, ppo_train_cfg\n"
            "assert ppo_train_cfg(TrainConfig())['algorithm']['num_mini_batches'] == 4\n"
            "import corl_warp; assert 'InputError' in dir(corl_warp); corl_warp.InputError\n"
            "try:\n    corl_warp.Simulator\nexcept ImportError:\n    print('needs warp')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "needs warp"
    import corl_warp
    from corl_warp.simulator import Simulator

    assert corl_warp.Simulator is Simulator
    with pytest.raises(AttributeError):
        corl_warp.no_such_name  # noqa: B018
