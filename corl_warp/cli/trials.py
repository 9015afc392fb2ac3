"""``corl-warp trials``: make synthetic identification trials with the simulator.

    corl-warp trials coastdown --model M.toml --axes u,v,w,p,q,r --n-per-direction 10 \
        --noise realistic|none|SCALE --out DIR --seed S
    corl-warp trials excitation --model M.toml --n-trials 4 --duration 30 --kind steps|multisine|mixed \
        --noise realistic --out DIR --seed S

All trials of one call run as parallel worlds; logs (docs/spec/data-formats.md) are written to DIR
(``coastdown_<axis>_<pos|neg>.csv`` or ``excitation.csv``) with ``trials.json`` describing them.
"""

from __future__ import annotations

from ..io.validate import nonneg_float, nonneg_int, positive_float, positive_int

__all__ = ["register"]


def _common(p) -> None:
    p.add_argument("--model", required=True, metavar="M.toml", help="model file (the truth the trials follow)")
    p.add_argument("--noise", default="realistic",
                   help="sensor noise: realistic (5 mm, 5 mm/s, 3 mrad/s, 2 mrad), none, or a scale "
                        "(default realistic)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the logs and trials.json")
    p.add_argument("--seed", type=nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--dt", type=positive_float, default=0.02, help="control and log step [s] (default 0.02)")
    p.add_argument("--substeps", type=positive_int, default=2, help="physics substeps per step (default 2)")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv", help="log format (default csv)")


def register(subparsers) -> None:
    p = subparsers.add_parser("trials", help="make synthetic coast-down or excitation trials with the simulator",
                              description="Simulate identification trials (all as parallel worlds) and write logs.")
    sub = p.add_subparsers(dest="trials_command", metavar="KIND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    c = sub.add_parser("coastdown", help="drive along one axis, cut thrust, drift to rest (the paper's protocol)")
    _common(c)
    c.add_argument("--axes", default="u,v,w,p,q,r", help="body axes, comma separated (default u,v,w,p,q,r)")
    c.add_argument("--n-per-direction", type=positive_int, default=10, help="trials per axis and direction (default 10)")
    c.add_argument("--speeds", type=positive_float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="translational start speeds [m/s] (default 0.2 1.0)")
    c.add_argument("--rates", type=positive_float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="rotational start rates [rad/s] (default 0.3 1.2)")
    c.add_argument("--drive", type=positive_float, default=6.0, help="drive time [s] (default 6)")
    c.add_argument("--coast", type=positive_float, default=8.0, help="coast time [s] (default 8)")
    c.set_defaults(func=_coastdown)

    e = sub.add_parser("excitation", help="random steps or multisines of the body wrench on all thrusters")
    _common(e)
    e.add_argument("--n-trials", type=positive_int, default=4, help="trials (default 4)")
    e.add_argument("--duration", type=positive_float, default=30.0, help="trial length [s] (default 30)")
    e.add_argument("--kind", choices=("steps", "multisine", "mixed"), default="steps", help="signal (default steps)")
    e.add_argument("--amplitude", type=nonneg_float, default=1.0, help="wrench scale (default 1)")
    e.set_defaults(func=_excitation)


def _manifest(args, kind: str, **extra) -> dict:
    from pathlib import Path

    return {"kind": kind, "model": str(Path(args.model).resolve()), "noise": args.noise, "seed": args.seed,
            "dt": args.dt, "substeps": args.substeps, **extra}


def _check(args) -> None:
    from ..io.outputs import check_outputs

    check_outputs(dirs={"--out": (args.out, ["coastdown_*", "excitation.*", "trials.json"])},
                  inputs={"--model": args.model})


def _report(paths, logs) -> None:
    for p, (name, df) in zip(paths, logs.items()):
        print(f"wrote {p}: {df['trial'].nunique()} trials, {len(df)} rows")


def _coastdown(args) -> int:
    from ..model import load_model
    from ..sysid.trials import ROT_SPEEDS, TRANS_SPEEDS, coastdown_trials, write_trials

    _check(args)
    model = load_model(args.model)
    speeds = tuple(args.speeds) if args.speeds else TRANS_SPEEDS
    rates = tuple(args.rates) if args.rates else ROT_SPEEDS
    logs = coastdown_trials(model, args.axes, args.n_per_direction, trans_speeds=speeds, rot_speeds=rates,
                            drive_time=args.drive, coast_time=args.coast, noise=args.noise, seed=args.seed,
                            dt=args.dt, substeps=args.substeps, device=args.device)
    paths = write_trials(logs, args.out, args.format,
                         _manifest(args, "coastdown", axes=args.axes, n_per_direction=args.n_per_direction,
                                   speeds=speeds, rates=rates, drive=args.drive, coast=args.coast))
    _report(paths, logs)
    return 0


def _excitation(args) -> int:
    from ..model import load_model
    from ..sysid.trials import excitation_trials, write_trials

    _check(args)
    model = load_model(args.model)
    logs = excitation_trials(model, args.n_trials, args.duration, kind=args.kind, amplitude=args.amplitude,
                             noise=args.noise, seed=args.seed, dt=args.dt, substeps=args.substeps,
                             device=args.device)
    paths = write_trials(logs, args.out, args.format,
                         _manifest(args, "excitation", n_trials=args.n_trials, duration=args.duration,
                                   signal=args.kind, amplitude=args.amplitude))
    _report(paths, logs)
    return 0
