"""``corl-warp train``: PPO training of the pose controller (rsl-rl).

    corl-warp train --drag box --reward balanced --envs 1024 --iterations 300 --out runs/box_balanced

Every option's default is the field of :class:`corl_warp.train.config.TrainConfig` it sets (the
paper's PPO: 5 epochs, 4 mini-batches, adaptive KL, lr 5e-4, gamma 0.99, and its reward
coefficients); ``--set PATH=VALUE`` sets any other field (``--set ppo.desired_kl=0.02
env.spawn_radius=3``). The CPU main job (examples/train_sdm.py) adds, e.g.:

    --reward-coeffs lambda_pw=1,pw_scale=3,lambda_pf=0.5,pf_scale=0.2 --obs-normalization
    --init-std 0.5 --entropy-coef 0.005 --no-value-clip

``--nproc N`` trains in N processes of this node (one per GPU: ``cuda:0`` .. ``cuda:N-1``; on the CPU
any N, with the gloo backend), each with ``--envs`` worlds of its own, through torchrun: it runs
``python -m torch.distributed.run --standalone --nproc-per-node N -m corl_warp.cli train ...`` with
these settings (as ``--set PATH=VALUE``), which can also be typed directly
(:mod:`corl_warp.train.distributed`).
"""

from __future__ import annotations

import argparse
import typing

__all__ = ["register", "config_from_args", "launch_argv", "OPTIONS"]

#: (flag, TrainConfig field path, argparse keywords, help); each default is read from TrainConfig()
OPTIONS = (
    ("--drag", "drag", {"choices": ("box", "linear", "sdm")},
     "drag model: box = buoyancy + inertia_box; linear = assets/models/linear_sysid.toml; "
     "sdm = assets/models/sdm.toml"),
    ("--model", "model", {}, "model file (TOML); overrides --drag"),
    ("--reward", "env.reward", {"choices": ("balanced", "conservative", "aggressive", "survey")}, "reward set"),
    ("--reward-coeffs", "env.reward_overrides", {"metavar": "K=V,..."},
     "override reward coefficients, e.g. 'p_scale=3' (empty: the paper's values)"),
    ("--reward-scale", "env.reward_scale", {}, "PPO sees this times the reward"),
    ("--obs-normalization", "policy.obs_normalization", {},
     "empirical observation normalisation in actor and critic"),
    ("--init-std", "policy.init_std", {}, "initial action std"),
    ("--final-std", "policy.final_std", {},
     "cap the action std from --std-anneal-start of the run on, falling linearly to this at the last "
     "iteration (none: no cap)"),
    ("--std-anneal-start", "policy.std_anneal_start", {}, "fraction of the iterations after which --final-std applies"),
    ("--entropy-coef", "ppo.entropy_coef", {}, "PPO entropy bonus"),
    ("--value-clip", "ppo.use_clipped_value_loss", {}, "PPO's clipped value loss (clip = ppo.clip_param)"),
    ("--hidden", "policy.hidden_dims", {}, "actor and critic MLP widths"),
    ("--envs", "env.num_envs", {}, "parallel worlds (none: 10000 on CUDA, 1024 on the CPU)"),
    ("--iterations", "iterations", {}, "PPO iterations"),
    ("--steps-per-env", "ppo.num_steps_per_env", {}, "rollout steps per iteration"),
    ("--save-interval", "save_interval", {}, "iterations between checkpoints"),
    ("--out", "out", {}, "output folder (logs, checkpoints, exported policy)"),
    ("--resume", "resume", {"metavar": "CKPT"}, "checkpoint (model_<it>.pt) to resume from"),
    ("--seed", "env.seed", {}, "seed of torch and of the env's random streams"),
    ("--dr-volume", "env.dr_volume_frac", {}, "volume randomisation, fraction"),
    ("--dr-cob", "env.dr_cob_radius", {}, "COB offset randomisation radius [m]"),
    ("--payload", "env.payload_mass", {}, "payload mass at the stern during training [kg]"),
    ("--export", "export", {}, "export the TorchScript/ONNX policy at the end"),
    ("--verbose", "verbose", {}, "also print rsl-rl's full block per iteration"),
    ("--view", "view.enabled", {}, "stream a few training worlds live to a viser viewer (URL printed)"),
    ("--view-port", "view.port", {}, "viewer port (0: any free port)"),
    ("--view-worlds", "view.worlds", {}, "worlds shown by --view"),
    ("--view-every", "view.every", {}, "env steps between frames of --view"),
)


def _add_option(p, flag: str, path: str, kw: dict, help_text: str, types: dict, defaults) -> None:
    from ..io.validate import number, positive_int
    from ..train.config import get_field

    t = types[path]
    default = get_field(defaults, path)
    args = typing.get_args(t)
    optional = type(None) in args
    if optional:
        t = next(a for a in args if a is not type(None))
    kw = dict(kw, default=list(default) if isinstance(default, tuple) else default,
              help=f"{help_text} (default: %(default)s)")
    if t is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif typing.get_origin(t) is tuple:
        kw.update(type=positive_int, nargs="+")
    elif t in (int, float):  # finite numbers; whole numbers for counts (ranges: TrainConfig.validate)
        kw["type"] = number(t, none=optional)
    p.add_argument(flag, **kw)


def register(subparsers) -> None:
    from ..io.validate import positive_int
    from ..train.config import TrainConfig, config_fields

    p = subparsers.add_parser("train", help="train a pose controller with PPO (rsl-rl)",
                              description="Train a 6-DOF pose controller with rsl-rl PPO on N parallel worlds. "
                                          "Writes TensorBoard logs, checkpoints and exported policies to --out.")
    types = {path: t for path, (t, _) in config_fields(TrainConfig).items()}
    defaults = TrainConfig()
    for flag, path, kw, help_text in OPTIONS:
        _add_option(p, flag, path, kw, help_text, types, defaults)
    p.add_argument("--set", nargs="+", default=[], metavar="PATH=VALUE",
                   help="set any TrainConfig field, e.g. ppo.desired_kl=0.02 env.spawn_radius=3 (applied last)")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (1 is best on a shared machine)")
    p.add_argument("--nproc", type=positive_int, default=None, metavar="N",
                   help="train in N processes through torchrun, each with --envs worlds: one per GPU on CUDA "
                        "(N at most the visible GPUs), any N on the CPU (gloo); rank 0 logs and writes")
    p.set_defaults(func=run)


def config_from_args(args):
    """The :class:`~corl_warp.train.config.TrainConfig` of parsed ``corl-warp train`` arguments."""
    from ..train.config import TrainConfig, apply_overrides, set_field

    cfg = TrainConfig(device=getattr(args, "device", None))
    for flag, path, _, _ in OPTIONS:
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        cfg = set_field(cfg, path, tuple(value) if isinstance(value, list) else value)
    return apply_overrides(cfg, args.set)


def run(args) -> int:
    import torch
    import warp as wp

    from ..io.outputs import check_outputs
    from ..train.config import DRAG_MODELS
    from ..train.distributed import ranks_from_env
    from ..train.runner import train

    if args.threads:
        torch.set_num_threads(args.threads)
    wp.config.log_level = wp.LOG_WARNING
    # SIGTERM (a scheduler's stop) saves a checkpoint as Ctrl-C does (corl_warp.cli.main makes it a KeyboardInterrupt)
    cfg = config_from_args(args)
    cfg.validate()
    # (the folder may hold the --model and --resume files of an earlier run: model.toml is then not rewritten,
    # checkpoints get new iteration numbers)
    check_outputs(dirs={"--out": (cfg.out, ["config.json"])},
                  inputs={"--model": cfg.model if cfg.model not in DRAG_MODELS else None, "--resume": cfg.resume})
    if args.nproc is not None and args.nproc > 1:
        return _launch(args.nproc, cfg, args.threads)
    result = train(cfg)
    if not ranks_from_env().main:
        return 130 if result.interrupted else 0
    if result.history:
        h = result.history
        per_it = sum(r["collect_s"] + r["learn_s"] for r in h) / len(h)
        print(f"done: {len(h)} iterations in {result.seconds:.0f} s ({per_it:.2f} s/it); "
              f"checkpoint {result.checkpoint}")
    return 130 if result.interrupted else 0


def launch_argv(cfg, device: str, threads: int | None = None) -> list[str]:
    """``corl_warp.cli`` arguments that train ``cfg`` on ``device`` ("cpu" or "cuda": each process its
    own GPU): every setting that differs from TrainConfig's defaults as one ``--set PATH=VALUE``."""
    from ..train.config import override_items

    items = override_items(cfg, skip=("device",))
    return (["--device", device, "train"] + (["--set", *items] if items else [])
            + (["--threads", str(threads)] if threads else []))


def _launch(nproc: int, cfg, threads: int | None) -> int:
    """``cfg`` trained in ``nproc`` processes by torch.distributed.run; its exit status."""
    import shlex
    import signal
    import subprocess

    import torch

    from ..errors import InputError
    from ..train.distributed import check_nproc, ranks_from_env, torchrun_command
    from ..train.runner import read_checkpoint, resolve_device, resolve_model

    if ranks_from_env().distributed:
        raise InputError("--nproc inside a torchrun process: start either torchrun or --nproc, not both")
    if cfg.device not in (None, "cpu", "cuda"):
        raise InputError(f"--nproc uses cuda:0 .. cuda:{nproc - 1} (one per process): pass --device cuda, "
                         f"not {cfg.device}")
    device = resolve_device(cfg.device)
    check_nproc(nproc, device, torch.cuda.device_count() if device.startswith("cuda") else 0)
    if cfg.resume:  # the inputs fail here, once, before any process starts
        read_checkpoint(cfg.resume)
    resolve_model(cfg.drag, cfg.model)
    cmd = torchrun_command(nproc, launch_argv(cfg, "cuda" if device.startswith("cuda") else "cpu", threads))
    print(f"launching {nproc} processes: {shlex.join(cmd)}", flush=True)
    proc = subprocess.Popen(cmd)
    try:
        return proc.wait()
    except KeyboardInterrupt:  # Ctrl-C reaches the workers itself; SIGTERM (here) is passed on: they save a checkpoint
        proc.send_signal(signal.SIGTERM)
        proc.wait()
        return 130
