"""``corl-warp compare``: replay logs through several models and compare their errors per axis.

    corl-warp compare LOG... --model A.toml [--model B.toml ...] --horizon S --out DIR

prints per-axis velocity RMSE and residual-wrench RMS for each model and writes
``DIR/compare.json``, ``DIR/traces.png`` and ``DIR/errors.png`` (atomically, after all of
them are computed).
"""

from __future__ import annotations

from ..io.validate import nonneg_int, positive_int

__all__ = ["register"]


def register(subparsers) -> None:
    from ._args import add_logs, add_max_gap, add_step

    p = subparsers.add_parser("compare", help="compare models on trajectory logs (velocity and residual-wrench error)",
                              description="Replay trajectory logs through each model with multiple-shooting windows "
                                          "of one horizon; report per-axis velocity RMSE and residual-wrench RMS.")
    p.add_argument("--model", action="append", required=True, metavar="M.toml",
                   help="model file; repeat to compare several")
    add_logs(p)
    p.add_argument("--horizon", default="1.0",
                   help="prediction window [s] from each measured start; 'step' (one row) or 'trial' (default 1.0)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for compare.json, traces.png, errors.png")
    add_step(p)
    p.add_argument("--sg-window", type=positive_int, default=15, help="Savitzky-Golay window [samples, odd] (default 15)")
    p.add_argument("--sg-order", type=nonneg_int, default=3, help="Savitzky-Golay order (default 3)")
    p.add_argument("--plot-trials", type=positive_int, default=2, help="trials drawn in traces.png (default 2)")
    add_max_gap(p)
    p.set_defaults(func=_compare)


def _compare(args) -> int:
    from ..io.outputs import check_outputs
    from ..sysid.compare import compare_models, write_comparison
    from ..sysid.replay import parse_horizon

    check_outputs(dirs={"--out": (args.out, ["compare.json", "traces.png", "errors.png"])},
                  inputs={"LOG": args.logs, "--model": args.model})
    comp = compare_models(args.logs, args.model, parse_horizon(args.horizon), dt=args.dt, substeps=args.substeps,
                          sg_window=args.sg_window, sg_order=args.sg_order, device=args.device,
                          max_gap=args.max_gap)
    print(comp.table())
    for path in write_comparison(comp, args.out, max_trials=max(1, args.plot_trials)):
        print(f"wrote {path}")
    return 0
