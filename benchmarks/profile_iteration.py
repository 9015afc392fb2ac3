"""torch-profiler table of PPO iterations of the main job's training (where collection and update time goes).

    python benchmarks/profile_iteration.py --device cuda:0 --envs 10000 --sdm-mode baked
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import ROOT, main_job_settings  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--sdm-mode", default="baked", choices=("mlp", "baked"))
    ap.add_argument("--iterations", type=int, default=2, help="profiled iterations (after 2 warm-up ones)")
    ap.add_argument("--rows", type=int, default=30)
    args = ap.parse_args()

    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from corl_warp.model import load_model
    from corl_warp.train.runner import TrainConfig, train

    settings, _ = main_job_settings()
    path = ROOT / "assets" / "models" / "sdm.toml"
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
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=48))


if __name__ == "__main__":
    main()
