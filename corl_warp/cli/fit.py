"""``corl-warp fit``: estimate effect coefficients of a model from trajectory logs.

    corl-warp fit LOG... --model M.toml --free EFFECT[.param][,...] [--free ...] --out FITTED.toml

Effects linear in their coefficients (linear_drag, quadratic_drag, coupled_drag, net_buoyancy,
added_mass, cob_offset, thruster_asymmetry) by weak-form least squares; current and thruster_lag by
multiple-shooting nonlinear least squares through the simulator. Prints estimates with standard errors and 95%
intervals, flags collinear parameters, writes the model (atomically) and FITTED.fit.json beside it.
"""

from __future__ import annotations

from ..io.validate import positive_float, positive_int

__all__ = ["register"]


def register(subparsers) -> None:
    from ..sysid.defaults import ESTIMATE_COND_LIMIT, HORIZON, MAX_NFEV
    from ._args import add_logs, add_max_gap, add_step, add_window

    p = subparsers.add_parser("fit", help="fit effect coefficients of a model to trajectory logs",
                              description="Estimate the named effects' coefficients (an effect the model lacks is "
                                          "added); write the fitted model and a sidecar JSON of uncertainties.")
    add_logs(p)
    p.add_argument("--model", required=True, metavar="M.toml", help="starting model file")
    p.add_argument("--free", action="append", required=True, metavar="EFFECT[.param]",
                   help="effect (default parameter) or effect.param to estimate; repeat, or give several "
                        "separated by commas (e.g. --free linear_drag,quadratic_drag --free current.v_c)")
    p.add_argument("--out", required=True, metavar="FITTED.toml", help="fitted model file (and FITTED.fit.json)")
    add_window(p)
    p.add_argument("--horizon", default=str(HORIZON),
                   help="multiple-shooting window of the nonlinear fit [s] or 'trial' (default %(default)s)")
    add_step(p)
    add_max_gap(p)
    p.add_argument("--cond-limit", type=positive_float, default=ESTIMATE_COND_LIMIT,
                   help="condition number above which parameters are flagged collinear (default %(default)g)")
    p.add_argument("--max-nfev", type=positive_int, default=MAX_NFEV,
                   help="nonlinear fit: most function evaluations (default %(default)s)")
    p.add_argument("--strict", action="store_true", help="exit with status 3 when a parameter is not identifiable")
    p.set_defaults(func=_fit)


def _fit(args) -> int:
    from ..io.outputs import check_outputs
    from ..sysid.fit import fit_model, parse_free, save_fit, sidecar_path
    from ..sysid.replay import parse_horizon

    check_outputs(files={"--out": args.out, "--out (its .fit.json)": sidecar_path(args.out)},
                  inputs={"LOG": args.logs, "--model": args.model})
    free = parse_free(args.free)
    result = fit_model(args.model, args.logs, free, window=args.window, horizon=parse_horizon(args.horizon),
                       dt=args.dt, substeps=args.substeps, cond_limit=args.cond_limit, device=args.device,
                       max_gap=args.max_gap, max_nfev=args.max_nfev)
    print(result.table())
    if args.strict and any(not p.identifiable for p in result.params):
        print("corl-warp fit: not writing: some parameters are not identifiable (--strict)")
        return 3
    model_path, side = save_fit(result, args.out)
    print(f"wrote {model_path} and {side}")
    return 0
