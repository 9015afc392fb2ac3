"""``corl-warp train``: PPO training of the pose controller (rsl-rl).

    corl-warp train --drag box --reward balanced --envs 1024 --iterations 300 --out runs/box_balanced

The defaults are the paper's PPO (5 epochs, 4 mini-batches, adaptive KL, lr 5e-4, gamma 0.99) and
reward coefficients. The CPU main job (examples/train_sdm.py) adds, e.g.:

    --reward-coeffs lambda_pw=1,pw_scale=3,lambda_pf=0.5,pf_scale=0.2 --obs-normalization
    --init-std 0.5 --entropy-coef 0.005 --no-value-clip
"""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a pose controller with PPO (rsl-rl)",
                              description="Train a 6-DOF pose controller with rsl-rl PPO on N parallel worlds. "
                                          "Writes TensorBoard logs, checkpoints and exported policies to --out.")
    p.add_argument("--drag", choices=("box", "linear", "sdm"), default="box",
                   help="drag model: box = buoyancy + inertia_box; linear = assets/models/linear_sysid.toml; "
                        "sdm = assets/models/sdm.toml (default: box)")
    p.add_argument("--model", default=None, help="model file (TOML); overrides --drag")
    p.add_argument("--reward", choices=("balanced", "conservative", "aggressive", "survey"), default="balanced")
    p.add_argument("--reward-coeffs", default="", metavar="K=V,...",
                   help="override reward coefficients, e.g. 'p_scale=3' (default: the paper's values)")
    p.add_argument("--obs-normalization", action="store_true",
                   help="empirical observation normalisation in actor and critic (default off, as isaac-auv-env)")
    p.add_argument("--init-std", type=float, default=1.0, help="initial action std (default 1.0, as isaac-auv-env)")
    p.add_argument("--final-std", type=float, default=None,
                   help="cap the action std from --std-anneal-start of the run on, falling linearly to this at "
                        "the last iteration (default: no cap)")
    p.add_argument("--std-anneal-start", type=float, default=0.5,
                   help="fraction of the iterations after which --final-std applies (default 0.5)")
    p.add_argument("--entropy-coef", type=float, default=0.0, help="PPO entropy bonus (default 0.0)")
    p.add_argument("--no-value-clip", action="store_true",
                   help="unclipped value loss (default: PPO's clipped value loss, clip 0.2)")
    p.add_argument("--hidden", type=int, nargs="+", default=[64, 64], help="actor and critic MLP widths (default 64 64)")
    p.add_argument("--envs", type=int, default=None, help="parallel worlds (default: 10000 on CUDA, 1024 on the CPU)")
    p.add_argument("--iterations", type=int, default=300, help="PPO iterations (default: 300)")
    p.add_argument("--steps-per-env", type=int, default=24, help="rollout steps per iteration (default: 24)")
    p.add_argument("--save-interval", type=int, default=50, help="iterations between checkpoints (default: 50)")
    p.add_argument("--out", required=True, help="output folder (logs, checkpoints, exported policy)")
    p.add_argument("--resume", default=None, metavar="CKPT", help="checkpoint (model_<it>.pt) to resume from")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dr-volume", type=float, default=0.01, help="volume randomisation, fraction (default 0.01)")
    p.add_argument("--dr-cob", type=float, default=0.01, help="COB offset randomisation radius [m] (default 0.01)")
    p.add_argument("--payload", type=float, default=0.0, help="payload mass at the stern during training [kg]")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (1 is best on a shared machine)")
    p.add_argument("--no-export", action="store_true", help="skip the TorchScript/ONNX export")
    p.add_argument("--verbose", action="store_true", help="also print rsl-rl's full block per iteration")
    p.add_argument("--view", action="store_true", help="stream a few training worlds live to a viser viewer (URL printed)")
    p.add_argument("--view-port", type=int, default=8080, help="viewer port (0: any free port)")
    p.add_argument("--view-worlds", type=int, default=4, help="worlds shown by --view")
    p.set_defaults(func=run)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    import signal

    import torch
    import warp as wp

    from ..train.runner import TrainConfig, train

    if args.threads:
        torch.set_num_threads(args.threads)
    wp.config.log_level = wp.LOG_WARNING
    # SIGTERM (a scheduler's stop) saves a checkpoint as Ctrl-C does
    signal.signal(signal.SIGTERM, _interrupt)
    cfg = TrainConfig(drag=args.drag, model=args.model, reward=args.reward, reward_overrides=args.reward_coeffs,
                      obs_normalization=args.obs_normalization, num_envs=args.envs, init_std=args.init_std,
                      final_std=args.final_std, std_anneal_start=args.std_anneal_start,
                      entropy_coef=args.entropy_coef, use_clipped_value_loss=not args.no_value_clip,
                      hidden_dims=tuple(args.hidden),
                      iterations=args.iterations, out=args.out, resume=args.resume, seed=args.seed,
                      device=args.device, num_steps_per_env=args.steps_per_env, save_interval=args.save_interval,
                      dr_volume_frac=args.dr_volume, dr_cob_radius=args.dr_cob, payload_mass=args.payload,
                      export=not args.no_export, verbose=args.verbose, view=args.view, view_port=args.view_port,
                      view_worlds=args.view_worlds)
    result = train(cfg)
    if result.history:
        h = result.history
        per_it = sum(r["collect_s"] + r["learn_s"] for r in h) / len(h)
        print(f"done: {len(h)} iterations in {result.seconds:.0f} s ({per_it:.2f} s/it); "
              f"checkpoint {result.checkpoint}")
    return 130 if result.interrupted else 0
