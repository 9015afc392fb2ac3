"""Waypoint missions of the evaluation protocols of the CORL-AUV paper (Roche et al.), and their metrics.

Patterns
  * ``tank``: trace a box with 1.7 m sides, reaching a 3-D pose (position and yaw) at each
    corner; a waypoint is reached when ||p|| <= 0.20 m and the orientation error
    <= 25 deg; a report uses the last 3 of the 4 segments (the "U-shape").
  * ``field``: a U-shape with three 4 m sides; the next waypoint as soon as
    ||p|| <= 0.5 m (no orientation check); every segment is reported.
Both start at ``origin`` heading ``heading`` (yaw [rad]) and turn 90 deg clockwise at each
corner. A waypoint's target orientation is level with the yaw of the leg that arrives at it
(the field protocol: "turn 90 deg clockwise, then drive straight").

Metrics per segment (from the sample where the previous waypoint was reached, or the first
sample, to the sample where this one is):
  * mean cross-track error: e(t) = ||(I - d d^T)(x(t) - x_g)||, the distance from the line
    through the segment (unit direction d, goal x_g), averaged over time (trapezoidal rule);
  * traversal time [s];
  * control effort: zero-order-hold time integral of sum_i PWM_i^2 (command k held from
    t_k to t_{k+1}) [s].

Observation (17 floats) of the policies that fly these missions, in this order:
target orientation quat (xyzw, world-from-body), current orientation quat (xyzw), body-frame
linear velocity [m/s], body-frame angular velocity [rad/s], goal offset in the body frame
R^T (x_g - x) [m]. Action: one command in [-1, 1] per thruster of the vehicle (``vehicle.num_thrusters``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .rotations import quat_conj, quat_mul, quat_rotate_inv, yaw_quat
from .thrust import thrust_to_command

__all__ = ["Waypoint", "Pattern", "Segment", "MissionResult", "Mission", "tank_box", "field_u", "make_pattern",
           "PATTERNS", "OBS_SIZE", "observation", "observations", "orientation_error", "reached", "track",
           "segment_metrics", "cross_track", "control_effort", "PDController"]

OBS_SIZE = 17
TANK_SIDE = 1.7  # [m]
TANK_POS_TOL = 0.20  # [m]
TANK_ANG_TOL = np.deg2rad(25.0)  # [rad]
FIELD_SIDE = 4.0  # [m]
FIELD_POS_TOL = 0.5  # [m]
SEGMENT_TIMEOUT = 60.0  # [s] a segment not finished by then counts as not reached; the mission moves on
TOL_SLACK = 1e-9  # [m, rad] a waypoint exactly at a tolerance counts, whatever the floating-point rounding


def orientation_error(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] between orientations (..., 4) xyzw: 2 acos |<q_a, q_b>|."""
    d = np.abs(np.sum(np.asarray(q_a) * np.asarray(q_b), axis=-1))
    d /= np.linalg.norm(q_a, axis=-1) * np.linalg.norm(q_b, axis=-1)
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


@dataclass(frozen=True)
class Waypoint:
    position: np.ndarray  # (3,) [m] world, COM
    quat: np.ndarray  # (4,) xyzw target orientation (policy input; checked only if the pattern says so)


@dataclass(frozen=True)
class Pattern:
    """A waypoint mission: start pose, goals in order, arrival tolerances, reported segments."""

    name: str
    start: Waypoint
    waypoints: tuple[Waypoint, ...]
    pos_tol: float  # [m]
    ang_tol: float | None  # [rad]; None: orientation not checked
    report: tuple[int, ...]  # segment indices a report uses
    timeout: float = SEGMENT_TIMEOUT  # [s] per segment

    @property
    def num_segments(self) -> int:
        return len(self.waypoints)

    def path(self) -> np.ndarray:
        """(S + 1, 3) polyline: start, then every waypoint."""
        return np.array([self.start.position] + [w.position for w in self.waypoints])

    def segment(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(from, to) positions of segment ``k``."""
        p = self.path()
        return p[k], p[k + 1]

    def start_state(self) -> np.ndarray:
        """(13,) vehicle state at rest at the start pose."""
        s = np.zeros(13, dtype=np.float32)
        s[0:3], s[3:7] = self.start.position, self.start.quat
        return s


def _corners(origin, heading: float, side: float, legs: int) -> tuple[np.ndarray, np.ndarray]:
    pts, yaws = [np.asarray(origin, float)], []
    for k in range(legs):
        yaw = heading - k * np.pi / 2  # clockwise seen from above (z up)
        yaws.append(yaw)
        pts.append(pts[-1] + side * np.array([np.cos(yaw), np.sin(yaw), 0.0]))
    return np.array(pts), np.array(yaws)


def tank_box(side: float = TANK_SIDE, origin=(-TANK_SIDE / 2, TANK_SIDE / 2, -1.0), heading: float = 0.0,
             pos_tol: float = TANK_POS_TOL, ang_tol: float = TANK_ANG_TOL) -> Pattern:
    """The tank box: 4 legs of ``side`` m back to the start corner; the last 3 are reported."""
    pts, yaws = _corners(origin, heading, side, 4)
    pts[-1] = pts[0]  # close the box exactly
    wps = tuple(Waypoint(pts[k + 1], yaw_quat(yaws[k])) for k in range(4))
    return Pattern("tank", Waypoint(pts[0], yaw_quat(heading)), wps, pos_tol, ang_tol, (1, 2, 3))


def field_u(side: float = FIELD_SIDE, origin=(-2.0, 2.0, -2.0), heading: float = 0.0,
            pos_tol: float = FIELD_POS_TOL) -> Pattern:
    """The field U-shape: three legs of ``side`` m, position-only arrival; all reported."""
    pts, yaws = _corners(origin, heading, side, 3)
    wps = tuple(Waypoint(pts[k + 1], yaw_quat(yaws[k])) for k in range(3))
    return Pattern("field", Waypoint(pts[0], yaw_quat(heading)), wps, pos_tol, None, (0, 1, 2))


PATTERNS = {"tank": tank_box, "field": field_u}


def make_pattern(name: str, origin=None, heading: float | None = None, **kw) -> Pattern:
    """``make_pattern("tank" | "field", origin=..., heading=...)`` (defaults: the shipped scenes')."""
    if name not in PATTERNS:
        raise InputError(f"unknown pattern '{name}' (allowed: {', '.join(PATTERNS)})")
    if origin is not None:
        kw["origin"] = origin
    if heading is not None:
        kw["heading"] = heading
    return PATTERNS[name](**kw)


def reached(pattern: Pattern, waypoint: Waypoint, x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Whether positions ``x`` (..., 3) with orientations ``q`` (..., 4) count as arrived (at a tolerance
    counts: ``<=``, up to ``TOL_SLACK`` of rounding)."""
    ok = np.linalg.norm(np.asarray(x) - waypoint.position, axis=-1) <= pattern.pos_tol + TOL_SLACK
    if pattern.ang_tol is not None:
        ok &= orientation_error(q, waypoint.quat) <= pattern.ang_tol + TOL_SLACK
    return ok


def observations(goal_pos: np.ndarray, goal_quat: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(N, 17) float32 policy observations from goals (N, 3), (N, 4) and states (N, 13)."""
    states = np.atleast_2d(states)
    q = states[:, 3:7]
    off = quat_rotate_inv(q, np.atleast_2d(goal_pos) - states[:, 0:3])
    gq = np.broadcast_to(goal_quat, q.shape)
    # the same sign convention as the training env (corl_warp.train.env): qw >= 0
    gq = np.where(gq[:, 3:4] < 0, -gq, gq)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return np.concatenate([gq, q, states[:, 7:10], states[:, 10:13], off], axis=1).astype(np.float32)


def observation(waypoint: Waypoint, state: np.ndarray) -> np.ndarray:
    """(17,) float32 observation of one vehicle ``state`` (13,) flying to ``waypoint``."""
    return observations(waypoint.position[None], waypoint.quat[None], np.asarray(state)[None])[0]


# -- metrics ------------------------------------------------------------------------------

def cross_track(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [m] of points ``x`` (n, 3) from the line through segment a -> b."""
    d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
    r = np.asarray(x) - b
    return np.linalg.norm(r - np.outer(r @ d, d), axis=1)


def control_effort(t: np.ndarray, cmd: np.ndarray) -> float:
    """ZOH integral of sum_i cmd_i^2 over [t[0], t[-1]]: row k held from t[k] to t[k+1]."""
    t, cmd = np.asarray(t, float), np.asarray(cmd, float)
    if len(t) < 2:
        return 0.0
    return float(np.sum(np.sum(cmd[:-1] ** 2, axis=1) * np.diff(t)))


@dataclass(frozen=True)
class Segment:
    index: int
    reached: bool
    t_start: float  # [s]
    t_end: float  # [s]
    mean_cross_track: float  # [m]
    traversal_time: float  # [s]
    control_effort: float  # [s] (PWM^2 s)
    rows: tuple[int, int]  # first and last sample index (inclusive)


def segment_metrics(pattern: Pattern, k: int, t, x, cmd, i0: int, i1: int, ok: bool = True) -> Segment:
    """Metrics of segment ``k`` over samples ``i0..i1`` (inclusive)."""
    t = np.asarray(t, float)
    a, b = pattern.segment(k)
    e = cross_track(np.asarray(x)[i0:i1 + 1], a, b)
    ts = t[i0:i1 + 1]
    T = float(ts[-1] - ts[0])
    mean_e = float(np.trapezoid(e, ts) / T) if T > 0 else float(e[0])
    return Segment(k, bool(ok), float(ts[0]), float(ts[-1]), mean_e, T,
                   control_effort(ts, np.asarray(cmd)[i0:i1 + 1]), (int(i0), int(i1)))


@dataclass
class MissionResult:
    pattern: Pattern
    segments: list[Segment] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return len(self.segments) == self.pattern.num_segments

    @property
    def success(self) -> bool:
        return self.done and all(s.reached for s in self.segments)

    def reported(self) -> list[Segment]:
        """The segments the protocol reports (tank: last 3; field: all)."""
        return [s for s in self.segments if s.index in self.pattern.report]

    def summary(self) -> dict:
        rep = self.reported()
        if not rep:
            return {"segments": 0}
        return {"segments": len(rep), "reached": sum(s.reached for s in rep),
                "mean_cross_track": float(np.mean([s.mean_cross_track for s in rep])),
                "traversal_time": float(np.sum([s.traversal_time for s in rep])),
                "control_effort": float(np.sum([s.control_effort for s in rep]))}


def track(pattern: Pattern, t, x, q, cmd) -> MissionResult:
    """Run the waypoint-switching logic over a whole trajectory (t (n,), x (n, 3), q (n, 4),
    cmd (n, T)) and measure each segment; unfinished segments at the end are left out."""
    t, x, q = np.asarray(t, float), np.asarray(x, float), np.asarray(q, float)
    res = MissionResult(pattern)
    i0 = 0
    for k, wp in enumerate(pattern.waypoints):
        j = i0 if k == 0 else i0 + 1  # as live: the sample that finished a segment is not re-tested
        hit = reached(pattern, wp, x[j:], q[j:])
        late = t[j:] - t[i0] > pattern.timeout
        stop = np.nonzero(hit | late)[0]
        if len(stop) == 0:
            break
        i1 = j + int(stop[0])
        res.segments.append(segment_metrics(pattern, k, t, x, cmd, i0, i1, bool(hit[stop[0]])))
        i0 = i1
    return res


class Mission:
    """Live waypoint switching: call :meth:`update` once per control step."""

    def __init__(self, pattern: Pattern):
        self.pattern = pattern
        self.index = 0
        self._t, self._x, self._q, self._cmd = [], [], [], []
        self._i0 = 0
        self.result = MissionResult(pattern)

    @property
    def done(self) -> bool:
        return self.index >= self.pattern.num_segments

    @property
    def goal(self) -> Waypoint:
        """The current waypoint (the last one once done)."""
        return self.pattern.waypoints[min(self.index, self.pattern.num_segments - 1)]

    def distance(self, x) -> float:
        return float(np.linalg.norm(self.goal.position - np.asarray(x)[:3]))

    def update(self, t: float, state: np.ndarray, commands: np.ndarray) -> Segment | None:
        """Record the sample (commands held from ``t`` until the next call); returns the
        segment that this sample finished, if any."""
        if self.done:
            return None
        state = np.asarray(state, float)
        self._t.append(float(t))
        self._x.append(state[0:3].copy())
        self._q.append(state[3:7].copy())
        self._cmd.append(np.asarray(commands, float).copy())
        i = len(self._t) - 1
        hit = bool(reached(self.pattern, self.goal, state[0:3], state[3:7]))
        late = self._t[i] - self._t[self._i0] > self.pattern.timeout
        if not (hit or late):
            return None
        seg = segment_metrics(self.pattern, self.index, self._t, self._x, self._cmd, self._i0, i, hit)
        self.result.segments.append(seg)
        self.index += 1
        self._i0 = i
        return seg

    def effort_so_far(self) -> float:
        """Control effort [s] of the current segment up to the last sample."""
        return control_effort(self._t[self._i0:], self._cmd[self._i0:]) if self._t else 0.0


class PDController:
    """A stand-in for a trained policy: PD on the observation, thrust through the pseudo-inverse
    of the allocation matrix, commands through the inverse thrust curve. ``__call__(obs)`` maps
    (N, 17) (or (17,)) observations to (N, T) commands in [-1, 1], T the vehicle's thruster count."""

    def __init__(self, vehicle, kp=(30.0, 30.0, 30.0, 10.0, 10.0, 10.0), kd=(45.0, 45.0, 45.0, 5.0, 6.0, 6.0),
                 max_force: float = 40.0, max_torque: float = 8.0):
        self.vehicle = vehicle
        self.pinv = np.linalg.pinv(vehicle.allocation_matrix())
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.max_force, self.max_torque = max_force, max_torque

    def wrench(self, obs: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(obs).astype(float)
        qt, q, v, w, off = obs[:, 0:4], obs[:, 4:8], obs[:, 8:11], obs[:, 11:14], obs[:, 14:17]
        # attitude error in the body frame: q_err = q^-1 * q_t, rotation vector ~ 2 sign(w) vec(q_err)
        qe = quat_mul(quat_conj(q), qt)
        rot = 2.0 * np.sign(qe[:, 3:4] + 1e-12) * qe[:, :3]
        f = self.kp[:3] * off - self.kd[:3] * v
        m = self.kp[3:] * rot - self.kd[3:] * w
        f *= np.minimum(1.0, self.max_force / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-9))
        m *= np.minimum(1.0, self.max_torque / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-9))
        return np.concatenate([f, m], axis=1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        thrust = self.wrench(obs) @ self.pinv.T
        return thrust_to_command(self.vehicle, thrust).astype(np.float32)
