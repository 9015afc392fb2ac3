"""Waypoint missions flown by a policy on any model: N runs at once, one per world of a Simulator.

:func:`fly` runs the protocol of a :class:`~corl_warp.missions.Pattern` (tank box or field U,
:mod:`corl_warp.missions`) in ``runs`` parallel worlds. Each run has its own

- start jitter: the start position moved by a point uniform in a ball of ``jitter_pos`` [m], the
  start yaw by a value uniform in +/- ``jitter_yaw_deg``;
- domain-randomisation draw: displaced volume uniform in V0 (1 +/- ``dr_volume_frac``), COB offset
  moved by a point uniform in a ball of ``dr_cob_radius`` [m] (the training ranges by default);

and all runs may carry a point payload (``payload_mass`` [kg] at ``payload_pos``, body frame from the
nominal COM; mass, COM, inertia and COB shift as in :mod:`corl_warp.train.randomization`).

At every control step each run's observation is made for its current waypoint, the policy's
commands are held over the step (zero-order hold), and the run's :class:`~corl_warp.missions.Mission`
switches waypoints by the pattern's rule; a segment not finished within the pattern's timeout counts
as not reached and the mission moves on. A run's trajectory ends at the sample that finished its
last segment. A run whose state became non-finite stops there; its remaining segments count as not
reached.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..missions import Mission, MissionResult, Pattern, observations
from ..rotations import yaw_quat

__all__ = ["FlightConfig", "Flight", "fly", "segment_rows"]


@dataclass(frozen=True)
class FlightConfig:
    """How the runs of a mission differ and what they carry (see the module docstring)."""

    runs: int = 5
    seed: int = 0
    jitter_pos: float = 0.15  # [m] start position uniform in this ball about the pattern's start
    jitter_yaw_deg: float = 10.0  # [deg] start yaw uniform in +/- this about the pattern's heading
    dr_volume_frac: float = 0.01  # [-] volume uniform in V0 (1 +/- this); the training range
    dr_cob_radius: float = 0.01  # [m] COB offset + a point uniform in this ball; the training range
    payload_mass: float = 0.0  # [kg] point payload (0: none); 0.907 kg in the payload study
    payload_pos: tuple[float, float, float] = (-0.35, 0.0, 0.0)  # [m] body frame from the nominal COM (stern)
    dt: float = 0.02  # [s] control step
    substeps: int = 2

    def validate(self) -> None:
        if self.runs < 1:
            raise InputError(f"runs must be >= 1, got {self.runs}")
        for name in ("jitter_pos", "jitter_yaw_deg", "dr_volume_frac", "dr_cob_radius", "payload_mass"):
            if not getattr(self, name) >= 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.dr_volume_frac >= 1:
            raise InputError(f"dr_volume_frac must be < 1, got {self.dr_volume_frac}")
        if not self.dt > 0 or self.substeps < 1:
            raise InputError(f"need dt > 0 and substeps >= 1 (got {self.dt}, {self.substeps})")


@dataclass
class Flight:
    """The runs of one mission: results, trajectories and what each run drew."""

    pattern: Pattern
    config: FlightConfig
    results: list[MissionResult]
    times: list[np.ndarray]  # per run (K_i,) [s]
    states: list[np.ndarray]  # per run (K_i, 13)
    commands: list[np.ndarray]  # per run (K_i, T)
    starts: np.ndarray  # (N, 13) start states
    volume: np.ndarray  # (N,) [m^3] drawn displaced volume
    cob: np.ndarray  # (N, 3) [m] drawn COB from the COM
    diverged: list[int] = field(default_factory=list)  # runs whose state became non-finite


def _ball(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return d * radius * rng.random((n, 1)) ** (1.0 / 3.0)


def _start_states(pattern: Pattern, cfg: FlightConfig, rng: np.random.Generator) -> np.ndarray:
    n = cfg.runs
    s = np.zeros((n, 13), dtype=np.float64)
    s[:, 0:3] = pattern.start.position + _ball(rng, n, cfg.jitter_pos)
    q0 = pattern.start.quat
    heading = 2.0 * np.arctan2(q0[2], q0[3])  # the patterns start level
    yaw = heading + np.deg2rad(cfg.jitter_yaw_deg) * rng.uniform(-1.0, 1.0, n)
    s[:, 3:7] = np.array([yaw_quat(a) for a in yaw])
    return s


def _simulator(model, cfg: FlightConfig, rng: np.random.Generator, device):
    """The Simulator of ``cfg.runs`` worlds with each world's buoyancy draw and the payload."""
    from ..simulator import Simulator
    from ..train.randomization import (MassProperties, buoyancy_arrays, payload_mass_properties, per_world_buoyancy,
                                       private_model)

    n = cfg.runs
    model = private_model(model)
    buoy = model.effect("buoyancy")
    if buoy is None and (cfg.dr_volume_frac > 0 or cfg.dr_cob_radius > 0):
        raise InputError(f"the model ({', '.join(model.effect_names)}) has no 'buoyancy' effect to randomise: "
                         "pass dr_volume_frac = dr_cob_radius = 0")
    if buoy is not None:
        per_world_buoyancy(model, n)
    sim = Simulator(model, n, device=device, dt=cfg.dt, substeps=cfg.substeps, check_every=0)
    m = sim.newton_model
    vol = buoy.values["volume"].reshape(-1).astype(np.float64) if buoy is not None else np.zeros(n)
    cob = buoy.values["cob"].reshape(-1, 3).astype(np.float64) if buoy is not None else np.zeros((n, 3))
    props = MassProperties(float(m.body_mass.numpy()[0]), m.body_com.numpy()[0].astype(np.float64),
                           m.body_inertia.numpy()[0].astype(np.float64), vol, cob)
    if cfg.payload_mass > 0:
        props = payload_mass_properties(props, cfg.payload_mass, cfg.payload_pos)
        sim.set_mass_properties(mass=props.mass, com=props.com, inertia=props.inertia)
    volume = np.broadcast_to(props.volume, (n,)) * (1.0 + rng.uniform(-cfg.dr_volume_frac, cfg.dr_volume_frac, n))
    cob_draw = np.broadcast_to(props.cob_from_com, (n, 3)) + _ball(rng, n, cfg.dr_cob_radius)
    if buoy is not None:
        v_arr, c_arr = buoyancy_arrays(buoy)
        v_arr.assign(volume.astype(np.float32))
        c_arr.assign(cob_draw.astype(np.float32))
    return sim, volume, cob_draw


def fly(policy, model, pattern: Pattern, cfg: FlightConfig | None = None, device=None) -> Flight:
    """Fly ``pattern`` with ``policy`` (a callable (N, 17) observations -> (N, T) commands) on ``model``
    (a HydroModel): ``cfg.runs`` runs at once, one per world (see the module docstring)."""
    cfg = cfg or FlightConfig()
    cfg.validate()
    rng = np.random.default_rng(cfg.seed)
    starts = _start_states(pattern, cfg, rng)
    sim, volume, cob = _simulator(model, cfg, rng, device)
    n, nt = cfg.runs, model.vehicle.num_thrusters
    sim.set_states(starts)
    missions = [Mission(pattern) for _ in range(n)]
    max_steps = int(np.ceil(pattern.num_segments * pattern.timeout / cfg.dt)) + pattern.num_segments + 1
    t_rec = np.zeros(max_steps + 1)
    x_rec = np.full((max_steps + 1, n, 13), np.nan)
    c_rec = np.zeros((max_steps + 1, n, nt))
    last = np.full(n, -1)
    active = np.ones(n, dtype=bool)
    diverged = []
    states = sim.states().astype(np.float64)
    for k in range(max_steps + 1):
        t = k * cfg.dt
        bad = active & ~np.all(np.isfinite(states), axis=1)
        for i in np.nonzero(bad)[0]:
            active[i] = False
            diverged.append(int(i))
        if not active.any():
            break
        goal_pos = np.array([m.goal.position for m in missions])
        goal_quat = np.array([m.goal.quat for m in missions])
        obs = observations(goal_pos, goal_quat, np.where(np.isfinite(states), states, 0.0))
        cmd = np.asarray(policy(obs), dtype=np.float64).reshape(n, -1)
        if cmd.shape[1] != nt:
            raise InputError(f"the policy returned {cmd.shape[1]} commands per world; the vehicle has {nt} thrusters")
        cmd = np.where(np.isfinite(cmd), np.clip(cmd, -1.0, 1.0), 0.0)
        cmd[~active] = 0.0
        t_rec[k], x_rec[k], c_rec[k] = t, states, cmd
        for i in np.nonzero(active)[0]:
            missions[i].update(t, states[i], cmd[i])
            last[i] = k
            if missions[i].done:
                active[i] = False
        if not active.any():
            break
        sim.set_commands(cmd)
        sim.step()
        states = sim.states().astype(np.float64)
    rows = [np.arange(last[i] + 1) for i in range(n)]
    return Flight(pattern, cfg, [m.result for m in missions], [t_rec[r] for r in rows],
                  [x_rec[r, i] for i, r in enumerate(rows)], [c_rec[r, i] for i, r in enumerate(rows)], starts,
                  volume, cob, diverged)


def segment_rows(flight: Flight) -> list[dict]:
    """One row per run and segment (every segment of the pattern: one a run never finished counts as not
    reached, its metrics NaN): run, segment, reported, reached, traversal_time_s, mean_cross_track_m,
    control_effort_s, t_start_s, t_end_s."""
    out = []
    for run, res in enumerate(flight.results):
        done = {s.index: s for s in res.segments}
        for k in range(flight.pattern.num_segments):
            s = done.get(k)
            out.append({"run": run, "segment": k, "reported": k in flight.pattern.report,
                        "reached": bool(s.reached) if s else False,
                        "traversal_time_s": s.traversal_time if s else np.nan,
                        "mean_cross_track_m": s.mean_cross_track if s else np.nan,
                        "control_effort_s": s.control_effort if s else np.nan,
                        "t_start_s": s.t_start if s else np.nan, "t_end_s": s.t_end if s else np.nan})
    return out
