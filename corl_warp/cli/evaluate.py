"""``corl-warp evaluate``: success rate, final errors and control effort of a policy on held-out episodes.

    corl-warp evaluate --policy runs/box_balanced/exported/policy.pt --model box --episodes 200 --out eval.json
"""

from __future__ import annotations

from ..io.validate import fraction, nonneg_float, nonneg_int, positive_int

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="evaluate a TorchScript pose policy on held-out episodes",
                              description="Run a TorchScript policy deterministically on held-out pose episodes "
                                          "(a seed stream disjoint from training's) of a model, and report success "
                                          "rate (||p|| <= 0.20 m and orientation error <= 25 deg held over the "
                                          "last 1 s), final errors and control effort as JSON.")
    p.add_argument("--policy", required=True, help="TorchScript policy (exported/policy.pt)")
    p.add_argument("--model", default="box", help="model file (TOML), or box | linear | sdm (default: box)")
    p.add_argument("--episodes", type=positive_int, default=100, help="episodes, run in parallel (default: 100)")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--out", default=None, help="JSON report (written atomically); printed in any case")
    p.add_argument("--payload", type=nonneg_float, default=0.0, help="payload mass at the stern [kg] (e.g. 0.907)")
    p.add_argument("--dr-volume", type=fraction, default=0.0, help="buoyancy volume randomisation, fraction (default 0)")
    p.add_argument("--dr-cob", type=nonneg_float, default=0.0, help="COB randomisation radius [m] (default 0)")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    import torch
    import warp as wp

    from ..io.outputs import check_outputs
    from ..train.evaluate import EvalConfig, evaluate

    check_outputs(files={"--out": args.out}, inputs={"--policy": args.policy, "--model": args.model})
    if args.threads:
        torch.set_num_threads(args.threads)
    wp.config.log_level = wp.LOG_WARNING
    cfg = EvalConfig(policy=args.policy, model=args.model, episodes=args.episodes, seed=args.seed, out=args.out,
                     device=args.device, dr_volume_frac=args.dr_volume, dr_cob_radius=args.dr_cob,
                     payload_mass=args.payload)
    r = evaluate(cfg)
    summary = {k: r[k] for k in ("episodes", "success_rate", "failures", "final_pos_err_m", "final_ori_err_deg",
                                 "control_effort_s")}
    print(json.dumps(summary, indent=2))
    if args.out:
        print(f"report written to {args.out}")
    return 0
