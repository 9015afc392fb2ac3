"""``corl-warp study``: the CORL-AUV paper's study grid in one command, resumable (docs/study.md).

    corl-warp study --out runs/study --quick            # CPU: balanced tank cell per drag model, 1 seed
    corl-warp study --out runs/study --device cuda --jobs 6   # GPU: 9 + 3 + 3 cells x 3 seeds

Each cell is trained to its own model's plateau, then flown zero-shot on the deployment plant;
``report.md`` and ``report.html`` hold the tables and figures. Re-running the same command skips
finished cells and resumes an interrupted one from its checkpoint.
"""

from __future__ import annotations

import argparse

__all__ = ["register", "settings_from_args"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "study", help="the paper's study: train every cell, fly it on the deployment plant, write the report",
        description="Train each cell of the study grid (drag model x reward set, field, payload; --seeds seeds) to its "
                    "own model's plateau, evaluate it on its own model and on the plant, fly its missions on the plant "
                    "and write report.md / report.html. Resumable: re-run the same command.")
    p.add_argument("--out", required=True, help="study folder")
    p.add_argument("--quick", action="store_true", help="only the balanced tank cell per drag model, one seed")
    p.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 3; 1 with --quick)")
    p.add_argument("--device", dest="study_device", default=None, metavar="DEVICE",
                   help="cpu | cuda | cuda:<k> (default: the global --device, else CUDA when present)")
    p.add_argument("--jobs", type=int, default=None, help="cells trained at once, each in its own process "
                   "(default 1 on the CPU, 8 per GPU on CUDA; with --device cuda cell k runs on cuda:(k mod GPUs))")
    p.add_argument("--mps", action=argparse.BooleanOptionalAction, default=None,
                   help="run the cells of one GPU under NVIDIA's Multi-Process Service, so that their kernels run side by "
                        "side instead of in turns (default: on with --jobs > 1 on CUDA, when the GPU allows it)")
    p.add_argument("--plant", default="assets/models/plant.toml",
                   help="the deployment plant: a model file the policies are flown on, never trained on")
    p.add_argument("--model", action="append", default=[], metavar="NAME=FILE",
                   help="a drag model of the study (replaces the shipped one of that name, or adds one); "
                        "default box, linear, sdm (assets/models/{box,linear_sysid,sdm}.toml)")
    p.add_argument("--only", default=None, metavar="NAMES", help="comma-separated drag model names to keep")
    p.add_argument("--runs", type=int, default=5, help="mission runs per cell (default 5)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per mission segment (default 60)")
    small = p.add_argument_group("recipe (defaults: the device's; for small trial runs)")
    small.add_argument("--envs", type=int, default=None, help="parallel worlds per training")
    small.add_argument("--iterations", type=int, default=None, help="planned iterations per cell (the action-noise "
                       "schedule spans them)")
    small.add_argument("--max-iterations", type=int, default=None, help="most iterations per cell (default: 1.5 x "
                       "the planned)")
    small.add_argument("--validate-every", type=int, default=None, help="iterations between validations")
    small.add_argument("--episodes", type=int, default=None, help="validation and evaluation episodes")
    p.set_defaults(func=run)


def settings_from_args(args):
    from dataclasses import replace

    from ..errors import InputError
    from ..study.grid import DRAGS, StudySettings
    from ..study.recipe import CPU_RECIPE, GPU_RECIPE, STUDY_MODELS

    device = args.study_device or getattr(args, "device", None)
    models = {k: STUDY_MODELS[k] for k in DRAGS}
    for item in args.model:
        name, sep, path = item.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise InputError(f"--model {item!r}: expected NAME=FILE, e.g. mysdm=runs/my_sdm.toml")
        models[name.strip()] = path.strip()
    if args.only:
        keep = [k.strip() for k in args.only.split(",") if k.strip()]
        unknown = [k for k in keep if k not in models]
        if unknown:
            raise InputError(f"--only: unknown drag model(s) {', '.join(unknown)} (known: {', '.join(models)})")
        models = {k: models[k] for k in keep}
    recipe = None
    if any(v is not None for v in (args.envs, args.iterations, args.max_iterations, args.validate_every, args.episodes)):
        from ..train.runner import resolve_device

        base = GPU_RECIPE if resolve_device(device).startswith("cuda") else CPU_RECIPE
        plateau = base.plateau
        if args.validate_every is not None:
            plateau = replace(plateau, validate_every=args.validate_every)
        if args.episodes is not None:
            plateau = replace(plateau, episodes=args.episodes)
        planned = args.iterations or base.iterations
        most = args.max_iterations or (int(round(1.5 * planned)) if args.iterations else base.max_iterations)
        recipe = replace(base, envs=args.envs or base.envs, iterations=planned, max_iterations=most,
                         eval_episodes=args.episodes or base.eval_episodes, plateau=plateau)
    return StudySettings(out=args.out, quick=args.quick, seeds=args.seeds, device=device, jobs=args.jobs,
                         plant=args.plant, models=models, recipe=recipe, runs=args.runs, timeout=args.timeout,
                         mps=args.mps)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    import signal
    import time

    from ..study.grid import run_study

    signal.signal(signal.SIGTERM, _interrupt)
    t0 = time.time()
    try:
        data = run_study(settings_from_args(args), say=lambda msg: print(msg, flush=True))
    except KeyboardInterrupt:
        print(f"interrupted: re-run the same command to finish what is left ({args.out})")
        return 130
    failed = [c for c in data["cells"] if c.get("status") != "done"]
    print(f"report: {args.out}/report.md and report.html ({time.time() - t0:.0f} s; "
          f"{len(data['cells']) - len(failed)} cells done, {len(failed)} failed)")
    return 1 if failed else 0
