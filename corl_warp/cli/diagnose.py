"""``corl-warp diagnose``: where a model fails on measurements, and which physical effect is missing.

    corl-warp diagnose LOG... --model M.toml --out DIR [--add EFFECT|best]
    corl-warp diagnose --table T.csv --model M.toml --out DIR [--add EFFECT|best]

prints a summary and writes DIR/report.json, DIR/report.html (self-contained) and PNG figures.
``--add`` adds the effect (or the best significant one), fits it, writes
DIR/model_plus_<effect>.toml and reports the held-out error before and after; run diagnose again
on the new model to continue. See docs/diagnosis.md.
"""

from __future__ import annotations

from ..io.validate import nonneg_int, positive_int

__all__ = ["register"]


def register(subparsers) -> None:
    from ..diagnose.defaults import ADD_BLOCKS, FOLDS, HORIZON, NULL_REPLICATES, PERMUTATIONS
    from ._args import add_logs, add_max_gap, add_window

    p = subparsers.add_parser(
        "diagnose", help="find where a model fails on logs or a wrench table and which effect is missing",
        description="Compare a model with trajectory logs (or a wrench table), show where its residual is large "
                    "(per axis, against speed and velocity, over time, per manoeuvre), rank the candidate effects "
                    "of the vocabulary by the held-out share of the residual they explain, with a significance "
                    "verdict calibrated against a null; optionally add the best one and measure the held-out "
                    "error before and after.")
    add_logs(p, nargs="*")
    p.add_argument("--table", metavar="T.csv", default=None, help="diagnose on a wrench table instead of logs")
    p.add_argument("--model", required=True, metavar="M.toml", help="the model file to diagnose")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for report.json, report.html and figures")
    p.add_argument("--add", metavar="EFFECT", default=None,
                   help="add this effect (a vocabulary name, or 'best': the top significant one, else the "
                        "polynomial_drag terms proposed for an unexplained residual), fit it and write "
                        "DIR/model_plus_<effect>.toml")
    p.add_argument("--no-refit", action="store_true",
                   help="with --add: fit only the new effect (default: also refit the model's own drag and "
                        "added-mass parameters)")
    p.add_argument("--candidates", default=None,
                   help="comma-separated candidate effects (default: the whole vocabulary)")
    add_window(p)
    p.add_argument("--folds", type=positive_int, default=FOLDS, help="cross-validation blocks per trial (default %(default)s)")
    p.add_argument("--replicates", type=positive_int, default=NULL_REPLICATES,
                   help="null replicates of the parametric bootstrap (logs; default %(default)s)")
    p.add_argument("--permutations", type=positive_int, default=PERMUTATIONS,
                   help="permutations of the null (tables; default %(default)s)")
    p.add_argument("--horizon", default=str(HORIZON),
                   help="multiple-shooting horizon [s] of the velocity errors and the nonlinear fits "
                        "(default %(default)s)")
    p.add_argument("--blocks", type=positive_int, default=ADD_BLOCKS,
                   help="with --add: blocks per trial, even ones to fit, odd ones held out (default %(default)s)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the noise injection and the null (default 0)")
    add_max_gap(p)
    p.set_defaults(func=_diagnose)


def _diagnose(args) -> int:
    from ..errors import InputError

    if args.table and args.logs:
        raise InputError("give either trajectory logs or --table, not both")
    if not args.table and not args.logs:
        raise InputError("no data: give trajectory logs (LOG...) or --table T.csv")
    if args.add:  # refuse a bad --add before the (long) diagnosis
        from ..diagnose.candidates import VOCABULARY
        from ..diagnose.table import NOT_APPLICABLE

        if args.add != "best" and args.add not in VOCABULARY:
            raise InputError(f"--add {args.add}: not a candidate effect (candidates: {', '.join(VOCABULARY)}, "
                             f"or best)")
        if args.table and args.add in NOT_APPLICABLE:
            raise InputError(f"--add {args.add}: {NOT_APPLICABLE[args.add]}")
    from ..io.outputs import check_outputs

    check_outputs(dirs={"--out": (args.out, ["report.json", "report.html", "*.png", "model_plus_*.toml",
                                             "model_plus_*.fit.json"])},
                  inputs={"LOG": args.logs, "--table": args.table, "--model": args.model})
    if args.table:
        return _table(args)
    return _logs(args)


def _candidates(args, default):
    if not args.candidates:
        return default
    return tuple(c.strip() for c in args.candidates.split(",") if c.strip())


def _logs(args) -> int:
    from ..diagnose.add import add_effect, write_model
    from ..diagnose.candidates import VOCABULARY
    from ..diagnose.logs import diagnose_logs
    from ..diagnose.report import write_log_report
    from ..errors import InputError
    from ..model import load_model
    from ..sysid.replay import parse_horizon

    model = load_model(args.model)
    horizon = parse_horizon(args.horizon)
    diag = diagnose_logs(model, args.logs, window=args.window, folds=args.folds, replicates=args.replicates,
                         seed=args.seed, horizon=horizon, effects=_candidates(args, VOCABULARY), device=args.device,
                         max_gap=args.max_gap)
    print(diag.summary())
    added = None
    if args.add:
        if args.add == "best" and diag.best is None and not (diag.unexplained and diag.unexplained.get("terms")):
            print(f"--add best: nothing to add ({diag.message})")
        elif diag.verdict == "too_short":
            raise InputError(f"--add {args.add}: {diag.message}")
        else:
            added = add_effect(model, diag.trials, args.add, diag, refit=not args.no_refit, window=args.window,
                               horizon=horizon, blocks=args.blocks, device=args.device)
            write_model(added, args.out, model)
            print(added.summary())
    for path in write_log_report(diag, args.out, added):
        print(f"wrote {path}")
    return 0


def _table(args) -> int:
    from pathlib import Path

    from ..diagnose.report import write_table_report
    from ..diagnose.table import TABLE_CANDIDATES, add_effect_table, diagnose_table
    from ..model import load_model
    from ..sysid.replay import WRENCH_AXES

    model = load_model(args.model)
    d = diagnose_table(model, args.table, folds=args.folds, permutations=args.permutations, seed=args.seed,
                       effects=_candidates(args, TABLE_CANDIDATES), device=args.device)
    print(d.summary())
    report = None
    if args.add:
        if args.add == "best" and d.best is None:
            print(f"--add best: nothing to add ({d.message})")
        else:
            new, report = add_effect_table(d, args.add, refit=not args.no_refit)
            path = Path(args.out) / f"model_plus_{report['effect']}.toml"
            new.description = (f"{model.path.name if model.path else 'model'} + {report['effect']} (corl-warp "
                               f"diagnose --table --add); held-out relative error x{report['heldout']['ratio']:.3g}")
            new.save(path)
            report["model_file"] = str(path)
            b, a = report["heldout"]["before"]["rmse"], report["heldout"]["after"]["rmse"]
            print(f"add {report['effect']} ({report['status']}): held-out wrench RMSE before -> after: "
                  + "  ".join(f"{k} {b[k]:.4g}->{a[k]:.4g}" for k in WRENCH_AXES)
                  + f"\n  relative error x{report['heldout']['ratio']:.3g}; new model: {path}")
    for p in write_table_report(d, args.out, report):
        print(f"wrote {p}")
    return 0
