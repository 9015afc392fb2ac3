"""Time to a policy with 90% success on the tank task, and a PPO iteration split into collection and update.

Trains with the main job's settings (examples/train_sdm.py: SDM model, balanced reward plus its
two position terms, observation normalisation, late std cap) at ``--envs`` worlds, and every
``--eval-every`` iterations evaluates the current policy deterministically on ``--episodes``
held-out episodes of the same model (the evaluation stream of ``corl-warp evaluate``, success =
0.20 m and 25 deg held over the last 1 s). Training stops at the first evaluation at or above
``--target``. The reported time to target counts training only (collection + update + setup),
not the evaluations, which a user would not run that often. With ``--validation-episodes N`` each
evaluation also runs N episodes of the main job's validation stream (seed + 10,000, the episodes its
early stop validates on), so the two can be compared at the same checkpoints.

    python benchmarks/bench_train.py --device cuda:0 --envs 10000 --iterations 400 --seeds 0 1 2

With several ``--seeds`` the seeds run one after another (same settings, same machine) and the
summary gives the median time to target and its spread (min, max) over the seeds; a seed that does
not reach the target counts as not reached, and the median is reported only when most seeds reach it.

On several GPUs of one node, the same under torchrun (each process ``--envs`` worlds on its own GPU;
rank 0 evaluates, prints and writes the JSON, its env-steps/s count all processes' worlds):

    torchrun --standalone --nproc-per-node 4 benchmarks/bench_train.py --device cuda --envs 10000 --iterations 400
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import environment, save, setup_threads  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
from corl_warp.assets import SDM_MODEL  # noqa: E402


def main_job():
    """examples/train_sdm.py's main-job TrainConfig, and the example itself (its SDM loader, validation
    stream and in-training evaluation: one definition of them)."""
    spec = importlib.util.spec_from_file_location("train_sdm_example", ROOT / "examples" / "train_sdm.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main_job_config(), mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    job, example = main_job()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--envs", type=int, default=job.env.num_envs)
    ap.add_argument("--iterations", type=int, default=job.iterations,
                    help="planned iterations (sets the std-cap schedule)")
    ap.add_argument("--eval-every", type=int, default=50)
    ap.add_argument("--eval-from", type=int, default=0, help="first iteration to evaluate at")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--validation-episodes", type=int, default=0,
                    help="also evaluate this many episodes of the main job's validation stream at each evaluation")
    ap.add_argument("--seeds", type=int, nargs="+", default=[job.env.seed], help="training seeds, run in turn")
    ap.add_argument("--sdm-mode", default="auto", choices=("auto", "mlp", "baked"),
                    help="auto: as the main job (the baked grid on every device, unless the model file names a mode)")
    ap.add_argument("--model", default=str(SDM_MODEL))
    ap.add_argument("--out", default=None, help="training folder (default: a temporary one)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (the main job's default: 1)")
    ap.add_argument("--set", nargs="*", default=[], metavar="PATH=VALUE",
                    help="override main-job settings (TrainConfig fields, dotted or by a unique name), "
                         "e.g. std_anneal_start=0.3 or ppo.desired_kl=0.02")
    args = ap.parse_args()

    import warp as wp
    from corl_warp.train.distributed import ranks_from_env

    wp.config.log_level = wp.LOG_WARNING
    setup_threads(args.device)
    if not args.device.startswith("cuda") and args.threads != 1:
        import torch

        torch.set_num_threads(args.threads)
    main_rank = ranks_from_env().main
    say = print if main_rank else (lambda *a, **k: None)
    runs = []
    for seed in args.seeds:
        say(f"=== seed {seed}", flush=True)
        runs.append(run_seed(args, job, example, seed, say))
    if not main_rank:
        return
    summary = seed_summary([r["summary"] for r in runs], args.target)
    if len(runs) > 1:
        t = summary["time_to_target_s"]
        spread = f"median {t['median']:.1f} s (min {t['min']:.1f}, max {t['max']:.1f})" if t["median"] is not None \
            else "median not reached"
        print(f"\n{len(runs)} seeds: {summary['seeds_reached']}/{len(runs)} reached {args.target:.0%}; "
              f"time to target {spread}")
    payload = {"env": environment(runs[0]["device"]), "settings": {**vars(args), "train_config": runs[0]["config"]},
               "summary": summary, "seeds": [{k: r[k] for k in ("seed", "summary", "evaluations", "history")}
                                             for r in runs]}
    procs = runs[0]["summary"]["processes"]
    path = save(f"bench_train-{args.envs}" + (f"-x{procs}" if procs > 1 else ""), payload)
    print(f"wrote {path}")


def seed_summary(summaries: list[dict], target: float) -> dict:
    """Median and spread over seeds of each run's summary figures."""
    reached = [s for s in summaries if s["reached_target"]]
    times = sorted(s["time_to_target_s"] for s in reached)
    majority = len(reached) * 2 > len(summaries)

    def spread(values):
        values = sorted(values)
        return {"median": statistics.median(values) if values else None,
                "min": values[0] if values else None, "max": values[-1] if values else None}

    out = {"seeds": len(summaries), "seeds_reached": len(reached), "target": target,
           "processes": summaries[0]["processes"],
           "time_to_target_s": spread(times) if majority else {"median": None, "min": None, "max": None},
           "iterations_to_target": spread([s["iterations_to_target"] for s in reached])}
    for key in ("collect_s_per_iteration_median", "update_s_per_iteration_median",
                "env_steps_per_s_collection_median", "iterations_per_s_median"):
        out[key] = spread([s[key] for s in summaries])
    return out


def run_seed(args, job, example, seed: int, say=print) -> dict:
    """One training run to the target at ``seed``: its summary, evaluations and per-iteration history
    (under torchrun: rank 0 evaluates; its decision to stop stops every process)."""
    import warp as wp
    from corl_warp.effects.sdm import with_sdm_mode
    from corl_warp.model import load_model
    from corl_warp.train.config import apply_overrides
    from corl_warp.train.distributed import rank_device, ranks_from_env
    from corl_warp.train.runner import train

    ranks = ranks_from_env()
    device = rank_device(args.device, ranks)
    if args.sdm_mode == "auto":
        model, _ = example.sdm_model(Path(args.model))
    else:
        model = with_sdm_mode(load_model(args.model), args.sdm_mode)
    mode = model.effect("sdm").resolved_mode(wp.get_device(device)) if model.effect("sdm") else None
    out = Path(args.out) / f"seed{seed}" if args.out else Path(tempfile.mkdtemp(prefix="bench_train_"))
    evals: list[dict] = []
    clock = {"eval_s": 0.0, "t0": time.perf_counter(), "reached": None}

    def on_iteration(runner, rec) -> bool:
        it = rec["it"]
        if not ranks.main or it < args.eval_from or (it + 1) % args.eval_every:
            return False
        t = time.perf_counter()
        rep = example.evaluate_in_training(runner, model, device, args.episodes, seed)
        val = None
        if args.validation_episodes > 0:
            val = example.evaluate_in_training(runner, model, device, args.validation_episodes,
                                               seed + example.VALIDATION_SEED_OFFSET)["success_rate"]
        dt = time.perf_counter() - t
        train_s = t - clock["t0"] - clock["eval_s"]
        clock["eval_s"] += dt
        evals.append({"iteration": it + 1, "train_s": train_s, "success_rate": rep["success_rate"],
                      "median_pos_err_m": rep["final_pos_err_m"]["median"],
                      "median_ori_err_deg": rep["final_ori_err_deg"]["median"], "eval_s": dt,
                      **({"validation_success": val} if val is not None else {})})
        say(f"  eval at iteration {it + 1}: success {rep['success_rate']:.1%} of {args.episodes} "
            + (f"(validation {val:.1%} of {args.validation_episodes}) " if val is not None else "")
            + f"(training time so far {train_s:.1f} s; evaluation took {dt:.1f} s)", flush=True)
        if rep["success_rate"] >= args.target:
            clock["reached"] = evals[-1]
            return True
        return False

    cfg = replace(job, model=str(args.model), iterations=args.iterations, out=str(out), device=device,
                  save_interval=max(50, args.iterations), export=False,
                  env=replace(job.env, num_envs=args.envs, seed=seed))
    cfg = apply_overrides(cfg, args.set)
    clock["t0"] = time.perf_counter()
    result = train(cfg, model=model, on_iteration=on_iteration, print_fn=say)
    hist = result.history
    skip = hist[2:] if len(hist) > 4 else hist  # the first iterations carry graph capture and warm-up
    steps = cfg.ppo.num_steps_per_env * cfg.env.num_envs * ranks.world_size  # samples of all processes
    summary = {
        "envs": args.envs, "sdm_mode": mode, "iterations_run": len(hist),
        "reached_target": clock["reached"] is not None, "target": args.target,
        "time_to_target_s": clock["reached"]["train_s"] if clock["reached"] else None,
        "iterations_to_target": clock["reached"]["iteration"] if clock["reached"] else None,
        "collect_s_per_iteration_median": statistics.median(r["collect_s"] for r in skip),
        "update_s_per_iteration_median": statistics.median(r["learn_s"] for r in skip),
        "env_steps_per_s_collection_median": statistics.median(steps / r["collect_s"] for r in skip),
        "samples_per_iteration": steps, "processes": ranks.world_size,
        "iterations_per_s_median": 1.0 / statistics.median(r["collect_s"] + r["learn_s"] for r in skip),
    }
    say(f"\n{'envs':>7s} {'mode':>6s} {'collect s/it':>12s} {'update s/it':>11s} {'env-steps/s':>12s} "
          f"{'it to ' + format(args.target, '.0%'):>9s} {'time to target':>14s}")
    ttt = f"{summary['time_to_target_s']:.1f} s" if summary["reached_target"] else "not reached"
    itt = str(summary["iterations_to_target"]) if summary["reached_target"] else "-"
    say(f"{args.envs:7d} {str(mode):>6s} {summary['collect_s_per_iteration_median']:12.4f} "
          f"{summary['update_s_per_iteration_median']:11.4f} {summary['env_steps_per_s_collection_median']:12.3e} "
          f"{itt:>9s} {ttt:>14s}")
    return {"seed": seed, "device": device, "config": asdict(cfg), "summary": summary, "evaluations": evals,
            "history": [{k: r[k] for k in ("it", "collect_s", "learn_s", "success", "action_std")} for r in hist]}


if __name__ == "__main__":
    main()
