"""torch-profiler table of PPO iterations of the main job's training (where collection and update time goes).

    python benchmarks/profile_iteration.py --device cuda:0 --envs 10000 --sdm-mode baked
    python benchmarks/profile_iteration.py --by-phase      # torch ops per iteration in each phase

``--by-phase`` counts the torch operators called directly in each phase of an iteration (env.step,
the policy's act, PPO's process_env_step, the update, rsl-rl's logger, returns; found from the
profiler's Python stacks): on a host-bound GPU run each is about one kernel launch, so the counts
say where the host time goes, on any device.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import main_job  # noqa: E402
from corl_warp.assets import SDM_MODEL  # noqa: E402

#: (file suffix, function) of each phase of an rsl-rl iteration, and its label
PHASES = ((("corl_warp/train/env.py", "step"), "env.step"), (("rsl_rl/algorithms/ppo.py", "act"), "ppo.act"),
          (("rsl_rl/algorithms/ppo.py", "process_env_step"), "ppo.process_env_step"),
          (("rsl_rl/algorithms/ppo.py", "update"), "ppo.update"),
          (("corl_warp/train/ppo.py", "_run_updates"), "ppo.update"),
          (("rsl_rl/utils/utils.py", "find_nonfinite"), "nonfinite check"),
          (("rsl_rl/algorithms/ppo.py", "compute_returns"), "ppo.compute_returns"),
          (("rsl_rl/utils/logger.py", "process_env_step"), "logger.process_env_step"),
          (("rsl_rl/utils/logger.py", "log"), "logger.log"))


def _is_python(name: str) -> bool:
    """A Python call recorded by the profiler's stack tracer ("path(line): function", "<built-in ...>")."""
    return name.startswith("<built-in") or re.match(r".+\(\d+\): \S+$", name) is not None


def _phase(event) -> str | None:
    """The phase of a torch operator called from Python (None for one called by another operator)."""
    p = event.cpu_parent
    if p is None or not _is_python(p.name):
        return None
    while p is not None:
        where, _, func = p.name.rpartition(": ")
        path = where.rsplit("(", 1)[0].replace("\\", "/")
        for (suffix, name), label in PHASES:
            if func == name and path.endswith(suffix):
                return label
        p = p.cpu_parent
    return "outside"


def ops_by_phase(events, iterations: int) -> dict[str, float]:
    """Torch operators per iteration called directly (not from inside another operator) in each phase,
    found from the profiler's Python stacks (others: 'outside')."""
    count = collections.Counter()
    for e in events:
        if not _is_python(e.name):
            phase = _phase(e)
            if phase is not None:
                count[phase] += 1
    return {k: v / iterations for k, v in count.most_common()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    job, _ = main_job()
    ap.add_argument("--envs", type=int, default=job.env.num_envs)
    ap.add_argument("--sdm-mode", default="baked", choices=("mlp", "baked"))
    ap.add_argument("--iterations", type=int, default=2, help="profiled iterations (after 2 warm-up ones)")
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--by-phase", action="store_true", help="torch operators per iteration in each phase instead")
    args = ap.parse_args()

    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from corl_warp.effects.sdm import with_sdm_mode
    from corl_warp.model import load_model
    from corl_warp.train.runner import train

    path = SDM_MODEL
    model = with_sdm_mode(load_model(path), args.sdm_mode)
    acts = [torch.profiler.ProfilerActivity.CPU] + ([torch.profiler.ProfilerActivity.CUDA]
                                                    if args.device.startswith("cuda") else [])
    prof = torch.profiler.profile(activities=acts, with_stack=args.by_phase)

    def hook(runner, rec):
        if rec["it"] == 1:
            prof.start()
        if rec["it"] == 1 + args.iterations:
            prof.stop()
            return True
        return False

    cfg = replace(job, model=str(path), iterations=100, out=tempfile.mkdtemp(prefix="prof_"), device=args.device,
                  export=False, env=replace(job.env, num_envs=args.envs))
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
