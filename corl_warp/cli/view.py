"""`corl-warp view`: the browser viewer (headless; open the printed URL).

    corl-warp view --log LOG.csv [--log LOG2.csv] [--pattern field]   replay logs, time slider
    corl-warp view --manual --model M.toml                            thruster sliders, live
    corl-warp view --policy P.pt --model M.toml --pattern tank|field  fly a waypoint mission
"""

from __future__ import annotations

import math

from ..io.validate import finite_float, nonneg_float, port, positive_float


def register(sub) -> None:
    p = sub.add_parser("view", help="browser viewer: replay logs, fly by hand, or fly a mission with a policy",
                       description=__doc__.split("\n\n")[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--log", action="append", metavar="LOG", help="trajectory log to replay (CSV/Parquet); "
                      "give twice to compare two logs")
    mode.add_argument("--manual", action="store_true", help="drive a live Simulator with one slider per thruster")
    mode.add_argument("--policy", metavar="P.pt", help="TorchScript policy: 17 observations -> one command per thruster")
    p.add_argument("--model", help="model file (TOML) for --manual/--policy, and the vehicle of --log replays "
                   "(default: reference vehicle, buoyancy + inertia_box)")
    p.add_argument("--pattern", choices=("tank", "field"), help="waypoint pattern (required with --policy; "
                   "optional with --log: goals and per-segment metrics)")
    p.add_argument("--scene", default=None, help="reef, tank, none, or a scene USD (default: tank for the tank "
                   "pattern, else reef)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=port, default=8080, help="TCP port (default 8080; 0: any free port)")
    p.add_argument("--duration", type=positive_float, default=None, help="stop after this many seconds (scripted runs)")
    p.add_argument("--fps", type=nonneg_float, default=30.0, help="replay frame rate cap (0: as fast as possible)")
    p.add_argument("--speed", type=positive_float, default=1.0, help="live modes: simulated seconds per wall second")
    p.add_argument("--start", type=finite_float, default=0.0, help="replay: start at this log time [s]")
    p.add_argument("--commands", help="manual: initial slider values, comma-separated, e.g. 0.4,0.4,0,0,0,0")
    p.add_argument("--once", action="store_true", help="policy: fly the mission once (default: repeat)")
    p.set_defaults(func=run_view)


def _scene(args):
    from ..scenes.reef import read_scene

    name = args.scene or ("tank" if args.pattern == "tank" else "reef")
    return None if name == "none" else read_scene(name)


def _pattern(args, scene):
    from ..missions import make_pattern

    if args.pattern is None:
        return None
    if scene is not None and scene.pattern == args.pattern:
        return make_pattern(args.pattern, origin=scene.pattern_origin, heading=scene.pattern_heading)
    return make_pattern(args.pattern)


def _sigterm_stops() -> None:
    """Make SIGTERM (``kill PID``) stop the viewer like closing it: the loop ends at its next frame,
    the server closes, exit 0 (a flag the loops read, see corl_warp.viewer.core.request_stop)."""
    import signal
    import threading

    from ..viewer.core import request_stop

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda signum, frame: request_stop())


def run_view(args) -> int:
    import warp as wp

    from ..errors import InputError

    wp.config.log_level = wp.LOG_WARNING
    _sigterm_stops()
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise InputError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.log and len(args.log) > 4:
        raise InputError(f"--log given {len(args.log)} times; at most 4 logs are shown together")
    if args.policy and args.pattern is None:
        raise InputError("--policy needs --pattern tank|field")
    scene = _scene(args)
    pattern = _pattern(args, scene)
    try:
        return _dispatch(args, scene, pattern)
    except KeyboardInterrupt:  # Ctrl-C before the viewer loop began; the viewer was closed on the way out
        print("viewer stopped")
        return 0


def _dispatch(args, scene, pattern) -> int:
    from ..errors import InputError

    common = dict(host=args.host, port=args.port, duration=args.duration)
    if args.log:
        from ..viewer.replay import replay_logs

        from ..model import load_model

        vehicle = load_model(args.model).vehicle if args.model else None  # the logs' vehicle (default: reference)
        stats = replay_logs(args.log, scene=scene, pattern=pattern, vehicle=vehicle, fps=args.fps,
                            start_time=args.start, **common)
        print(f"replayed {stats['frames']} frames in {stats['seconds']:.1f} s ({stats['fps']:.1f} frames/s)")
    elif args.manual:
        from ..viewer.live import run_manual

        cmds = None
        if args.commands:
            try:
                cmds = [float(c) for c in args.commands.split(",")]
            except ValueError:
                raise InputError(f"--commands must be comma-separated numbers, got '{args.commands}'") from None
            if not all(math.isfinite(c) and abs(c) <= 1.0 for c in cmds):
                raise InputError(f"--commands must be numbers in [-1, 1], got '{args.commands}'")
        stats = run_manual(args.model, scene=scene, pattern=pattern, device=args.device, commands=cmds, **common)
        print(f"simulated {stats['sim_time']:.1f} s in {stats['seconds']:.1f} s")
    else:
        from ..viewer.live import run_policy

        stats = run_policy(args.policy, pattern, args.model, scene=scene, device=args.device, speed=args.speed,
                           loop=not args.once, **common)
        print(f"simulated {stats['sim_time']:.1f} s in {stats['seconds']:.1f} s; mission: {stats['mission']}")
    return 0
