"""`corl-warp drag-errors`: the paper's Table I for any set of models against a wrench table."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("drag-errors", help="force/moment RMSE and MAE of models against a wrench table (Table I)")
    p.add_argument("--table", required=True, help="wrench table (e.g. coupled CFD cases)")
    p.add_argument("--model", action="append", required=True, help="model file; repeat for each model")
    p.add_argument("--out", default="drag_errors", help="output folder (CSV, Markdown, PNG)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..cfd.drag_errors import drag_errors, markdown, write_report
    from ..io.outputs import check_outputs
    from ..io.tables import read_wrench_table
    from ..model import load_model

    check_outputs(dirs={"--out": (args.out, ["drag_errors.*"])}, inputs={"--table": args.table, "--model": args.model})

    table = read_wrench_table(args.table)
    models = {}
    for m in args.model:
        name = Path(m).stem
        if name in models:
            name = str(m)
        models[name] = load_model(m)
    res = drag_errors(table, models, device=args.device)
    paths = write_report(res, args.out)
    print(markdown(res))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
