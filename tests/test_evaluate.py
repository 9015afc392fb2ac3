"""Held-out evaluation: each world's figures are those of its first episode, taken without per-step host
reads (the loop's only reads are its every-CHECK_EVERY-steps "all ended?" checks).

The reference is the plain bookkeeping: step the same env with the same policy, and at each step copy
the figures of the worlds whose first episode just ended (boolean indexing, as written by hand)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from corl_warp import assets
from corl_warp.model import load_model
from corl_warp.train.config import PoseEnvConfig
from corl_warp.train.env import FAIL_RANGE, AUVPoseEnv
from corl_warp.train.evaluate import CHECK_EVERY, EvalConfig, evaluate

from test_capture_ready import HostAudit

N = 48


class Pushy(torch.nn.Module):
    """A fixed policy that drives most worlds out of the fail radius at different times and holds others."""

    def __init__(self):
        super().__init__()
        g = torch.Generator().manual_seed(3)
        self.w = torch.nn.Parameter(torch.randn(17, 6, generator=g), requires_grad=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return 0.9 + 0.1 * torch.tanh(obs @ self.w)  # near full thrust: some worlds leave


@pytest.fixture(scope="module")
def model():
    return load_model(assets.BOX_MODEL)


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("policy") / "pushy.pt"
    torch.jit.script(Pushy()).save(str(path))
    return path


def _reference(model, policy, cfg: EvalConfig) -> dict:
    env = AUVPoseEnv(model, PoseEnvConfig(num_envs=cfg.episodes, seed=cfg.seed, seed_stream=1, reward=cfg.reward,
                                          dr_volume_frac=cfg.dr_volume_frac, dr_cob_radius=cfg.dr_cob_radius),
                     device="cpu")
    n = env.num_envs
    got = {k: np.full(n, np.nan) for k in ("pos", "ori", "effort", "ret")}
    success, code = np.zeros(n, bool), np.full(n, -1)
    ret = np.zeros(n)
    seen = np.zeros(n, bool)
    with torch.inference_mode():
        obs = env.get_observations()["policy"]
        for _ in range(env.max_episode_length):
            td, rew, done, _ = env.step(policy(obs))
            obs = td["policy"]
            ret += np.where(seen, 0.0, rew.numpy())
            new = done.numpy() & ~seen
            r = {k: v.numpy() for k, v in env.episode_results().items()}
            got["pos"][new], got["ori"][new], got["effort"][new] = r["pos_err"][new], r["ori_err"][new], r["effort"][new]
            got["ret"][new] = ret[new]
            success[new], code[new] = r["success"][new], r["fail_code"][new]
            seen |= new
    assert seen.all()
    return {"got": got, "success": success, "code": code}


def test_evaluate_takes_each_worlds_first_episode_without_host_reads(model, policy_file):
    cfg = EvalConfig(policy=str(policy_file), episodes=N, seed=4, device="cpu")
    policy = torch.jit.load(str(policy_file))
    ref = _reference(model, policy, cfg)
    left = ref["code"] == int(FAIL_RANGE)
    assert 0 < left.sum() < N, "the case needs worlds that fail early and worlds that do not"
    env_steps = AUVPoseEnv(model, PoseEnvConfig(num_envs=1), device="cpu").max_episode_length
    with HostAudit() as audit:
        rep = evaluate(cfg, model=model, policy=policy)
    # the loop reads back only every CHECK_EVERY steps (the env's set-up, the policy probe and the final
    # copies come on top); one read per step would be hundreds
    mine = [f for f in audit.found if f.startswith("torch") and "evaluate.py" in f]
    assert env_steps // CHECK_EVERY - 1 <= len(mine) <= env_steps // CHECK_EVERY + 8, "\n".join(mine[:20])
    assert rep["successes"] == int(ref["success"].sum())
    # the rate is exact, so a threshold equal to k / n is reached (a float32 mean makes 95/100 0.94999999):
    # with tolerances every episode that reached its time limit meets, the successes are the worlds that stayed
    wide = evaluate(replace(cfg, success_pos=100.0, success_ori_deg=180.0), model=model, policy=policy)
    assert wide["successes"] == N - int(left.sum())
    assert wide["success_rate"] == wide["successes"] / N
    assert rep["failures"]["out_of_range"] == int(left.sum())
    ok = np.isfinite(ref["got"]["pos"])
    for key, name in (("pos", "final_pos_err_m"), ("effort", "control_effort_s"), ("ret", "episode_return")):
        assert rep[name]["mean"] == pytest.approx(float(np.mean(ref["got"][key][ok if key == "pos" else slice(None)])),
                                                  rel=1e-5)
    assert rep["final_ori_err_deg"]["median"] == pytest.approx(float(np.degrees(np.median(ref["got"]["ori"]))),
                                                                rel=1e-5)
