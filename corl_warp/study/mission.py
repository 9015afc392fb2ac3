"""``corl-warp mission``'s work: check the inputs, fly the runs, write the per-segment metrics, the
trajectories and the top-view figure.

Output folder:

- ``segments.csv``: one row per run and segment: ``run, segment, reported, reached,
  traversal_time_s, mean_cross_track_m, control_effort_s, t_start_s, t_end_s`` (a segment a run
  never finished: not reached, metrics empty);
- ``mission.json``: the same rows, each run's start and draws, the summary over the reported
  segments, the definitions and the inputs;
- ``logs/run_<k>.csv``: each run's trajectory in the trajectory-log format
  (docs/spec/data-formats.md), so ``corl-warp view --log logs/run_0.csv --pattern tank`` replays it;
- ``paths.png``: the runs' paths from above against the pattern.

The summary counts, over the reported segments of all runs (tank: the last 3 of 4; field: all 3),
the waypoints reached, and gives the medians of the per-segment metrics over the segments reached.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_write_text
from ..missions import PATTERNS, make_pattern
from .fly import Flight, FlightConfig, fly, segment_rows

__all__ = ["MissionSpec", "run_mission", "write_flight", "summarize", "plain", "METRICS", "DEFINITIONS"]

#: per-segment metrics: column, unit, label
METRICS = (("mean_cross_track_m", "m", "mean cross-track error"), ("traversal_time_s", "s", "traversal time"),
           ("control_effort_s", "s", "control effort"))

DEFINITIONS = {
    "reached": "the segment's waypoint reached within its timeout (tank: ||p|| <= 0.20 m and orientation error "
               "<= 25 deg; field: ||p|| <= 0.5 m)",
    "mean_cross_track_m": "distance of the COM from the line through the segment, time-averaged over the "
                          "segment (trapezoidal rule)",
    "traversal_time_s": "time from the sample that finished the previous segment (or the start) to the sample "
                        "that finished this one",
    "control_effort_s": "zero-order-hold time integral over the segment of the sum over the thrusters of PWM^2",
    "reported": "the segments the protocol reports: tank the last 3 of 4 (the U-shape), field all 3",
    "summary": "waypoints reached over the reported segments of all runs; medians over the reported segments "
               "that were reached",
}


@dataclass(frozen=True)
class MissionSpec:
    """One ``corl-warp mission`` call."""

    policy: str  # TorchScript policy file
    model: str  # model file, or box | linear | sdm | plant
    pattern: str = "tank"  # tank | field
    runs: int = 5
    seed: int = 0
    timeout: float | None = None  # [s] per segment (None: the pattern's, 60 s)
    payload_mass: float = 0.0  # [kg] at the stern
    jitter_pos: float = FlightConfig.jitter_pos
    jitter_yaw_deg: float = FlightConfig.jitter_yaw_deg
    dr_volume_frac: float = FlightConfig.dr_volume_frac
    dr_cob_radius: float = FlightConfig.dr_cob_radius
    device: str | None = None


def _pattern(spec: MissionSpec):
    if spec.pattern not in PATTERNS:
        raise InputError(f"--pattern: unknown pattern '{spec.pattern}' (allowed: {', '.join(PATTERNS)})")
    pat = make_pattern(spec.pattern)
    if spec.timeout is not None:
        if not (spec.timeout > 0 and math.isfinite(spec.timeout)):
            raise InputError(f"--timeout must be a positive number of seconds, got {spec.timeout}")
        from dataclasses import replace

        pat = replace(pat, timeout=float(spec.timeout))
    return pat


def summarize(rows: list[dict]) -> dict:
    """Waypoints reached over the reported segments, and medians of the metrics over those reached."""
    rep = [r for r in rows if r["reported"]]
    ok = [r for r in rep if r["reached"]]
    out = {"reported_segments": len(rep), "waypoints_reached": len(ok)}
    for key, _, _ in METRICS:
        vals = [r[key] for r in ok if np.isfinite(r[key])]
        out[f"median_{key}"] = float(np.median(vals)) if vals else None
    return out


def write_flight(out: str | Path, flight: Flight, meta: dict, title: str = "") -> dict:
    """Write a flight's files into ``out`` (see the module docstring); returns the JSON document."""
    import pandas as pd

    from ..io.logs import write_log
    from ..rollout import log_frame
    from .plots import top_view

    out = Path(out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    rows = segment_rows(flight)
    atomic_write_text(out / "segments.csv", pd.DataFrame(rows).to_csv(index=False, float_format="%.6g"))
    logs = []
    for i, (t, x, c) in enumerate(zip(flight.times, flight.states, flight.commands)):
        if len(t) < 2:
            continue
        p = out / "logs" / f"run_{i}.csv"
        write_log(log_frame(t, x, c, trial=f"run{i}"), p)
        logs.append(str(p.relative_to(out)))
    top_view(flight, out / "paths.png", title)
    doc = {
        **meta,
        "pattern": flight.pattern.name,
        "timeout_s": flight.pattern.timeout,
        "flight": asdict(flight.config),
        "summary": summarize(rows),
        "runs": [{"run": i, "start": flight.starts[i].tolist(), "volume_m3": float(flight.volume[i]),
                  "cob_m": flight.cob[i].tolist(), "diverged": i in flight.diverged,
                  "success": bool(res.success)} for i, res in enumerate(flight.results)],
        "segments": rows,
        "logs": logs,
        "figure": "paths.png",
        "definitions": DEFINITIONS,
    }
    atomic_write_text(out / "mission.json", json.dumps(plain(doc), indent=2, allow_nan=False) + "\n")
    return doc


def run_mission(spec: MissionSpec, out: str | Path, model=None, policy=None, title: str = "") -> dict:
    """Check the inputs (pattern, model file, policy against the vehicle), fly ``spec.runs`` runs and write
    the outputs into ``out``. ``model`` (a HydroModel) and ``policy`` (a callable) skip loading."""
    from ..train.runner import resolve_device, resolve_model
    from .policy import load_checked_policy
    from .recipe import resolve_study_model

    pattern = _pattern(spec)
    cfg = FlightConfig(runs=spec.runs, seed=spec.seed, jitter_pos=spec.jitter_pos, jitter_yaw_deg=spec.jitter_yaw_deg,
                       dr_volume_frac=spec.dr_volume_frac, dr_cob_radius=spec.dr_cob_radius,
                       payload_mass=spec.payload_mass)
    cfg.validate()
    device = resolve_device(spec.device)
    if model is None:
        model = resolve_model(None, resolve_study_model(spec.model))
    if policy is None:
        policy = load_checked_policy(spec.policy, model.vehicle.num_thrusters, device)
    flight = fly(policy, model, pattern, cfg, device=device)
    meta = {"policy": str(spec.policy), "model": str(spec.model), "effects": model.effect_names, "device": device}
    return write_flight(out, flight, meta, title or f"{Path(str(spec.policy)).name} on {spec.model}: {pattern.name}")


def plain(x):
    """``x`` with numpy scalars as Python numbers and NaN as None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    return x if x is None or isinstance(x, str) else str(x)
