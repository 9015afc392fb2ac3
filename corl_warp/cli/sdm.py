"""``corl-warp sdm``: surrogate drag model commands.

    corl-warp sdm train --linear L.csv --angular A.csv --out SDM.pt [--epochs 200 --hidden 1024 1024 ...]

Interrupted training (Ctrl-C) resumes when the same command is run again. Heavy imports
(torch, pandas) happen inside the handler so ``corl-warp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys

from ..assets import REFERENCE_VEHICLE, asset_name
from ..io.validate import fraction, nonneg_float, nonneg_int, positive_float, positive_int

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("sdm", help="surrogate drag model: train an MLP wrench model from CFD tables")
    sub = p.add_subparsers(dest="sdm_command", metavar="SDM_COMMAND")
    t = sub.add_parser("train", help="train the SDM (paper recipe) from linear and angular wrench tables",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    t.add_argument("--linear", required=True, help="wrench table (CSV/Parquet) of linear-velocity cases")
    t.add_argument("--angular", required=True, help="wrench table (CSV/Parquet) of angular-velocity cases")
    t.add_argument("--out", required=True, help="SDM weights file to write (checkpoint: OUT.ckpt)")
    t.add_argument("--vehicle", default=asset_name(REFERENCE_VEHICLE),
                   help="vehicle USD the tables describe (its identity is stored in the SDM file)")
    t.add_argument("--epochs", type=positive_int, default=200)
    t.add_argument("--hidden", type=positive_int, nargs="+", default=[1024, 1024], help="hidden layer widths")
    t.add_argument("--activation", default="relu", choices=["relu", "tanh", "silu"])
    t.add_argument("--lr-linear", type=positive_float, default=2e-3)
    t.add_argument("--lr-angular", type=positive_float, default=2e-4)
    t.add_argument("--batch-linear", type=positive_int, default=64)
    t.add_argument("--batch-angular", type=positive_int, default=32)
    t.add_argument("--weight-decay", type=nonneg_float, default=0.0)
    t.add_argument("--val-fraction", type=fraction, default=0.1)
    t.add_argument("--test-fraction", type=fraction, default=0.1)
    t.add_argument("--seed", type=nonneg_int, default=0)
    t.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint and start over")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=_train)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _train(args) -> int:
    from ..errors import InputError
    from ..io.outputs import check_outputs
    from ..sdm.file import vehicle_identity
    from ..sdm.train import SDMTrainConfig, checkpoint_path, train_sdm
    from ..vehicle import load_vehicle

    check_outputs(files={"--out": args.out, "--out (its checkpoint)": checkpoint_path(args.out)},
                  inputs={"--linear": args.linear, "--angular": args.angular, "--vehicle": args.vehicle})
    if args.val_fraction + args.test_fraction >= 0.9:
        raise InputError(f"--val-fraction + --test-fraction must leave at least 10% of the rows for training, "
                         f"got {args.val_fraction} + {args.test_fraction}")
    vehicle = vehicle_identity(load_vehicle(args.vehicle))
    cfg = SDMTrainConfig(
        hidden=tuple(args.hidden), activation=args.activation, epochs=args.epochs,
        lr_linear=args.lr_linear, lr_angular=args.lr_angular,
        batch_linear=args.batch_linear, batch_angular=args.batch_angular, weight_decay=args.weight_decay,
        val_fraction=args.val_fraction, test_fraction=args.test_fraction, seed=args.seed,
        device=getattr(args, "device", None), vehicle=vehicle, resume=not args.fresh,
        progress=not args.no_progress,
    )
    try:
        res = train_sdm(args.linear, args.angular, args.out, cfg)
    except KeyboardInterrupt:
        print(f"\ninterrupted; run the same command again to resume from {checkpoint_path(args.out)}", file=sys.stderr)
        return 130
    md = res.metadata
    print(f"wrote {res.path} (vehicle: {md['vehicle']})")
    for net, label in (("lin", "linear"), ("ang", "angular")):
        n = md["nets"][net]
        rmse = ", ".join(f"{k} {v:.4g}" for k, v in n["test_rmse"].items())
        print(f"  {label} net: {n['dataset']['rows']} rows, best epoch {n['best_epoch']}, test RMSE [N, N m]: {rmse}")
    return 0
