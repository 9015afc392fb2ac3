"""``corl-warp mission``: fly a waypoint mission with a policy on any model, N runs at once.

    corl-warp mission --policy runs/x/exported/policy.pt --model plant --pattern tank --runs 5 --out runs/mission

Writes per-segment metrics (``segments.csv``, ``mission.json``), every run's trajectory log
(``logs/run_<k>.csv``, replay with ``corl-warp view --log``) and ``paths.png`` (docs/study.md).
"""

from __future__ import annotations

__all__ = ["register"]


def register(subparsers) -> None:
    from ..study.fly import FlightConfig

    p = subparsers.add_parser(
        "mission", help="fly a waypoint mission (tank box or field U) with a policy on a model, N runs at once",
        description="Fly the CORL-AUV paper's waypoint protocols with a TorchScript policy on any model: tank (1.7 m "
                    "box, 3-D pose at each corner within 0.20 m and 25 deg, the last 3 segments reported) or field "
                    "(U of three 4 m sides, next waypoint within 0.5 m). Each run has its own start jitter and "
                    "buoyancy draw. Writes per-segment metrics as CSV and JSON, each run's trajectory log and a "
                    "top-view figure.")
    p.add_argument("--policy", required=True, help="TorchScript policy (exported/policy.pt): 17 observations -> "
                   "one command per thruster")
    p.add_argument("--model", required=True, help="model file (TOML), or box | linear | sdm | plant (the shipped "
                   "files; plant = assets/models/plant.toml)")
    p.add_argument("--pattern", required=True, help="tank | field")
    p.add_argument("--runs", type=int, default=5, help="runs, flown at once in parallel worlds (default 5)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the start jitter and buoyancy draws")
    p.add_argument("--timeout", type=float, default=None, help="seconds a segment may take before it counts as not "
                   "reached and the mission moves on (default 60)")
    p.add_argument("--payload", type=float, default=0.0, help="payload at the stern [kg] (the paper's: 0.907)")
    p.add_argument("--jitter", type=float, default=FlightConfig.jitter_pos,
                   help="start position jitter: radius of the ball [m] (default %(default)s)")
    p.add_argument("--jitter-yaw", type=float, default=FlightConfig.jitter_yaw_deg,
                   help="start yaw jitter, +/- [deg] (default %(default)s)")
    p.add_argument("--dr-volume", type=float, default=FlightConfig.dr_volume_frac,
                   help="volume draw, fraction (default %(default)s: the training range)")
    p.add_argument("--dr-cob", type=float, default=FlightConfig.dr_cob_radius,
                   help="COB draw radius [m] (default %(default)s)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..study.mission import MissionSpec, run_mission

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    spec = MissionSpec(policy=args.policy, model=args.model, pattern=args.pattern, runs=args.runs, seed=args.seed,
                       timeout=args.timeout, payload_mass=args.payload, jitter_pos=args.jitter,
                       jitter_yaw_deg=args.jitter_yaw, dr_volume_frac=args.dr_volume, dr_cob_radius=args.dr_cob,
                       device=args.device)
    doc = run_mission(spec, args.out)
    s = doc["summary"]
    print(f"{doc['pattern']} mission, {args.runs} runs on {args.model}: {s['waypoints_reached']}/{s['reported_segments']} "
          f"reported waypoints reached; median tracking error {_f(s['median_mean_cross_track_m'], '.3f')} m, "
          f"traversal time {_f(s['median_traversal_time_s'], '.1f')} s, control effort "
          f"{_f(s['median_control_effort_s'], '.1f')} s")
    print(f"wrote {args.out}/segments.csv, mission.json, paths.png and {len(doc['logs'])} trajectory logs in logs/")
    return 0


def _f(x, spec):
    return "n/a" if x is None else format(x, spec)
