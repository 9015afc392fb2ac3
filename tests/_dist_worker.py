"""A process of tests/test_distributed.py's 2-process training (run by torch.distributed.run): trains a
tiny pose task and, after each update, writes this rank's parameters and what it saw.

    python -m torch.distributed.run --standalone --nproc-per-node 2 tests/_dist_worker.py OUT DUMPS ITERS STOP_AT
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

from corl_warp.train.config import PolicyConfig, PoseEnvConfig, PPOConfig, TrainConfig
from corl_warp.train.runner import train

TINY = dict(env=PoseEnvConfig(num_envs=16, seed=3), ppo=PPOConfig(num_steps_per_env=8, num_mini_batches=2),
            policy=PolicyConfig(hidden_dims=(16, 16), obs_normalization=True, final_std=0.5, std_anneal_start=0.0))


def tiny_config(out: str, iterations: int, **kw) -> TrainConfig:
    return TrainConfig(out=out, iterations=iterations, device="cpu", save_interval=2, export=False, **TINY, **kw)


def parameters(runner) -> np.ndarray:
    """Actor and critic parameters (their state dicts, in order) as one float64 vector."""
    alg = runner.alg
    tensors = [t for m in (alg.actor, alg.critic) for t in m.state_dict().values()]
    return torch.cat([t.detach().reshape(-1).double().cpu() for t in tensors]).numpy()


def main() -> None:
    out, dumps, iterations, stop_at = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    rank = int(os.environ["RANK"])
    torch.set_num_threads(1)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING

    def on_iteration(runner, rec) -> bool:
        it = rec["it"]
        np.save(dumps / f"rank{rank}_it{it}.npy", parameters(runner))
        obs = runner.env.get_observations()["policy"]
        (dumps / f"rank{rank}_it{it}.json").write_text(json.dumps({
            "obs_sum": float(obs.double().sum()), "writer": runner.logger.writer is not None,
            "learning_rate": runner.alg.learning_rate, "device": str(runner.device),
            "backend": str(torch.distributed.get_backend()), "world_size": runner.gpu_world_size}))
        return rank == 1 and it == stop_at  # one process asks to stop: all stop there

    train(tiny_config(out, iterations), on_iteration=on_iteration)


if __name__ == "__main__":
    main()
