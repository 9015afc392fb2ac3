"""torch-profiler table of PPO iterations of the main job's training (where collection and update time goes).

    python benchmarks/profile_iteration.py --device cuda:0 --envs 10000 --sdm-mode baked
    python benchmarks/profile_iteration.py --by-phase      # torch ops per iteration in each phase

``--by-phase`` counts the torch operators called directly in each phase of an iteration (env.step,
the policy's act, PPO's process_env_step, the update, rsl-rl's logger, returns): on a host-bound
GPU run each is about one kernel launch, so the counts say where the host time goes, on any device.
"""

from __future__ import annotations

import argparse
import collections
import functools
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import main_job_settings  # noqa: E402
from corl_warp.assets import SDM_MODEL  # noqa: E402

PHASE = "phase:"


def label_phases(torch) -> None:
    """Wrap each phase of an rsl-rl iteration in a profiler range named ``phase:<name>``."""
    import rsl_rl.algorithms.ppo as ppo
    import rsl_rl.utils.logger as logger

    from corl_warp.train.env import AUVPoseEnv

    def wrap(cls, name, label):
        f = getattr(cls, name)

        @functools.wraps(f)
        def g(*a, **k):
            with torch.profiler.record_function(PHASE + label):
                return f(*a, **k)
        setattr(cls, name, g)

    for cls, name, label in ((AUVPoseEnv, "step", "env.step"), (ppo.PPO, "act", "ppo.act"),
                             (ppo.PPO, "process_env_step", "ppo.process_env_step"), (ppo.PPO, "update", "ppo.update"),
                             (ppo.PPO, "compute_returns", "ppo.compute_returns"),
                             (logger.Logger, "process_env_step", "logger.process_env_step"),
                             (logger.Logger, "log", "logger.log")):
        wrap(cls, name, label)


def ops_by_phase(events, iterations: int) -> dict[str, float]:
    """Torch operators per iteration called directly inside each phase (others: 'outside')."""
    count = collections.Counter()
    for e in events:
        if e.name.startswith(PHASE):
            continue
        p = e.cpu_parent
        if p is None:
            count["outside"] += 1
        elif p.name.startswith(PHASE):
            count[p.name[len(PHASE):]] += 1
    return {k: v / iterations for k, v in count.most_common()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--sdm-mode", default="baked", choices=("mlp", "baked"))
    ap.add_argument("--iterations", type=int, default=2, help="profiled iterations (after 2 warm-up ones)")
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--by-phase", action="store_true", help="torch operators per iteration in each phase instead")
    args = ap.parse_args()

    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from corl_warp.model import load_model
    from corl_warp.train.runner import TrainConfig, train

    if args.by_phase:
        label_phases(torch)
    settings, _ = main_job_settings()
    path = SDM_MODEL
    model = load_model(path)
    model = model.with_effect("sdm", **dict(model.effect("sdm").to_toml_values(), mode=args.sdm_mode))
    acts = [torch.profiler.ProfilerActivity.CPU] + ([torch.profiler.ProfilerActivity.CUDA]
                                                    if args.device.startswith("cuda") else [])
    prof = torch.profiler.profile(activities=acts)

    def hook(runner, rec):
        if rec["it"] == 1:
            prof.start()
        if rec["it"] == 1 + args.iterations:
            prof.stop()
            return True
        return False

    cfg = TrainConfig(model=str(path), num_envs=args.envs, iterations=100, out=tempfile.mkdtemp(prefix="prof_"),
                      device=args.device, export=False, **settings)
    train(cfg, model=model, on_iteration=hook)
    if args.by_phase:
        phases = ops_by_phase(prof.events(), args.iterations)
        print(f"torch operators per iteration ({args.envs} worlds, {args.device}), {sum(phases.values()):.0f} in all:")
        for name, n in phases.items():
            print(f"  {name:26s} {n:8.0f}")
        return
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=48))


if __name__ == "__main__":
    main()
