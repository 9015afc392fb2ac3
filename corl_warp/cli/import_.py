"""``corl-warp import``: trajectory logs from other tools' recordings.

    corl-warp import rosbag BAG --odometry TOPIC --commands TOPIC --out LOG.csv \\
        [--rate 50] [--world-frame enu|ned] [--body-frame flu|frd] [--com-offset X Y Z] \\
        [--vehicle USD] [--mixer FILE.csv | --map=2,0,-1,...] [--max-gap 0.25]

docs/rosbag.md describes the frames, the command messages and the options.
"""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("import", help="make a trajectory log from another tool's recording (ROS bags)",
                              description="Make a trajectory log (docs/spec/data-formats.md) from a recording.")
    sub = p.add_subparsers(dest="import_command", metavar="SOURCE")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    r = sub.add_parser("rosbag", help="odometry and thruster commands from a ROS 1 or ROS 2 bag",
                       description="Read nav_msgs/Odometry and thruster commands (px4_msgs/ActuatorMotors, "
                                   "mavros_msgs/OverrideRCIn through a mixer, or std_msgs/Float64MultiArray) "
                                   "from a bag, convert them to the log's frames (world z up, body x forward / "
                                   "y left / z up at the COM) and resample them to a fixed rate. See docs/rosbag.md.")
    r.add_argument("bag", metavar="BAG", help="rosbag2 folder (sqlite3 or MCAP) or ROS 1 .bag file")
    r.add_argument("--odometry", required=True, metavar="TOPIC", help="nav_msgs/msg/Odometry topic")
    r.add_argument("--commands", required=True, metavar="TOPIC",
                   help="px4_msgs/msg/ActuatorMotors, mavros_msgs/msg/OverrideRCIn or std_msgs/msg/Float64MultiArray "
                        "(or Float32MultiArray) topic")
    r.add_argument("--out", required=True, metavar="LOG.csv", help="trajectory log to write (.csv or .parquet)")
    r.add_argument("--rate", type=float, default=50.0, help="output rate [Hz] (default 50)")
    r.add_argument("--world-frame", choices=("enu", "ned"), default="enu",
                   help="the odometry's world frame: enu (ROS REP-103, default) or ned")
    r.add_argument("--body-frame", choices=("flu", "frd"), default="flu",
                   help="the odometry's body (child) frame: flu (ROS REP-103, default) or frd")
    r.add_argument("--twist-frame", choices=("child", "world"), default="child",
                   help="frame of the odometry's twist: child (the body, as nav_msgs/Odometry defines it; "
                        "default) or world (the pose's frame)")
    r.add_argument("--com-offset", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="COM relative to the odometry frame's origin, body axes x forward / y left / z up [m] "
                        "(default: the odometry frame is the COM)")
    r.add_argument("--stamps", choices=("bag", "header"), default="bag",
                   help="odometry times: bag (record times, shared with the commands; default) or header "
                        "(header.stamp)")
    r.add_argument("--max-gap", type=float, default=0.25,
                   help="longest odometry step interpolated across [s]; a longer one splits the trial (default 0.25)")
    r.add_argument("--max-command-gap", type=float, default=None,
                   help="longest command step held across [s]; a longer one splits the trial "
                        "(default: commands are held however long)")
    r.add_argument("--vehicle", default=None, metavar="USD",
                   help="the vehicle's USD: its thruster count is checked (default: from the mixer, the map "
                        "or the message size)")
    m = r.add_mutually_exclusive_group()
    m.add_argument("--mixer", default=None, metavar="FILE.csv",
                   help="matrix from message values (RC channels normalised) to thruster commands, one row per "
                        "thruster, one column per channel; required for OverrideRCIn")
    m.add_argument("--map", default=None, metavar="I,J,...",
                   help="source value of each thruster, in thruster order; -I reverses it (write --map=-1,0,... "
                        "when the first is negative)")
    r.add_argument("--pwm-neutral", type=float, default=1500.0, help="RC PWM of a zero command [us] (default 1500)")
    r.add_argument("--pwm-range", type=float, default=400.0,
                   help="PWM deviation of a full command [us] (default 400: 1100 .. 1900)")
    r.set_defaults(func=_rosbag)


def _rosbag(args) -> int:
    from ..io.logs import DEFAULT_MAX_GAP, write_log
    from ..io.rosbag import import_rosbag

    thrusters, source = None, "the vehicle"
    if args.vehicle:
        from ..vehicle import load_vehicle

        thrusters, source = load_vehicle(args.vehicle).num_thrusters, f"vehicle {args.vehicle}"
    result = import_rosbag(args.bag, odometry=args.odometry, commands=args.commands, rate=args.rate,
                           world_frame=args.world_frame, body_frame=args.body_frame, twist_frame=args.twist_frame,
                           com_offset=args.com_offset, stamps=args.stamps, max_gap=args.max_gap,
                           max_command_gap=args.max_command_gap, thrusters=thrusters, thrusters_from=source,
                           mixer=args.mixer, channel_map=args.map, pwm_neutral=args.pwm_neutral,
                           pwm_range=args.pwm_range)
    print(result.summary())
    path = write_log(result.log, args.out, max_gap=max(DEFAULT_MAX_GAP, 2.0 / args.rate))
    print(f"wrote {path}: {result.log['trial'].nunique()} trials, {len(result.log)} rows")
    return 0
