"""Deterministic evaluation of an exported (TorchScript) pose policy on held-out episodes.

E episodes run in parallel, one per world, for exactly one episode length (10 s) each, on the
given model (which may differ from the training model), from the evaluation seed stream
(``PoseEnvConfig.seed_stream = 1``: spawns and goals never coincide with training's for the
same seed). Domain randomisation is off unless asked for; a payload can be added.

Per episode:
- success: ||p|| <= 0.20 m and orientation error <= 25 deg held over the LAST 1 s of the
  episode (every one of its final 50 control steps), and the episode reached its time limit
  (an episode that failed - left 10 m, or diverged - is not a success);
- final position error [m] and orientation error [deg] at the end of the episode (for a failed
  episode, at its failure; a diverged one counts as unreachable and is left out of the means);
- control effort: zero-order-hold time integral of the sum over the thrusters of PWM^2,
  sum_k dt sum_i a_i(t_k)^2 [s], over the episode.
The report (JSON, written atomically) holds success_rate (0..1) and mean/median of each figure.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_write_text
from .config import PoseEnvConfig
from .policy import load_policy

__all__ = ["EvalConfig", "evaluate", "CHECK_EVERY"]

#: steps between the checks of whether every episode has ended (the only host reads of the loop)
CHECK_EVERY = 50


@dataclass
class EvalConfig:
    """Flat evaluation configuration."""

    policy: str  # TorchScript policy file (exported/policy.pt)
    model: str = "box"  # model file, or box | linear | sdm
    episodes: int = 100  # held-out episodes (run in parallel)
    seed: int = 0
    out: str | None = None  # JSON report path
    device: str | None = None
    dr_volume_frac: float = 0.0  # [-] buoyancy randomisation during evaluation (default off)
    dr_cob_radius: float = 0.0  # [m]
    payload_mass: float = 0.0  # [kg] point payload at the stern
    reward: str = PoseEnvConfig.reward  # only for the reported mean return
    success_pos: float = PoseEnvConfig.success_pos  # [m] (the task's tolerances)
    success_ori_deg: float = PoseEnvConfig.success_ori_deg  # [deg]
    success_hold_s: float = PoseEnvConfig.success_hold_s  # [s]


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": None, "median": None, "n": 0}
    return {"mean": float(np.mean(x)), "median": float(np.median(x)), "n": int(len(x))}


def evaluate(cfg: EvalConfig, model=None, policy=None) -> dict:
    """Run the policy on ``cfg.episodes`` held-out episodes; return (and write) the report."""
    import torch

    from .env import FAIL_RANGE, FAIL_UNHEALTHY, AUVPoseEnv
    from .runner import resolve_device, resolve_model

    if cfg.episodes < 1:
        raise InputError(f"episodes must be >= 1, got {cfg.episodes}")
    device = resolve_device(cfg.device)
    model_label = str(cfg.model) if model is None else "<in memory>"
    model = model if model is not None else resolve_model(None, cfg.model)
    policy = policy if policy is not None else load_policy(cfg.policy, device, model.vehicle.num_thrusters)
    env_cfg = PoseEnvConfig(num_envs=cfg.episodes, reward=cfg.reward, dr_volume_frac=cfg.dr_volume_frac,
                            dr_cob_radius=cfg.dr_cob_radius, payload_mass=cfg.payload_mass, seed=cfg.seed,
                            seed_stream=1, success_pos=cfg.success_pos, success_ori_deg=cfg.success_ori_deg,
                            success_hold_s=cfg.success_hold_s)
    env = AUVPoseEnv(model, env_cfg, device=device)
    n, steps = env.num_envs, env.max_episode_length
    with torch.inference_mode():
        obs = env.get_observations()["policy"]
        probe = policy(obs[:1])
        if tuple(probe.shape) != (1, env.num_actions):
            raise InputError(f"{cfg.policy}: policy returns shape {tuple(probe.shape)} for one observation; "
                             f"expected (1, {env.num_actions})")
        # each world's figures are those of its first episode; they are taken with masks, without reading
        # anything back per step (on CUDA the host then runs ahead of the device, and concurrent trainings
        # on one GPU do not stall each other's validations); whether every episode has ended is asked
        # every CHECK_EVERY steps
        recorded = torch.zeros(n, dtype=torch.bool, device=device)
        res = {k: torch.zeros(n, device=device) for k in ("pos_err", "ori_err", "effort")}
        success = torch.zeros(n, dtype=torch.bool, device=device)
        code = torch.zeros(n, dtype=torch.int32, device=device)
        ret = torch.zeros(n, device=device)
        for k in range(steps):
            actions = policy(obs)
            td, rew, done, _ = env.step(actions)
            obs = td["policy"]
            ret += torch.where(recorded, torch.zeros_like(rew), rew)
            new = done & ~recorded
            r = env.episode_results()
            for key in res:
                res[key] = torch.where(new, r[key], res[key])
            success |= new & r["success"]
            code = torch.where(new, r["fail_code"], code)
            recorded |= new
            if (k + 1) % CHECK_EVERY == 0 and bool(recorded.all()):
                break
        res["ret"] = ret
    if not bool(recorded.all()):  # pragma: no cover - every episode ends at the time limit
        raise RuntimeError("some evaluation episodes did not finish")
    successes = int(success.sum())
    code_np = code.cpu().numpy()
    diverged = code_np == int(FAIL_UNHEALTHY)
    pos = res["pos_err"].cpu().numpy().astype(np.float64)
    ori = np.degrees(res["ori_err"].cpu().numpy().astype(np.float64))
    pos[diverged] = np.nan
    ori[diverged] = np.nan
    report = {
        "policy": str(cfg.policy),
        "model": model_label,
        "effects": model.effect_names,
        "episodes": n,
        "seed": cfg.seed,
        "device": device,
        "success_rate": successes / n,  # exact (a float32 mean makes 95/100 0.94999999, below a 0.95 threshold)
        "successes": successes,
        "failures": {"out_of_range": int((code_np == int(FAIL_RANGE)).sum()), "diverged": int(diverged.sum())},
        "final_pos_err_m": _stats(pos),
        "final_ori_err_deg": _stats(ori),
        "control_effort_s": _stats(res["effort"].cpu().numpy().astype(np.float64)),
        "episode_return": _stats(res["ret"].cpu().numpy().astype(np.float64)),
        "definitions": {
            "success": f"||p|| <= {cfg.success_pos} m and orientation error <= {cfg.success_ori_deg} deg at every "
                       f"control step of the last {cfg.success_hold_s} s of a {env_cfg.episode_length_s} s episode "
                       "that reached its time limit",
            "final errors": "at the end of the episode (at failure for a failed one; diverged ones excluded)",
            "control_effort_s": "zero-order-hold integral over the episode of sum_i PWM_i^2, PWM clipped to [-1, 1]",
            "orientation error": "angle of the relative rotation q_goal^-1 q",
        },
        "config": asdict(cfg),
        "env": env.cfg,
    }
    if cfg.out:
        atomic_write_text(Path(cfg.out), json.dumps(report, indent=2, default=_json_default) + "\n")
    return report


def _json_default(x):
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return str(x)
