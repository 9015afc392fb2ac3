"""rsl-rl's own cost per PPO iteration: the main job's PPO settings on a torch env that does no physics.

The floor under bench_train.py's collection and update times (what the host spends in rsl-rl and
torch whatever the simulator costs), with rsl-rl's default Adam and with the fused Adam the
trainer uses on CUDA, in one run. Needs torch and rsl-rl only (no Warp).

    python benchmarks/bench_ppo_host.py --device cuda:0 --envs 10000
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save, setup_threads  # noqa: E402
from bench_train import main_job  # noqa: E402


def null_env(num_envs: int, device: str, num_obs: int = 17, num_actions: int = 6, max_len: int = 500):
    """A VecEnv of the pose task's shapes whose step is three torch operations (no simulation)."""
    import torch
    from rsl_rl.env import VecEnv
    from tensordict import TensorDict

    class NullEnv(VecEnv):
        def __init__(self):
            self.num_envs, self.num_actions, self.max_episode_length = num_envs, num_actions, max_len
            self.device, self.cfg = device, {}
            self.episode_length_buf = torch.zeros(num_envs, dtype=torch.int32, device=device)
            self._obs = torch.zeros(num_envs, num_obs, device=device)

        def get_observations(self):
            return TensorDict({"policy": self._obs.clone()}, batch_size=[num_envs], device=device)

        def step(self, actions):
            self.episode_length_buf += 1
            time_out = self.episode_length_buf >= max_len
            self.episode_length_buf.masked_fill_(time_out, 0)
            self._obs.normal_()
            rew = -actions.square().sum(1)
            return self.get_observations(), rew, time_out.clone(), {"time_outs": time_out, "log": {}}

    return NullEnv()


def run(envs: int, device: str, iterations: int, fused: bool) -> dict:
    from dataclasses import replace

    import torch

    from corl_warp.train.config import ppo_train_cfg
    from corl_warp.train.runner import PoseRunner

    job, _ = main_job()
    cfg = replace(job, iterations=iterations, device=device, env=replace(job.env, num_envs=envs),
                  ppo=replace(job.ppo, fused_adam=fused))
    torch.manual_seed(0)
    times = []
    runner = PoseRunner(null_env(envs, device), ppo_train_cfg(cfg), None, device, print_fn=lambda *a, **k: None,
                        on_record=lambda rec: times.append((rec["collect_s"], rec["learn_s"])))
    runner.learn(num_learning_iterations=iterations, init_at_random_ep_len=True)
    steady = times[2:] if len(times) > 4 else times  # the first iterations warm up caches and kernels
    collect = statistics.median(t[0] for t in steady)
    update = statistics.median(t[1] for t in steady)
    return {"envs": envs, "optimizer": "fused Adam" if fused else "rsl-rl Adam", "iterations": iterations,
            "collect_s_per_it": collect, "update_s_per_it": update,
            "env_steps_per_s_collection": cfg.ppo.num_steps_per_env * envs / collect}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--envs", type=int, nargs="+", default=[main_job()[0].env.num_envs])
    ap.add_argument("--iterations", type=int, default=12)
    args = ap.parse_args()
    setup_threads(args.device)
    rows = []
    for n in args.envs:
        for fused in ([False, True] if args.device.startswith("cuda") else [False]):
            rows.append(run(n, args.device, args.iterations, fused))
            r = rows[-1]
            print(f"  {n} worlds, {r['optimizer']}: collection {r['collect_s_per_it']:.4f} s/it, "
                  f"update {r['update_s_per_it']:.4f} s/it", flush=True)
    print(f"{'worlds':>8s} {'optimizer':>12s} {'collect s/it':>13s} {'update s/it':>12s} {'env-steps/s':>12s}")
    for r in rows:
        print(f"{r['envs']:8d} {r['optimizer']:>12s} {r['collect_s_per_it']:13.4f} {r['update_s_per_it']:12.4f} "
              f"{r['env_steps_per_s_collection']:12.3g}")
    path = save(f"bench_ppo_host-{'-'.join(map(str, args.envs))}", {"env": environment(args.device),
                                                                   "settings": vars(args), "results": rows})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
