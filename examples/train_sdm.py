"""Train the pose controller on the SDM model on the CPU in minutes, then evaluate it.

    python examples/train_sdm.py [--out runs/train_sdm] [--iterations 700] [--envs 1024] [--seed 0] [--stop-at 0.95]

The project's main job on a CPU-only machine: PPO (rsl-rl) on the SDM model
(``assets/models/sdm.toml``: buoyancy + the surrogate drag model ``assets/data/reference_sdm.pt``),
then a deterministic evaluation of the trained policy on ``--episodes`` held-out episodes
(``corl_warp.train.evaluate``: success = final position error <= 0.20 m and orientation error
<= 25 deg held over the last 1 s of the 10 s episode).

Training stops early once the policy is good enough: over the second half of the planned
iterations, every ``--validate-every`` iterations (25), the policy is validated on 100 episodes of
another seed stream than the held-out evaluation's (seed + 10,000), and training ends at the first
validation whose success reaches ``--stop-at`` (95%); ``--no-early-stop`` trains all
``--iterations``. Writes, under ``--out``:

- ``policy.pt``: the TorchScript policy (17 observations -> one command per thruster, normaliser inside);
- ``model.toml``: the model it was trained and evaluated on;
- ``eval.json``: the evaluation report (``success_rate`` in 0..1), with this run's settings,
  iterations run and times under ``train_sdm``;
- ``validation.json``: the validations made during training (iteration, success);
- the TensorBoard logs (``events.out.tfevents.*``), checkpoints ``model_<it>.pt``, ``config.json``
  and ``exported/`` (TorchScript + ONNX);

and prints where they are. One progress line per PPO iteration.

The SDM runs in its ``baked`` mode (on the CPU and on CUDA): each of its two MLPs tabulated once on
a 64^3 grid over its training range and interpolated trilinearly - a faster evaluation of the same
SDM (``mode = "baked"`` in the written ``model.toml``; a model file that names another mode keeps it).

The settings (``corl_warp.train.config.main_job_config``) keep the paper's PPO (5 learning epochs, 4 mini-batches,
adaptive-KL schedule, initial learning rate 5e-4, gamma 0.99) and its balanced reward, and set
what the paper leaves open for a small CPU budget (1024 worlds instead of 10,000):

- reward shaping ON TOP of the paper's balanced reward (its four terms unchanged), two more
  position Gaussians of the same form: a wide one, ``1.0 exp(-||p / 3 m||^2)`` (spawns are up to
  5 m away, where the paper's exp(-||p||^2) is ~0 and gives no gradient), and a fine one,
  ``0.5 exp(-||p / 0.2 m||^2)`` (the paper's term changes by ~1% between 0.1 and 0.2 m, less than
  its action term charges for the ~1 N a policy needs to hold the goal against the SDM's small
  residual force at rest; without it the policy settles ~0.19 m off, right at the tolerance);
- empirical observation normalisation; initial action std 0.5 (commands are clipped to [-1, 1]);
- a small entropy bonus (0.005) early, then the action std capped, falling linearly to 0.05 over
  the second half of training (the policy is run deterministically, and the commands' dead band
  and quadratic thrust curve make a noisy policy behave differently from its mean);
- an unclipped value loss (with per-step rewards of order 1 and gamma = 0.99 the value targets
  are ~100; PPO's clipped value loss moves them only 0.2 per iteration);
- a KL target of 0.02 for the adaptive learning rate (rsl-rl's default is 0.01; the paper gives
  no value), with which 700 iterations do what 1200 did at 0.01 (docs/performance.md);
- ``--iterations`` planned PPO iterations of 24 steps per world (700; the noise cap's schedule
  spans them, whether or not training stops earlier).

The run is deterministic for a seed on one machine (torch single-threaded, Warp's seeded streams).
Where the machine has a second core, the critic's share of each PPO mini-batch step runs on it
beside the actor's (``ppo.parallel_critic``): the same numbers, an iteration about 1.4x faster on
the project's 2-core CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from corl_warp.assets import SDM_MODEL  # buoyancy + the reference SDM, shipped in the package
from corl_warp.io.validate import number, positive_int
from corl_warp.train.config import main_job_config  # (benchmarks and tests read it from here too)
from corl_warp.train.evaluate import EvalConfig

STOP_AT = 0.95  # validation success at which the main job stops training
VALIDATE_EVERY = 25  # [iterations] between validations, over the second half of the plan
VALIDATION_EPISODES = 100
VALIDATION_SEED_OFFSET = 10_000  # the validation episodes: seed + this, never the held-out ones


def sdm_model(path: Path):
    """The SDM model, its sdm effect (mode auto) switched to the baked grid (same SDM, faster)."""
    from corl_warp.errors import InputError
    from corl_warp.model import load_model

    try:
        model = load_model(path)
    except InputError as e:
        raise SystemExit(f"error: {e}\n(the SDM weights come from scripts/make_reference_data.sh or "
                         "`corl-warp sdm train`; --model FILE trains on another model)") from None
    from corl_warp.effects.sdm import baked_for_training

    model, grid = baked_for_training(model)
    note = None if grid is None else (f"SDM evaluated in baked mode (each MLP tabulated on a {grid}^3 grid over its "
                                      "training range, trilinear): a faster evaluation of the same SDM")
    return model, note


def main(argv=None) -> int:
    main_job = main_job_config()
    ap = argparse.ArgumentParser(description="Train the SDM pose controller with PPO on the CPU and evaluate it.",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--out", default="runs/train_sdm", help="output folder")
    ap.add_argument("--iterations", type=positive_int, default=main_job.iterations,
                    help="planned PPO iterations (the action-noise schedule spans them)")
    ap.add_argument("--envs", type=positive_int, default=main_job.env.num_envs, help="parallel worlds")
    ap.add_argument("--seed", type=int, default=main_job.env.seed, help="seed of training (and of the evaluation stream)")
    ap.add_argument("--episodes", type=positive_int, default=EvalConfig.episodes, help="held-out evaluation episodes")
    ap.add_argument("--model", default=str(SDM_MODEL), help="model file to train on (default: the SDM model)")
    ap.add_argument("--device", default="cpu", help="cpu | cuda | cuda:<k>")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (1: how the seeds in docs/performance.md were measured; another "
                         "count sums in another order and so trains another run)")
    ap.add_argument("--stop-at", type=number(float, 0.0, 1.0, lo_open=True, what="a fraction in (0, 1]"), default=STOP_AT,
                    help=f"stop training at the first validation ({VALIDATION_EPISODES} episodes of another seed "
                         "stream than the held-out ones) whose success reaches this fraction")
    ap.add_argument("--validate-every", type=positive_int, default=VALIDATE_EVERY,
                    help="iterations between validations, over the second half of the planned iterations")
    ap.add_argument("--no-early-stop", action="store_true", help="train all --iterations, validating nothing")
    args = ap.parse_args(argv)
    t0 = time.time()

    import torch
    import warp as wp

    from corl_warp.train.evaluate import evaluate
    from corl_warp.train.runner import resolve_device, train

    torch.set_num_threads(max(1, args.threads))
    wp.config.log_level = wp.LOG_WARNING
    device = resolve_device(args.device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model, note = sdm_model(Path(args.model))
    model.save(out / "model.toml")
    print(f"model: {args.model} ({', '.join(model.effect_names)}) -> {out / 'model.toml'}")
    if note:
        print(note)

    cfg = replace(main_job, model=str(out / "model.toml"), iterations=args.iterations, out=str(out), device=device,
                  save_interval=max(50, args.iterations), env=replace(main_job.env, num_envs=args.envs, seed=args.seed))
    validations: list[dict] = []
    stop = None if args.no_early_stop else early_stop(model, device, args, out, validations)
    result = train(cfg, model=model, on_iteration=stop)
    if result.interrupted or "jit" not in result.exported:
        print("training interrupted; no evaluation", file=sys.stderr)
        return 130
    iterations_run = len(result.history)
    t_train = time.time()
    policy = out / "policy.pt"
    shutil.copyfile(result.exported["jit"], policy)

    print(f"evaluating {policy} on {args.episodes} held-out episodes of {out / 'model.toml'} ...", flush=True)
    report = evaluate(EvalConfig(policy=str(policy), model=str(out / "model.toml"), episodes=args.episodes,
                                 seed=args.seed, out=str(out / "eval.json"), device=device))
    t_end = time.time()
    # the timings and settings of this run next to the report
    report["train_sdm"] = {"iterations": args.iterations, "iterations_run": iterations_run, "envs": args.envs,
                           "seed": args.seed, "device": device, "sdm_mode_note": note, "settings": asdict(cfg),
                           "early_stop": None if args.no_early_stop else {
                               "stop_at": args.stop_at, "every": args.validate_every, "episodes": VALIDATION_EPISODES,
                               "seed": args.seed + VALIDATION_SEED_OFFSET,
                               "stopped": iterations_run < args.iterations, "validations": validations},
                           "seconds": {"train": round(t_train - t0, 1), "evaluate": round(t_end - t_train, 1),
                                       "total": round(t_end - t0, 1)}}
    from corl_warp.io.atomic import atomic_write_text

    atomic_write_text(out / "eval.json", json.dumps(report, indent=2, default=_json_default) + "\n")

    pos, ori = report["final_pos_err_m"], report["final_ori_err_deg"]
    print(f"success rate {report['success_rate']:.0%} ({report['successes']}/{report['episodes']} held-out episodes; "
          f"median final error {_fmt(pos['median'], '.3f')} m, {_fmt(ori['median'], '.1f')} deg)")
    print(f"policy:      {policy}")
    print(f"model:       {out / 'model.toml'}")
    print(f"evaluation:  {out / 'eval.json'}")
    print(f"tensorboard: tensorboard --logdir {out}")
    print(f"total time {t_end - t0:.0f} s (training {t_train - t0:.0f} s, evaluation {t_end - t_train:.0f} s)")
    return 0


def early_stop(model, device: str, args, out: Path, validations: list):
    """``train``'s on_iteration hook of the main job: over the second half of the plan, every
    ``args.validate_every`` iterations, the policy's success on the validation episodes (appended to
    ``validations`` and written to ``out/validation.json``); True (stop) once it reaches ``args.stop_at``."""
    from corl_warp.io.atomic import atomic_write_text

    first = max(1, args.iterations // 2)

    def on_iteration(runner, rec) -> bool:
        it = int(rec["it"]) + 1
        if it < first or it % args.validate_every:
            return False
        rep = evaluate_in_training(runner, model, device, VALIDATION_EPISODES, args.seed + VALIDATION_SEED_OFFSET)
        done = rep["success_rate"] >= args.stop_at
        validations.append({"iteration": it, "success_rate": rep["success_rate"]})
        atomic_write_text(out / "validation.json", json.dumps(validations, indent=1) + "\n")
        print(f"validation at iteration {it}: success {rep['success_rate']:.0%} of {VALIDATION_EPISODES} episodes"
              + (f" >= {args.stop_at:.0%}: training stops here" if done else ""), flush=True)
        return done

    return on_iteration


def evaluate_in_training(runner, model, device: str, episodes: int, seed: int) -> dict:
    """The evaluation report of the policy ``runner`` is training, now, on ``episodes`` episodes of the
    evaluation stream ``seed`` of ``model`` (in memory: nothing written); the policy goes back to
    training mode after it."""
    from corl_warp.train.evaluate import evaluate

    policy = runner.alg.get_policy().as_jit().to(device).eval()
    rep = evaluate(EvalConfig(policy="<in training>", model="<training model>", episodes=episodes, seed=seed,
                              device=device), model=model, policy=policy)
    runner.alg.train_mode()
    return rep


def _fmt(x, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


def _json_default(x):
    if isinstance(x, float) and math.isnan(x):
        return None
    return str(x)


if __name__ == "__main__":
    raise SystemExit(main())
