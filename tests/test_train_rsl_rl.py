"""The trainer's pieces on rsl-rl 6: PosePPO against rsl-rl's own PPO, the fused-Adam swap, the live-view
VecEnv wrapper, the configuration (CLI defaults, overrides, the main job's deviations) and the safe resume."""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import io
from pathlib import Path

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from corl_warp.errors import InputError
from corl_warp.train.config import (PolicyConfig, PoseEnvConfig, PPOConfig, TrainConfig, apply_overrides,
                                    config_fields, get_field, ppo_train_cfg)

REPO = Path(__file__).resolve().parents[1]
PARAM_TOL = 1e-6  # [-] parameters after one update, fused vs default Adam (float32 rounding)
LOSS_RTOL = 1e-5  # mean losses over the update's 20 mini-batches, fused vs default Adam
NUM_ENVS, NUM_OBS, NUM_ACTIONS, STEPS = 64, 17, 6, 8


class StubEnv(VecEnv):
    """A torch-only VecEnv of the pose task's shapes (random observations and rewards, seeded)."""

    def __init__(self, num_envs=NUM_ENVS, seed=0):
        self.num_envs, self.num_actions, self.max_episode_length = num_envs, NUM_ACTIONS, 50
        self.device, self.cfg = "cpu", {"stub": True}
        self._len = torch.zeros(num_envs, dtype=torch.int32)
        self.g = torch.Generator().manual_seed(seed)
        self._obs = torch.randn(num_envs, NUM_OBS, generator=self.g)
        self.steps = 0

    @property
    def episode_length_buf(self):
        return self._len

    @episode_length_buf.setter
    def episode_length_buf(self, value):
        self._len.copy_(value)

    def get_observations(self):
        return TensorDict({"policy": self._obs.clone()}, batch_size=[self.num_envs])

    def step(self, actions):
        self.steps += 1
        self._len += 1
        time_out = self._len >= self.max_episode_length
        self._len.masked_fill_(time_out, 0)
        self._obs = torch.randn(self.num_envs, NUM_OBS, generator=self.g)
        rew = torch.randn(self.num_envs, generator=self.g) - 0.1 * actions.square().sum(1)
        return self.get_observations(), rew, time_out.clone(), {"time_outs": time_out.clone(), "log": {}}

    def episode_stats(self, reset=True):
        return {"stub": self.steps}


def build_alg(class_name: str, fused: bool | None = None, seed: int = 0, obs_normalization: bool = True,
              cuda_graph: bool | None = None, parallel_critic: bool | None = None):
    cfg = ppo_train_cfg(TrainConfig(ppo=PPOConfig(num_steps_per_env=STEPS, fused_adam=fused, cuda_graph=cuda_graph,
                                                  parallel_critic=parallel_critic),
                                    policy=PolicyConfig(obs_normalization=obs_normalization)))
    if class_name == "PPO":  # rsl-rl's own: without the subclass's arguments
        for key in ("fused_adam", "std_cap", "cuda_graph", "parallel_critic"):
            del cfg["algorithm"][key]
    cfg["algorithm"]["class_name"] = class_name
    cfg["multi_gpu"] = None
    env = StubEnv()
    torch.manual_seed(seed)
    with contextlib.redirect_stdout(io.StringIO()):
        return PPO.construct_algorithm(env.get_observations(), env, cfg, "cpu")


def _manual_rollout(alg, env):
    """rsl-rl's runner loop, written out: act, step, process_env_step per step, then the returns."""
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(STEPS):
            actions = alg.act(obs)
            obs, rew, dones, extras = env.step(actions)
            alg.process_env_step(obs, rew, dones, extras)
        alg.compute_returns(obs)


def rollout_and_update(alg, seed: int = 1):
    """A fixed batch (observations, rewards, dones, time-outs from one seed), then one PPO update."""
    torch.manual_seed(seed + 1)  # action sampling
    _manual_rollout(alg, StubEnv(seed=seed))
    torch.manual_seed(seed + 2)  # mini-batch permutation
    return alg.update()


def params(alg):
    return [p.detach().clone() for p in list(alg.actor.parameters()) + list(alg.critic.parameters())]


@pytest.mark.parametrize("parallel_critic", [False, True])
def test_pose_ppo_update_equals_rsl_rl_ppo_update(parallel_critic):
    """PosePPO's device-only update (eager on the CPU; the code its CUDA graph captures) is rsl-rl 6's:
    parameters bit for bit with the default Adam, and to float32 rounding with torch's fused Adam (the
    CUDA default, run here with the CPU kernel); with the critic's share on a second thread or on the
    same one. The captured update on CUDA: tests/gpu."""
    ref = build_alg("PPO")
    ours = build_alg("corl_warp.train.ppo:PosePPO", fused=False, parallel_critic=parallel_critic)
    fused = build_alg("corl_warp.train.ppo:PosePPO", fused=True, parallel_critic=parallel_critic)
    assert (ours._critic_thread is not None) == parallel_critic
    assert type(ref.optimizer) is torch.optim.Adam and not ref.optimizer.defaults.get("fused")
    assert fused.optimizer.defaults["fused"] and not ours.optimizer.defaults.get("fused")
    for alg in (ours, fused):
        for a, b in zip(params(ref), params(alg)):
            assert torch.equal(a, b)  # the same initial networks
    before = params(ref)
    out_ref, out_ours, out_fused = (rollout_and_update(a) for a in (ref, ours, fused))
    assert out_ours[1] == out_ref[1]  # learning rate and std, exactly
    for k, v in out_ref[0].items():  # mean losses: summed on the device in float32, rsl-rl's in Python floats
        assert out_ours[0][k] == pytest.approx(v, rel=1e-6, abs=1e-8), k
    losses_ref, stats_ref = out_ref
    assert set(losses_ref) == {"value", "surrogate", "entropy"}
    assert set(stats_ref) == {"Optimizer/learning_rate", "Model/mean_policy_std"}
    for k, v in losses_ref.items():
        assert out_fused[0][k] == pytest.approx(v, rel=LOSS_RTOL, abs=1e-7), k
    assert out_fused[1]["Optimizer/learning_rate"] == stats_ref["Optimizer/learning_rate"]
    moved = max(float((a - b).abs().max()) for a, b in zip(before, params(ref)))
    assert moved > 1e-4, "the update moved the parameters"
    for a, b, c in zip(params(ref), params(ours), params(fused)):
        assert torch.equal(a, b)
        torch.testing.assert_close(c, a, rtol=0, atol=PARAM_TOL)


def test_fused_adam_swap_keeps_the_update_and_the_learning_rate():
    """The trainer's CUDA swap to torch's fused Adam (checked here with the CPU fused kernel)."""
    ref = build_alg("corl_warp.train.ppo:PosePPO", fused=False, obs_normalization=False)
    alg = build_alg("corl_warp.train.ppo:PosePPO", fused=True, obs_normalization=False)
    opt = alg.optimizer
    assert opt.defaults["fused"] and opt.param_groups[0]["lr"] == PPOConfig().learning_rate
    assert {id(p) for g in opt.param_groups for p in g["params"]} == {id(p) for p in params_of(alg)}
    obs = TensorDict({"policy": torch.randn(16, NUM_OBS, generator=torch.Generator().manual_seed(4))},
                     batch_size=[16])
    for k in range(5):
        for a in (ref, alg):
            for g in a.optimizer.param_groups:  # rsl-rl's adaptive schedule writes the lr into the groups
                g["lr"] = 3e-3 * (k + 1)
            a.optimizer.zero_grad()
            ((a.actor(obs) ** 2).mean() + (a.critic(obs) ** 2).mean()).backward()
            a.optimizer.step()
    for a, b in zip(params(ref), params(alg)):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    # a checkpoint of a non-fused optimizer (rsl-rl's) loaded on resume: the optimizer stays fused
    alg.load(ref.save(), None, True)
    assert alg.optimizer is opt and all(g["fused"] for g in opt.param_groups)
    assert opt.param_groups[0]["lr"] == pytest.approx(1.5e-2) and alg.learning_rate == pytest.approx(1.5e-2)


def params_of(alg):
    return list(alg.actor.parameters()) + list(alg.critic.parameters())


def test_std_cap_bound_is_linear_then_constant():
    from corl_warp.train.ppo import std_cap_bound

    # the cap falls from 0.8 after update 1 to 0.1 at update 3, in equal steps, then stays
    assert [std_cap_bound(k, 2, 3, 0.8, 0.1) for k in (2, 3, 4, 9)] == pytest.approx([0.45, 0.1, 0.1, 0.1])
    assert std_cap_bound(5, 5, 5, 0.8, 0.1) == pytest.approx(0.1)  # a schedule of one update: final at once


def test_render_wrapper_forwards_the_vec_env_and_calls_the_render_hook():
    from corl_warp.train.wrappers import RenderWrapper

    inner = StubEnv(num_envs=5)
    seen = []
    env = RenderWrapper(inner, lambda e: seen.append((e, e.steps)), every=3)
    assert isinstance(env, VecEnv)
    for name in ("num_envs", "num_actions", "max_episode_length", "device", "cfg", "episode_length_buf"):
        assert getattr(env, name) is getattr(inner, name), name
    assert env.episode_stats() == {"stub": 0} and env.g is inner.g  # anything else is the inner env's
    new = torch.randint(0, 50, (5,), dtype=torch.int32)
    env.episode_length_buf = new  # what rsl-rl does at the start of learn()
    assert torch.equal(inner.episode_length_buf, new) and "episode_length_buf" not in vars(env)
    torch.testing.assert_close(env.get_observations()["policy"], inner._obs)
    for k in range(7):
        out = env.step(torch.zeros(5, NUM_ACTIONS))
        torch.testing.assert_close(out[0]["policy"], inner._obs)
        assert out[1].shape == (5,) and out[2].shape == (5,) and "time_outs" in out[3]
    assert inner.steps == 7 and env.steps == 7
    assert [(e is inner, s) for e, s in seen] == [(True, 3), (True, 6)]  # after steps 3 and 6, with the inner env


def test_runner_trains_through_the_wrapper_and_logs_one_record_per_iteration():
    from corl_warp.train.runner import PoseRunner
    from corl_warp.train.wrappers import RenderWrapper

    renders, records, lines = [], [], []
    env = RenderWrapper(StubEnv(num_envs=8), lambda e: renders.append(e.steps), every=4)
    cfg = ppo_train_cfg(TrainConfig(ppo=PPOConfig(num_steps_per_env=STEPS)))
    torch.manual_seed(0)
    runner = PoseRunner(env, cfg, None, "cpu", print_fn=lambda *a, **k: lines.append(a), on_record=records.append)
    runner.learn(num_learning_iterations=3, init_at_random_ep_len=True)
    assert [r["it"] for r in records] == [0, 1, 2] and runner.current_learning_iteration == 2
    assert renders == list(range(4, 3 * STEPS + 1, 4))
    assert all(r["learning_rate"] > 0 and r["action_std"] > 0 and r["collect_s"] > 0 for r in records)
    assert len(lines) == 3 and runner.logger.history == records


def test_resume_loads_weights_only(tmp_path):
    """A checkpoint is read with torch.load(weights_only=True): rsl-rl's own files load, a file that would
    unpickle a Python object is refused, with its name, before the object is built."""
    from corl_warp.train.runner import PoseRunner

    cfg = ppo_train_cfg(TrainConfig(ppo=PPOConfig(num_steps_per_env=STEPS)))
    runner = PoseRunner(StubEnv(), cfg, None, "cpu", print_fn=lambda *a, **k: None)
    runner.learn(num_learning_iterations=2)
    runner.save(str(tmp_path / "model_1.pt"))
    other = PoseRunner(StubEnv(), cfg, None, "cpu", print_fn=lambda *a, **k: None)
    other.load(str(tmp_path / "model_1.pt"))
    assert other.current_learning_iteration == 1
    for a, b in zip(params_of(runner.alg), params_of(other.alg)):
        assert torch.equal(a, b)

    bad = runner.alg.save()
    bad.update(iter=7, infos=Payload())
    torch.save(bad, tmp_path / "bad.pt")
    UNPICKLED.clear()
    with pytest.raises(InputError, match="bad.pt"):
        other.load(str(tmp_path / "bad.pt"))
    assert UNPICKLED == []
    torch.load(tmp_path / "bad.pt", weights_only=False)  # the payload is live: a full unpickling runs it
    assert UNPICKLED == ["ran"]


UNPICKLED: list = []


def _unpickled(tag):
    UNPICKLED.append(tag)


class Payload:
    """An object whose unpickling runs code (appends to UNPICKLED)."""

    def __reduce__(self):
        return (_unpickled, ("ran",))


# -- configuration ----------------------------------------------------------------------------------
def test_cli_defaults_are_the_dataclass_defaults():
    from corl_warp.cli import build_parser
    from corl_warp.cli.train import OPTIONS, config_from_args

    parser = build_parser()
    args = parser.parse_args(["train"])
    defaults = TrainConfig()
    for flag, path, _, _ in OPTIONS:
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        want = get_field(defaults, path)
        assert (tuple(value) if isinstance(value, list) else value) == want, flag
    assert config_from_args(args) == defaults
    # every flag reaches its field, and --set any other field
    args = parser.parse_args(["--device", "cpu", "train", "--envs", "8", "--no-value-clip", "--obs-normalization",
                              "--hidden", "32", "16", "--final-std", "0.05", "--seed", "3", "--no-export",
                              "--view-every", "7", "--set", "ppo.desired_kl=0.02", "spawn_radius=3"])
    cfg = config_from_args(args)
    assert cfg.env.num_envs == 8 and cfg.env.seed == 3 and cfg.device == "cpu" and cfg.export is False
    assert cfg.ppo.use_clipped_value_loss is False and cfg.policy.obs_normalization is True
    assert cfg.policy.hidden_dims == (32, 16) and cfg.policy.final_std == 0.05 and cfg.view.every == 7
    assert cfg.ppo.desired_kl == 0.02 and cfg.env.spawn_radius == 3.0
    assert {p for _, p, _, _ in OPTIONS} <= set(config_fields())


def test_overrides_parse_by_field_type_and_name_the_bad_key():
    cfg = apply_overrides(TrainConfig(), ["std_anneal_start=0.3", "ppo.fused_adam=true", "final_std=none",
                                          "hidden_dims=32,32", "env.num_envs=8", "model=none"])
    assert cfg.policy.std_anneal_start == 0.3 and cfg.ppo.fused_adam is True and cfg.policy.final_std is None
    assert cfg.policy.hidden_dims == (32, 32) and cfg.env.num_envs == 8 and cfg.model is None
    assert TrainConfig() == TrainConfig(), "the input is not modified"
    with pytest.raises(InputError, match="seed_typo"):
        apply_overrides(TrainConfig(), ["seed_typo=1"])
    with pytest.raises(InputError, match="expected a value of type int"):
        apply_overrides(TrainConfig(), ["iterations=many"])
    with pytest.raises(InputError, match="PATH=VALUE"):
        apply_overrides(TrainConfig(), ["iterations"])


def test_main_job_states_only_its_changes_to_the_defaults():
    """examples/train_sdm.py's main job: TrainConfig's defaults except its own documented changes."""
    spec = importlib.util.spec_from_file_location("train_sdm_example", REPO / "examples" / "train_sdm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    job, base = mod.main_job_config(), TrainConfig()
    changed = {p for p in config_fields() if get_field(job, p) != get_field(base, p)}
    assert changed == {"iterations", "env.num_envs", "env.reward_overrides", "policy.obs_normalization",
                       "policy.init_std", "policy.final_std", "ppo.entropy_coef", "ppo.use_clipped_value_loss",
                       "ppo.desired_kl"}
    assert (job.iterations, job.env.num_envs, job.policy.final_std, job.ppo.desired_kl) == (700, 1024, 0.05, 0.02)
    # the paper's PPO, as rsl-rl receives it
    alg = ppo_train_cfg(job)["algorithm"]
    assert (alg["num_learning_epochs"], alg["num_mini_batches"], alg["schedule"], alg["learning_rate"],
            alg["gamma"]) == (5, 4, "adaptive", 5e-4, 0.99)
    assert alg["std_cap"] == {"final_std": 0.05, "start": 0.5, "end": 1.0, "updates": 700}
    assert alg["desired_kl"] == 0.02


def test_env_config_default_worlds_follow_the_device():
    from corl_warp.train.config import CPU_DEFAULT_ENVS, default_num_envs

    assert PoseEnvConfig().num_envs is None and default_num_envs("cpu") == CPU_DEFAULT_ENVS == 1024
    assert default_num_envs("cuda:0") == 10_000
    assert dataclasses.asdict(TrainConfig())["env"] == dataclasses.asdict(PoseEnvConfig())


def test_ctrl_c_saves_a_checkpoint_that_resumes(tmp_path):
    """A KeyboardInterrupt during training (Ctrl-C; SIGTERM on the command line) saves the last finished
    iteration's checkpoint, and training resumes from it."""
    from corl_warp import model_from_effects
    from corl_warp.train.runner import train

    def interrupt(runner, rec):
        if rec["it"] == 1:
            raise KeyboardInterrupt

    model = model_from_effects(["buoyancy", "inertia_box"])
    cfg = TrainConfig(env=PoseEnvConfig(num_envs=16), iterations=5, ppo=PPOConfig(num_steps_per_env=4),
                      out=str(tmp_path / "run"), device="cpu", export=False)
    res = train(cfg, model=model, print_fn=lambda *a, **k: None, on_iteration=interrupt)
    assert res.interrupted and res.checkpoint.name == "model_1.pt" and len(res.history) == 2
    saved = torch.load(res.checkpoint, weights_only=True)
    assert saved["iter"] == 1
    res2 = train(dataclasses.replace(cfg, out=str(tmp_path / "resumed"), iterations=1, resume=str(res.checkpoint)),
                 model=model, print_fn=lambda *a, **k: None)
    assert not res2.interrupted and [r["it"] for r in res2.history] == [2]


def test_one_load_policy_for_evaluation_and_viewer(tmp_path):
    """train.policy.load_policy reads TorchScript only; the viewer's controller is built on it."""
    import numpy as np

    from corl_warp.train.policy import load_policy
    from corl_warp.viewer.live import policy_controller

    class Gain(torch.nn.Module):
        def forward(self, obs):
            return 3.0 * obs[:, :6]

    torch.jit.script(Gain()).save(str(tmp_path / "policy.pt"))
    net = load_policy(tmp_path / "policy.pt")
    obs = np.linspace(-1, 1, 2 * NUM_OBS, dtype=np.float32).reshape(2, NUM_OBS)
    torch.testing.assert_close(net(torch.as_tensor(obs)), 3.0 * torch.as_tensor(obs[:, :NUM_ACTIONS]))
    np.testing.assert_allclose(policy_controller(tmp_path / "policy.pt")(obs), np.clip(3 * obs[:, :NUM_ACTIONS], -1, 1))
    np.testing.assert_allclose(policy_controller(net)(obs[0]), np.clip(3 * obs[:1, :NUM_ACTIONS], -1, 1))
    torch.save({"actor_state_dict": {}}, tmp_path / "model_3.pt")  # a checkpoint is not a policy
    with pytest.raises(InputError, match=r"model_3\.pt: not a TorchScript policy.*exported/policy\.pt"):
        load_policy(tmp_path / "model_3.pt")
    with pytest.raises(InputError, match="does not exist"):
        policy_controller(tmp_path / "nope.pt")


def test_std_cap_clock_is_kept_in_the_checkpoint(tmp_path):
    """A resumed PosePPO continues the cap schedule: the clock (updates run, the std it started from) comes
    back from the checkpoint, so the bound after the resume is the one an uninterrupted run would apply."""
    from corl_warp.train.ppo import std_cap_bound
    from corl_warp.train.runner import PoseRunner

    cfg = ppo_train_cfg(TrainConfig(iterations=6, ppo=PPOConfig(num_steps_per_env=STEPS),
                                    policy=PolicyConfig(init_std=1.0, final_std=0.1, std_anneal_start=0.0,
                                                        std_anneal_end=1.0)))
    quiet = dict(print_fn=lambda *a, **k: None)
    runner = PoseRunner(StubEnv(), cfg, None, "cpu", **quiet)
    runner.learn(num_learning_iterations=3)
    runner.save(str(tmp_path / "model_2.pt"))
    start = runner.alg._cap["from"]
    other = PoseRunner(StubEnv(), cfg, None, "cpu", **quiet)
    other.load(str(tmp_path / "model_2.pt"))
    assert other.alg.num_updates == 3 and other.alg._cap["from"] == pytest.approx(start)
    other.learn(num_learning_iterations=1)
    std = float(other.alg.get_policy().distribution.std_param.detach().max())
    assert std <= std_cap_bound(3, 0, 5, start, 0.1) + 1e-6  # the 4th update's bound of the 6-update schedule


def test_rollout_fills_the_storage_as_rsl_rls_loop_does():
    """The trainer's Rollout (run eagerly here; the code a CUDA graph records) against rsl-rl's loop."""
    from corl_warp.train.collect import Rollout

    ref, ours = build_alg("corl_warp.train.ppo:PosePPO"), build_alg("corl_warp.train.ppo:PosePPO")
    torch.manual_seed(5)
    _manual_rollout(ref, StubEnv(seed=3))
    torch.manual_seed(5)
    rollout = Rollout(ours, StubEnv(seed=3), STEPS)
    assert not rollout.cuda_graph  # the CPU
    rollout.run()
    for name in ("actions", "rewards", "dones", "values", "actions_log_prob", "returns", "advantages"):
        assert torch.equal(getattr(ours.storage, name), getattr(ref.storage, name)), name
    assert torch.equal(ours.storage.observations["policy"], ref.storage.observations["policy"])
    assert len(rollout._steps) == STEPS


def test_rollout_whose_capture_fails_says_why_and_runs_eagerly():
    from corl_warp.train.collect import Rollout

    alg = build_alg("corl_warp.train.ppo:PosePPO")
    rollout = Rollout(alg, StubEnv(seed=3), STEPS, warmup=0)
    rollout.cuda_graph = True  # as on CUDA; the capture then fails

    def fail():
        alg.storage.step = 3  # a capture pass that got part way
        raise RuntimeError("operation not permitted when stream is capturing")

    rollout._capture = fail
    with pytest.warns(RuntimeWarning, match="could not be captured.*not permitted.*run eagerly"):
        rollout.run()
    assert not rollout.cuda_graph and "RuntimeError" in rollout.failure
    assert alg.storage.step == STEPS  # this iteration's rollout, run eagerly from the start
    assert torch.isfinite(alg.storage.returns).all() and alg.storage.returns.abs().sum() > 0
    alg.update()
    rollout.run()  # later iterations: eager, no warning


def test_parallel_critic_default_follows_the_free_cores(monkeypatch):
    """On the CPU the critic's share runs on a second thread only where the process has at least twice as
    many cores as torch's threads (a second thread on a busy core only slows both)."""
    from corl_warp.train import ppo as ppo_mod

    threads = torch.get_num_threads()
    for cores, expected in ((2 * threads, True), (2 * threads - 1, False)):
        monkeypatch.setattr(ppo_mod.os, "sched_getaffinity", lambda pid, n=cores: set(range(n)), raising=False)
        assert ppo_mod.spare_cores() is expected
        assert (build_alg("corl_warp.train.ppo:PosePPO")._critic_thread is not None) is expected
