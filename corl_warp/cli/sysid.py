"""``corl-warp sysid``: identify model coefficients from vehicle logs.

    corl-warp sysid coastdown LOG... --vehicle USD --out LINEAR.toml

fits the paper's linear diagonal drag (per axis and direction, heave buoyancy bias
removed) to coast-down logs, with the vehicle's hydrostatics (buoyancy, weight, the
restoring moment of its COB) and rigid-body coupling in each trial's ODE, prints the
coefficients with their standard errors (and flags fits far worse than the noise, with
the likely cause) and writes a model file (vehicle, buoyancy, linear_drag) that the
simulator loads.
"""

from __future__ import annotations

import argparse
import math

from ..assets import REFERENCE_VEHICLE, asset_name
from ._args import add_logs, add_max_gap
from ..io.validate import PARAM_LIMIT, fraction, nonneg_float

__all__ = ["register"]


def _six(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 6 numbers, got '{text}'") from None
    if len(values) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 numbers, got {len(values)}")
    if not all(math.isfinite(v) and abs(v) <= PARAM_LIMIT for v in values):
        raise argparse.ArgumentTypeError(f"expected 6 finite numbers within +/-{PARAM_LIMIT:g}, got '{text}'")
    return values


def register(subparsers) -> None:
    p = subparsers.add_parser("sysid", help="identify model coefficients from vehicle logs",
                              description="System identification from trajectory logs.")
    sub = p.add_subparsers(dest="sysid_command", metavar="METHOD")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    c = sub.add_parser("coastdown", help="linear diagonal drag from coast-down trials (the paper's system ID)",
                       description="Fit m dv/dt = -d v + (hydrostatics, coupling) per axis and direction (+ heave "
                                   "buoyancy bias) to coast-down logs by RK4 integration and least squares; write a "
                                   "linear_drag model file.")
    add_logs(c)
    c.add_argument("--vehicle", default=asset_name(REFERENCE_VEHICLE),
                   help="vehicle USD: mass, inertia, hydrostatics, dead bands (default: the reference AUV)")
    c.add_argument("--out", required=True, metavar="LINEAR.toml", help="model file to write")
    c.add_argument("--added-mass", type=_six, default=None, metavar="M6",
                   help="6 added masses [kg x3, kg m^2 x3] added to the mass and inertia diagonal, e.g. '5,8,20,0,0,0'")
    c.add_argument("--dead-band", type=fraction, default=None,
                   help="a row coasts when every |command| is at most this (default: the vehicle's thruster dead bands)")
    c.add_argument("--fill", type=nonneg_float, default=None,
                   help="coefficient for axes/directions without trials (default: missing trials are an error)")
    add_max_gap(c)
    c.add_argument("--no-bias", action="store_true", help="do not estimate the heave buoyancy bias (hold it at 0)")
    c.add_argument("--fixed-v0", action="store_true",
                   help="take each trial's first coasting sample as the exact initial velocity (default: estimate it)")
    c.add_argument("--net-buoyancy", action="store_true",
                   help="keep the fitted bias in the model as a net_buoyancy effect (default: removed)")
    c.add_argument("--no-hydrostatics", action="store_true",
                   help="leave the vehicle's buoyancy, weight and restoring moment out of the ODE (the paper's literal "
                        "1-DOF model; roll and pitch of a vehicle with its COB above the COM then come out wrong)")
    c.add_argument("--no-coupling", action="store_true", help="leave the rigid-body (and added-mass) Coriolis terms out")
    c.add_argument("--fixed-cob", action="store_true",
                   help="take the USD's COB height as exact (default: the roll and pitch trials refine it)")
    c.add_argument("--strict", action="store_true",
                   help="exit with status 3 when a fit is flagged (RMSE far above the noise; the model is still written)")
    c.add_argument("--trials", action="store_true", help="also print one line per trial (start row, v0, RMSE)")
    c.set_defaults(func=_coastdown)


def _coastdown(args) -> int:
    from ..io.outputs import check_outputs
    from ..sysid.coastdown import AXES, fit_coastdown, write_model_toml

    check_outputs(files={"--out": args.out}, inputs={"LOG": args.logs, "--vehicle": args.vehicle})
    result = fit_coastdown(args.logs, args.vehicle, added_mass=args.added_mass, dead_band=args.dead_band,
                           fill=args.fill, fit_bias=not args.no_bias, fit_v0=not args.fixed_v0,
                           hydrostatics=not args.no_hydrostatics, coupling=not args.no_coupling,
                           fit_cob=not args.fixed_cob, max_gap=args.max_gap)
    print(result.table())
    if args.trials:
        print()
        print(f"{'source':<32} {'trial':<10} {'row':>6} {'axis':<4} {'v0':>8} {'s':>6} {'rmse':>9} {'noise':>9}")
        for f in result.trials:
            print(f"{f.source[-32:]:<32} {f.trial:<10} {f.start_row:>6} {AXES[f.axis] + ('+' if f.direction > 0 else '-'):<4} "
                  f"{f.v0:>8.3f} {f.duration:>6.1f} {f.rmse:>9.3g} {f.noise:>9.3g}")
    out = write_model_toml(result, args.out, net_buoyancy=args.net_buoyancy)
    print(f"wrote {out}")
    return 3 if args.strict and result.flags else 0
