"""`corl-warp cfd run` and `corl-warp cfd convergence`: OpenFOAM sweeps and the mesh study.

    corl-warp cfd run PLAN.csv --out DIR [--workers K | --ray ADDRESS] [--level 3]
    corl-warp cfd run --kind linear --n 150 --out DIR
    corl-warp cfd convergence --velocity 1 0 0 0 0 0 --levels 2 3 4 --out DIR
    corl-warp cfd mirror DIR/wrench_table.parquet --out mirrored.parquet
    corl-warp cfd fit-hull-drag --table DIR/wrench_table.parquet --out hull_drag_cfd.toml

Exit status of ``run``: 0 when every case of the plan is finished, 4 when some failed (listed
at the end, details in DIR/failed/), 130 when interrupted (rerun the command to resume).
"""

from __future__ import annotations

import signal
import sys
from contextlib import contextmanager

from ..assets import REFERENCE_VEHICLE

__all__ = ["add_subcommands"]


def _solver_args(q) -> None:
    q.add_argument("--vehicle", default=REFERENCE_VEHICLE, help=f"vehicle USD (default {REFERENCE_VEHICLE})")
    q.add_argument("--level", type=int, default=3, help="refinement level on the hull (default 3)")
    q.add_argument("--background", type=int, default=24, help="background cells per side of the domain (default 24)")
    q.add_argument("--iterations", type=int, default=600, help="SIMPLE iterations at most (default 600)")
    q.add_argument("--average", type=int, default=100, help="final iterations averaged (default 100)")
    q.add_argument("--timeout", type=float, default=900.0, help="wall seconds per attempt of a case (default 900)")
    q.add_argument("--mesh-cache", default=None, help="mesh cache folder (default ~/.cache/corl_warp/cfd-meshes)")


def add_subcommands(s) -> None:
    q = s.add_parser("run", help="OpenFOAM sweep (simpleFoam, k-omega SST) into a wrench table; resumable")
    q.add_argument("plan", nargs="?", help="CSV/Parquet of body velocities u v w p q r (optional 'case' ids); "
                                           "or use --kind and --n")
    q.add_argument("--out", required=True, help="output folder (results per case, wrench_table.parquet/.csv)")
    q.add_argument("--kind", choices=("linear", "angular", "coupled"), help="sample the plan (as 'cfd sample')")
    q.add_argument("--n", type=int, help="cases to sample with --kind")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--max-lin", type=float, default=1.0, help="|u|,|v|,|w| bound [m/s] when sampling (default 1.0)")
    q.add_argument("--max-ang", type=float, default=1.5, help="|p|,|q|,|r| bound [rad/s] when sampling (default 1.5)")
    q.add_argument("--first", type=int, default=None, metavar="N",
                   help="only the plan's first N cases (a partial pass; rerun without it for the rest)")
    q.add_argument("--workers", type=int, default=1, help="solvers at once: local threads, or CPUs of --ray local")
    q.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the cases as Ray tasks: 'auto', a cluster address, or 'local' (start one here)")
    _solver_args(q)
    q.add_argument("--retry-failed", action="store_true", help="run again the cases that failed before")
    q.add_argument("--keep-cases", action="store_true", help="keep each case folder (in the scratch folder)")
    q.add_argument("--scratch", default=None, help="folder for the running cases (default: the system temp dir)")
    q.add_argument("--no-progress", action="store_true")
    q.set_defaults(func=run_sweep_cmd)

    c = s.add_parser("convergence", help="mesh study: one velocity at several levels, with the Richardson estimate")
    c.add_argument("--velocity", type=float, nargs=6, required=True, metavar=("U", "V", "W", "P", "Q", "R"))
    c.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4])
    c.add_argument("--out", required=True, help="folder for mesh_study.md and its CSVs")
    _solver_args(c)
    c.set_defaults(func=run_convergence_cmd)

    m = s.add_parser("mirror", help="add the mirror images of a wrench table's rows (planes the hull is symmetric in)")
    m.add_argument("table", help="wrench table (CSV/Parquet)")
    m.add_argument("--out", required=True, help="table to write (.csv or .parquet)")
    m.add_argument("--vehicle", default=REFERENCE_VEHICLE, help=f"vehicle USD (default {REFERENCE_VEHICLE})")
    m.set_defaults(func=run_mirror_cmd)

    f = s.add_parser("fit-hull-drag", help="compare hull_drag with CFD tables per component and fit its coefficients")
    f.add_argument("--table", action="append", required=True, help="CFD wrench table; repeat for several")
    f.add_argument("--out", required=True, help="model file to write (buoyancy + the fitted hull_drag)")
    f.add_argument("--vehicle", default=REFERENCE_VEHICLE, help=f"vehicle USD (default {REFERENCE_VEHICLE})")
    f.set_defaults(func=run_fit_cmd)


def _settings(args):
    from ..cfd.case import SolverSettings
    from ..cfd.mesh import MeshSpec

    s = SolverSettings(iterations=args.iterations, average=args.average, timeout=args.timeout)
    return MeshSpec(level=args.level, background=args.background), s


@contextmanager
def _sigterm_as_interrupt():
    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_sweep_cmd(args) -> int:
    from ..cfd.sweep import plan_from_samples, plan_from_table, run_sweep
    from ..errors import InputError
    from ..assets import resolve_asset

    if (args.plan is None) == (args.kind is None):
        raise InputError("give either a PLAN file or --kind with --n")
    if args.kind is not None and (args.n is None or args.n < 1):
        raise InputError("--kind needs --n >= 1")
    plan = (plan_from_table(args.plan) if args.plan else
            plan_from_samples(args.kind, args.n, args.seed, args.max_lin, args.max_ang))
    if args.first is not None:
        if args.first < 1:
            raise InputError(f"--first must be >= 1, got {args.first}")
        plan.cases = plan.cases[: args.first]
    spec, settings = _settings(args)
    with _sigterm_as_interrupt():
        res = run_sweep(plan, args.out, resolve_asset(args.vehicle), spec, settings, workers=args.workers,
                        ray_address=args.ray, mesh_cache=args.mesh_cache, scratch=args.scratch,
                        retry_failed=args.retry_failed, keep_cases=args.keep_cases, progress=not args.no_progress)
    total = len(plan.cases) + len(plan.invalid)
    print(f"{args.out}: {res.done}/{total} cases finished ({res.ran} in this run), {len(res.failed)} failed"
          + (f"; table {res.table} (+ .csv)" if res.table else ""))
    for cid, msg in res.failed.items():
        print(f"  failed {cid}: {msg}")
    if res.interrupted:
        print("interrupted: run the same command again to resume", file=sys.stderr)
        return 130
    return 4 if res.failed else 0


def run_convergence_cmd(args) -> int:
    from ..cfd.convergence import mesh_study, study_markdown, write_study
    from ..assets import resolve_asset

    spec, settings = _settings(args)
    per_level, rich = mesh_study(resolve_asset(args.vehicle), args.velocity, args.levels, settings, spec,
                                 mesh_cache=args.mesh_cache)
    paths = write_study(per_level, rich, args.velocity, args.out)
    print(study_markdown(per_level, rich, args.velocity))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def run_mirror_cmd(args) -> int:
    from ..cfd.hull import hull_from_vehicle
    from ..cfd.symmetry import mirror_axes, mirror_table
    from ..io.tables import read_wrench_table, write_wrench_table
    from ..assets import resolve_asset
    from ..vehicle import load_vehicle

    axes = mirror_axes(hull_from_vehicle(load_vehicle(resolve_asset(args.vehicle))))
    df = read_wrench_table(args.table)
    out = mirror_table(df, axes)
    write_wrench_table(out, args.out)
    names = "".join("xyz"[a] for a in axes) or "none"
    print(f"wrote {args.out}: {len(out)} rows from {len(df)} (hull mirror planes normal to: {names})")
    return 0


def run_fit_cmd(args) -> int:
    import pandas as pd

    from ..cfd.calibrate import compare_components, fit_hull_drag
    from ..io.tables import read_wrench_table
    from ..model import model_from_effects
    from ..assets import resolve_asset
    from ..vehicle import load_vehicle

    vehicle = load_vehicle(resolve_asset(args.vehicle))
    table = pd.concat([read_wrench_table(t) for t in args.table], ignore_index=True)
    fit = fit_hull_drag(table, vehicle, device=args.device)
    coeffs = {k: fit[k] for k in ("cp", "cb", "cf", "k_pot")}
    default = model_from_effects(["hull_drag"], vehicle=vehicle)
    fitted = model_from_effects(["buoyancy", ("hull_drag", coeffs)], vehicle=vehicle)
    fitted.description = (f"hull_drag fit to {len(table)} CFD rows ({', '.join(args.table)}) by corl-warp cfd "
                          f"fit-hull-drag; scaled residual RMS {fit['fit_rms']:.3f} (defaults: {fit['default_rms']:.3f})")
    fitted.save(args.out)
    both = compare_components(table, default, args.device).merge(
        compare_components(table, fitted.without("buoyancy"), args.device), on="component", suffixes=("", "_fit"))
    print("model / CFD per component (least-squares ratio; 1 = right on average):")
    print(both[["component", "ratio", "corr", "ratio_fit", "corr_fit", "rms_cfd"]].to_string(index=False,
                                                                                           float_format="%.3g"))
    print("fitted: " + ", ".join(f"{k} = {v:.4g}" for k, v in coeffs.items()) + f"; wrote {args.out}")
    return 0
