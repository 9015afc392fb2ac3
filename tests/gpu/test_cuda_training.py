"""The captured PPO iteration on CUDA (skipped elsewhere): the update captured in a CUDA graph against
rsl-rl's own update on the same batches, and training with the captured rollout and update against the
same training run eagerly."""

import contextlib
import io

import pytest
import torch

wp = pytest.importorskip("warp")
wp.init()
if not (wp.is_cuda_available() and torch.cuda.is_available()):
    pytest.skip("no CUDA device", allow_module_level=True)

from rsl_rl.algorithms import PPO  # noqa: E402
from rsl_rl.env import VecEnv  # noqa: E402
from rsl_rl.storage import RolloutStorage  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from corl_warp.train.config import PolicyConfig, PoseEnvConfig, PPOConfig, TrainConfig, ppo_train_cfg  # noqa: E402

DEV = "cuda:0"
N, OBS, ACT, STEPS = 512, 17, 6, 8
TOL = 1e-5  # parameters and mean losses, captured update (fused Adam, float32 lr) vs rsl-rl's (default Adam)


class ShapeEnv(VecEnv):
    """Only the shapes rsl-rl's constructor reads."""

    def __init__(self):
        self.num_envs, self.num_actions, self.max_episode_length, self.device, self.cfg = N, ACT, 50, DEV, {}
        self.episode_length_buf = torch.zeros(N, dtype=torch.int32, device=DEV)

    def get_observations(self):
        return TensorDict({"policy": torch.zeros(N, OBS, device=DEV)}, batch_size=[N], device=DEV)

    def step(self, actions):
        raise NotImplementedError


def build(class_name, **extra):
    cfg = ppo_train_cfg(TrainConfig(ppo=PPOConfig(num_steps_per_env=STEPS), policy=PolicyConfig(obs_normalization=True)))
    cfg["algorithm"]["class_name"] = class_name
    if class_name == "PPO":
        for k in ("fused_adam", "std_cap", "cuda_graph"):
            del cfg["algorithm"][k]
    else:
        cfg["algorithm"].update(extra)
    cfg["multi_gpu"] = None
    env = ShapeEnv()
    torch.manual_seed(0)
    with contextlib.redirect_stdout(io.StringIO()):
        return PPO.construct_algorithm(env.get_observations(), env, cfg, DEV)


def fixed_batch(seed):
    g = torch.Generator(device=DEV).manual_seed(seed)
    r = lambda *s: torch.randn(*s, device=DEV, generator=g)  # noqa: E731
    return {"obs": r(STEPS + 1, N, OBS), "actions": r(STEPS, N, ACT), "values": r(STEPS, N, 1) * 5,
            "logp": -r(STEPS, N).abs() * 3, "mu": r(STEPS, N, ACT) * 0.5, "sigma": 0.3 + 0.2 * r(STEPS, N, ACT).abs(),
            "rewards": r(STEPS, N), "dones": (r(STEPS, N) > 1.5)}


def fill(alg, b):
    """The same stored rollout for every algorithm (not sampled from its networks), then its returns."""
    with torch.inference_mode():
        for k in range(STEPS):
            t = RolloutStorage.Transition()
            t.observations = TensorDict({"policy": b["obs"][k]}, batch_size=[N], device=DEV)
            t.actions, t.values, t.actions_log_prob = b["actions"][k], b["values"][k], b["logp"][k]
            t.distribution_params = (b["mu"][k], b["sigma"][k])
            t.rewards, t.dones, t.hidden_states = b["rewards"][k], b["dones"][k], (None, None)
            alg.storage.add_transition(t)
        alg.compute_returns(TensorDict({"policy": b["obs"][STEPS]}, batch_size=[N], device=DEV))


def params(alg):
    return [p.detach().clone() for p in list(alg.actor.parameters()) + list(alg.critic.parameters())]


def test_captured_update_equals_rsl_rl_update():
    ref = build("PPO")
    ours = build("corl_warp.train.ppo:PosePPO", cuda_graph=True, fused_adam=True)
    assert ours.cuda_graph and ours.optimizer.defaults["fused"]
    for a, b in zip(params(ref), params(ours)):
        assert torch.equal(a, b)
    for it in range(6):  # 3 eager warm-ups, the capture, then replays
        batch = fixed_batch(100 + it)
        outs = []
        for alg in (ref, ours):
            fill(alg, batch)
            torch.manual_seed(7 + it)  # the mini-batch permutation
            outs.append(alg.update())
        (l_ref, s_ref), (l_ours, s_ours) = outs
        for k in l_ref:
            assert l_ours[k] == pytest.approx(l_ref[k], rel=TOL, abs=TOL), (it, k)
        assert s_ours["Optimizer/learning_rate"] == pytest.approx(s_ref["Optimizer/learning_rate"], rel=1e-6)
        assert s_ours["Model/mean_policy_std"] == pytest.approx(s_ref["Model/mean_policy_std"], rel=TOL)
        for a, b in zip(params(ref), params(ours)):
            torch.testing.assert_close(b, a, rtol=0, atol=TOL)
    assert ours._update_graph is not None and ours._update_graph.graph is not None  # replayed, not eager
    moved = max(float((a - b).abs().max()) for a, b in zip(params(build("PPO")), params(ref)))
    assert moved > 1e-3


def test_training_with_captured_iterations_follows_the_eager_training(tmp_path):
    from corl_warp.train.runner import train

    histories, graphs, counters = [], [], []

    def spy(runner, rec):
        graphs.append(runner.alg._update_graph is not None)
        counters.append(int(runner.env._seed_counter.numpy()[0]))

    for graph in (False, True):
        cfg = TrainConfig(drag="box", iterations=8, out=str(tmp_path / f"g{graph}"), device=DEV, export=False,
                          env=PoseEnvConfig(num_envs=2048, seed=2), ppo=PPOConfig(cuda_graph=graph))
        res = train(cfg, print_fn=lambda *a, **k: None, on_iteration=spy)
        histories.append(res.history)
    assert graphs[-1] and not graphs[0]
    eager, captured = histories
    for a, b in zip(eager, captured):  # the same seeds and kernels; float rounding of the optimizer only
        assert b["step_reward"] == pytest.approx(a["step_reward"], rel=1e-3), a["it"]
        assert b["pos_err"] == pytest.approx(a["pos_err"], rel=1e-3), a["it"]
        assert b["learning_rate"] == pytest.approx(a["learning_rate"], rel=1e-3), a["it"]
    # every replayed step advanced the device's seed counter (one reset, then 24 steps per iteration)
    assert counters[8:] == [1 + 24 * (k + 1) for k in range(8)]


def test_a_failed_capture_leaves_the_generator_usable():
    """A capture that fails (here: a host read inside it) leaves torch's CUDA generator in capture mode;
    recover_generator takes it out, and seeded draws are reproducible again."""
    from corl_warp.train.graphs import recover_generator

    x = torch.ones(3, device=DEV)
    graph = torch.cuda.CUDAGraph()
    with pytest.raises(Exception):  # noqa: B017, PT011 - torch raises RuntimeError or AcceleratorError
        with torch.cuda.graph(graph):
            torch.randn(3, device=DEV)
            float(x.sum())  # not capturable: a read back to the host
    try:
        torch.randn(3, device=DEV)
        broken = False
    except RuntimeError:
        broken = True
    print(f"\ngenerator unusable after the failed capture, before recovery: {broken}")
    recover_generator(DEV)
    torch.manual_seed(3)
    a = torch.randn(1000, device=DEV)
    torch.manual_seed(3)
    b = torch.randn(1000, device=DEV)
    assert torch.equal(a, b) and torch.isfinite(a).all() and float(a.std()) == pytest.approx(1.0, abs=0.15)
