"""`corl-warp cfd sample`: wrench tables from a model (the CFD stand-in), resumable; `cfd run`: OpenFOAM."""

from __future__ import annotations

from ..assets import HULL_DRAG_MODEL, asset_name
from ..io.validate import RATE_LIMIT, SPEED_LIMIT, nonneg_int, number, positive_int
from . import _cfd_run

DEFAULT_MODEL = asset_name(HULL_DRAG_MODEL)


def register(sub) -> None:
    p = sub.add_parser("cfd", help="wrench tables from a model (stand-in for CFD)")
    s = p.add_subparsers(dest="cfd_command", metavar="SUBCOMMAND")
    q = s.add_parser("sample", help="sample body velocities and write the model's hydrodynamic wrench table")
    q.add_argument("--kind", required=True, choices=("linear", "angular", "coupled"))
    q.add_argument("--n", type=number(int, 1, 10 ** 8), required=True, help="rows (1 to 1e8)")
    q.add_argument("--out", required=True, help="table to write (.csv or .parquet)")
    q.add_argument("--model", default=DEFAULT_MODEL, help=f"model file (default {DEFAULT_MODEL}: hull_drag)")
    q.add_argument("--seed", type=nonneg_int, default=0)
    q.add_argument("--max-lin", type=number(float, 0, SPEED_LIMIT, lo_open=True), default=1.0, help="|u|,|v|,|w| bound [m/s] (default 1.0)")
    q.add_argument("--max-ang", type=number(float, 0, RATE_LIMIT, lo_open=True), default=1.5, help="|p|,|q|,|r| bound [rad/s] (default 1.5)")
    q.add_argument("--chunk", type=positive_int, default=8192, help="rows per simulator batch")
    q.set_defaults(func=run_sample)
    _cfd_run.add_subcommands(s)  # cfd run, cfd convergence (OpenFOAM)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_sample(args) -> int:
    from ..cfd.sample import sample_wrench_table
    from ..io.outputs import check_outputs
    from ..io.tables import table_format
    from ..model import load_model

    check_outputs(files={"--out": args.out, "--out (its resume file)": f"{args.out}.partial.npz"},
                  inputs={"--model": args.model})
    table_format(args.out)
    model = load_model(args.model)
    try:
        sample_wrench_table(model, args.kind, args.n, args.out, seed=args.seed, max_lin=args.max_lin,
                            max_ang=args.max_ang, chunk=args.chunk, device=args.device)
    except KeyboardInterrupt:
        print(f"\ninterrupted: rerun the same command to resume ({args.out}.partial.npz holds the rows done)")
        return 130
    print(f"wrote {args.out}: {args.n} {args.kind} rows from {args.model}")
    return 0
