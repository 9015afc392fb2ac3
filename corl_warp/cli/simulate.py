"""`corl-warp simulate` and `corl-warp wrench`: run a model on commands, or evaluate its wrench on a table."""

from __future__ import annotations

from pathlib import Path

from ..io.validate import positive_float, positive_int


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run one vehicle from rest under a command sequence; write a trajectory log")
    p.add_argument("--model", required=True, help="model file (TOML)")
    p.add_argument("--commands", required=True, help="CSV/Parquet with columns t, cmd0..cmd{T-1}, one per thruster of the model's vehicle (held until the next row)")
    p.add_argument("--out", required=True, help="trajectory log to write (CSV or Parquet)")
    p.add_argument("--dt", type=positive_float, default=0.02, help="control/log step [s] (default 0.02)")
    p.add_argument("--substeps", type=positive_int, default=2, help="physics substeps per step (default 2)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="[s] from the first command's time (default: until the last command's time)")
    p.set_defaults(func=run_simulate)

    p = sub.add_parser("wrench", help="evaluate the model's hydrodynamic wrench at a table's body velocities")
    p.add_argument("--model", required=True, help="model file (TOML)")
    p.add_argument("--table", required=True, help="CSV/Parquet with columns u v w p q r (wrench columns optional)")
    p.add_argument("--out", required=True, help="table to write: the input with Fx..Mz from the model")
    p.set_defaults(func=run_wrench)


def _device(args):
    return args.device


def run_simulate(args) -> int:
    from ..io.logs import log_format, write_log
    from ..io.outputs import check_outputs
    from ..model import load_model
    from ..rollout import read_commands, simulate_commands

    check_outputs(files={"--out": args.out}, inputs={"--model": args.model, "--commands": args.commands})
    log_format(args.out)
    model = load_model(args.model)
    t, cmd = read_commands(args.commands, model.vehicle.num_thrusters)
    if args.duration is None and len(t) < 2:
        from ..errors import InputError

        raise InputError(f"{args.commands}: a single row spans no time: give --duration")
    log = simulate_commands(model, t, cmd, dt=args.dt, substeps=args.substeps, duration=args.duration,
                            device=_device(args))
    write_log(log, args.out)
    last = log.iloc[-1]
    print(f"wrote {args.out}: {len(log)} rows, t = {log.t.iloc[0]:.2f}..{last.t:.2f} s; final position "
          f"({last.x:.3f}, {last.y:.3f}, {last.z:.3f}) m, surge {last.u:.3f} m/s")
    return 0


def run_wrench(args) -> int:
    import numpy as np

    from ..io.atomic import write_frame
    from ..io.outputs import check_outputs
    from ..io.tables import VELOCITY_COLUMNS, WRENCH_COLUMNS, read_wrench_table, table_format
    from ..model import load_model
    from ..simulator import Simulator

    check_outputs(files={"--out": args.out}, inputs={"--model": args.model, "--table": args.table})
    table_format(args.out)
    model = load_model(args.model)
    table = read_wrench_table(args.table, require_wrench=False)
    nu = table[list(VELOCITY_COLUMNS)].to_numpy(dtype=np.float32)
    sim = Simulator(model, num_worlds=len(nu), device=_device(args), check_every=0)
    wrench = sim.hydro_wrench(nu)
    bad = ~np.isfinite(wrench).all(axis=1)
    if bad.any():  # never a NaN written: name the first row the model cannot evaluate
        from ..errors import InputError

        raise InputError(f"{args.table}: row {int(np.argmax(bad)) + 1}: the model's wrench is not finite at "
                         f"this velocity ({int(bad.sum())} such row(s)); nothing written")
    out = table.copy()
    for k, c in enumerate(WRENCH_COLUMNS):
        out[c] = wrench[:, k]
    write_frame(out, Path(args.out))
    print(f"wrote {args.out}: {len(out)} rows, model {', '.join(model.effect_names) or '(no effects)'}")
    return 0
