"""Rewards of the pose task as configurable terms: Warp functions for the env, numpy references for tests.

Every reward is a ``@wp.func`` with one signature::

    reward(p, q, q_goal, v, w, a2, c) -> float

- ``p``: position error x - x_goal [m], world frame (COM)
- ``q``, ``q_goal``: orientation and goal orientation, world-from-body quaternions (xyzw)
- ``v``, ``w``: body-frame linear [m/s] and angular [rad/s] velocity
- ``a2``: sum over the vehicle's thrusters of the squared (clipped) command [-]
- ``c``: the coefficient vector (:data:`Coeffs`, 12 floats) of the reward's :class:`RewardSpec`

Tank study (paper "Rewards"): r = sum_m lambda_m exp(-||m||^2), m in {p, q, v, a}, with

- ||p||: position error [m], divided by ``p_scale`` (default 1 m: the paper's term exactly; a
  larger scale widens the Gaussian, an optional shaping for spawns several metres away);
- ||q||: orientation error, the angle of the relative rotation q_goal^-1 q, in [0, pi] [rad];
- ||v||: the body-frame LINEAR velocity [m/s] (angular velocity is not in this term; the
  survey reward has a separate r_w for it);
- ||a||^2 = a2, the clipped commands (one per thruster);
- plus two optional position Gaussians of the same form, shaping on top of the paper's reward
  (lambda_pw = lambda_pf = 0 in the paper's sets): lambda_pw exp(-||p / pw_scale||^2), a wide one
  (e.g. 3 m) that keeps a gradient towards the goal from spawns several metres away, where the
  paper's exp(-||p||^2) is ~0; and lambda_pf exp(-||p / pf_scale||^2), a fine one (e.g. 0.2 m)
  that pays for holding the last decimetres against a steady force (the paper's term changes by
  only ~1% between 0.1 and 0.2 m, less than the action term's cost of a thrust of ~1 N).

Field / visual survey: r = lambda_p r_p + lambda_stable r_stable + lambda_v r_v + lambda_w r_w + lambda_a r_a
(+ lambda_pw r_dist(pw_scale), an optional wide position term, 0 in the paper's set) with
r_p = r_psi (r_dist(b1) + lambda_q) + r_dist(b2) + r_dist(b3) exactly as the paper writes it.
lambda_q enters through r_p only (the paper's q term is the heading gate inside r_p); adding a
separate lambda_q r_psi would count the heading twice. Here

- r_dist(b) = exp(-(||p|| / b)^2);
- r_psi = exp(-(e_psi / a)^2) when ||p|| > gate (1.0 m), else 1; e_psi is the yaw of the body x axis
  minus the horizontal bearing to the goal, wrapped to [-pi, pi] (0 when the goal is straight
  above or below);
- r_stable = exp(-(phi^2 + theta^2) / 0.5^2) + exp(-((1 - z_b . z_w) / 0.35)^2), phi, theta the
  roll and pitch (Z-Y-X Euler angles);
- r_v = sum v_i^2, r_w = sum w_i^2, r_a = a2;
- lambda_pw r_dist(pw_scale): shaping on top of the paper's reward, as for the tank sets. Beyond
  about 3 m the paper's position terms are ~0 (r_dist(2 m) = 0.05 at 3.5 m) and the heading gate
  pays for pointing at the goal whether or not the vehicle closes in; a wide term (e.g. 4 m) keeps
  a gradient towards the goal from spawns several metres away.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..errors import InputError
from ..rotations import quat_mul

__all__ = ["Coeffs", "RewardSpec", "REWARDS", "reward_spec", "reward_func", "reward_numpy", "reward_warp",
           "parse_overrides", "orientation_error", "orientation_error_numpy", "quat_canonical", "roll_pitch_yaw_numpy"]

NUM_COEFFS = 14
Coeffs = wp.types.vector(length=NUM_COEFFS, dtype=wp.float32)

# name -> (kind, ordered coefficient names); the order is the layout of the Coeffs vector
_LAYOUT = {
    "gaussian": ("lambda_p", "lambda_q", "lambda_v", "lambda_a", "p_scale", "lambda_pw", "pw_scale",
                 "lambda_pf", "pf_scale"),
    "survey": ("lambda_p", "lambda_q", "lambda_stable", "lambda_v", "lambda_w", "lambda_a",
               "b1", "b2", "b3", "a_psi", "gate", "stable_angle", "lambda_pw", "pw_scale"),
}

_SURVEY = {"lambda_p": 5.0, "lambda_q": 2.0, "lambda_stable": 1.0, "lambda_v": -0.10, "lambda_w": -0.10,
           "lambda_a": -0.08, "b1": 2.0, "b2": 0.35, "b3": 0.12,
           "a_psi": 0.75,  # [rad] heading-gate width
           "gate": 1.0,  # [m] heading gate applies beyond this distance
           "stable_angle": 0.5,  # [rad] roll/pitch width of r_stable
           "lambda_pw": 0.0, "pw_scale": 4.0}  # optional wide position term (not the paper's: 0 here)

# The paper's tank sets have no extra (wide, fine) position Gaussians: lambda_pw = lambda_pf = 0.
_NO_WIDE = {"lambda_pw": 0.0, "pw_scale": 3.0, "lambda_pf": 0.0, "pf_scale": 0.2}

# The paper's coefficient sets.
REWARDS: dict[str, tuple[str, dict[str, float]]] = {
    "conservative": ("gaussian", {"lambda_p": 0.20, "lambda_q": 0.50, "lambda_v": 0.05, "lambda_a": 0.20,
                                  "p_scale": 1.0, **_NO_WIDE}),
    "balanced": ("gaussian", {"lambda_p": 0.40, "lambda_q": 0.90, "lambda_v": 0.00, "lambda_a": 0.20, "p_scale": 1.0,
                              **_NO_WIDE}),
    "aggressive": ("gaussian", {"lambda_p": 0.20, "lambda_q": 1.00, "lambda_v": 0.00, "lambda_a": 0.08,
                                "p_scale": 1.0, **_NO_WIDE}),
    "survey": ("survey", _SURVEY),
}


@dataclass(frozen=True)
class RewardSpec:
    """A reward: its ``kind`` ("gaussian" or "survey") and named coefficients (see module docstring)."""

    name: str
    kind: str
    coeffs: dict[str, float] = field(default_factory=dict)

    def vector(self) -> tuple[float, ...]:
        """The coefficients in kernel layout (12 floats, zero-padded)."""
        vals = [float(self.coeffs[k]) for k in _LAYOUT[self.kind]]
        return tuple(vals + [0.0] * (NUM_COEFFS - len(vals)))

    def warp_coeffs(self):
        return Coeffs(*self.vector())


def parse_overrides(text: str) -> dict[str, float]:
    """``"p_scale=3, lambda_p=0.5"`` -> {"p_scale": 3.0, "lambda_p": 0.5}."""
    out = {}
    for item in filter(None, (t.strip() for t in (text or "").split(","))):
        key, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[key.strip()] = float(value)
        except ValueError:
            raise InputError(f"reward coefficient override '{item}' must be KEY=NUMBER") from None
    return out


def reward_spec(name: str, overrides: str | dict | None = None, **kw: float) -> RewardSpec:
    """The named reward ("conservative", "balanced", "aggressive", "survey") with optional coefficient
    overrides (a dict, a "key=value,..." string, or keywords)."""
    overrides = dict(parse_overrides(overrides) if isinstance(overrides, str) else (overrides or {}), **kw)
    if name not in REWARDS:
        raise InputError(f"unknown reward '{name}' (allowed: {', '.join(REWARDS)})")
    kind, coeffs = REWARDS[name]
    coeffs = dict(coeffs)
    for k, v in overrides.items():
        if k not in coeffs:
            raise InputError(f"reward '{name}' has no coefficient '{k}' (allowed: {', '.join(coeffs)})")
        coeffs[k] = float(v)
    for k in ("p_scale", "pw_scale", "pf_scale", "b1", "b2", "b3", "a_psi", "stable_angle"):
        if k in coeffs and coeffs[k] <= 0:
            raise InputError(f"reward coefficient '{k}' must be > 0, got {coeffs[k]}")
    return RewardSpec(name, kind, coeffs)


# -- Warp functions ------------------------------------------------------------------------
@wp.func
def quat_canonical(q: wp.quat):
    """The same rotation with qw >= 0."""
    if q[3] < 0.0:
        return wp.quat(-q[0], -q[1], -q[2], -q[3])
    return q


@wp.func
def orientation_error(q: wp.quat, q_goal: wp.quat):
    """Angle [rad] in [0, pi] of the relative rotation q_goal^-1 q."""
    r = wp.mul(wp.quat_inverse(q_goal), q)
    s = wp.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    return 2.0 * wp.atan2(s, wp.abs(r[3]))


@wp.func
def gaussian_reward(p: wp.vec3, q: wp.quat, q_goal: wp.quat, v: wp.vec3, w: wp.vec3, a2: float, c: Coeffs):
    e_q = orientation_error(q, q_goal)
    ps = p / c[4]
    pw = p / c[6]
    pf = p / c[8]
    return (c[0] * wp.exp(-wp.dot(ps, ps)) + c[1] * wp.exp(-e_q * e_q) + c[2] * wp.exp(-wp.dot(v, v))
            + c[3] * wp.exp(-a2) + c[5] * wp.exp(-wp.dot(pw, pw)) + c[7] * wp.exp(-wp.dot(pf, pf)))


@wp.func
def wrap_angle(x: float):
    return wp.atan2(wp.sin(x), wp.cos(x))


@wp.func
def survey_reward(p: wp.vec3, q: wp.quat, q_goal: wp.quat, v: wp.vec3, w: wp.vec3, a2: float, c: Coeffs):
    qx = q[0]
    qy = q[1]
    qz = q[2]
    qw = q[3]
    d = wp.length(p)
    # heading gate: body-x yaw against the horizontal bearing to the goal (-p)
    r_psi = float(1.0)
    if d > c[10]:
        yaw = wp.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        h = wp.sqrt(p[0] * p[0] + p[1] * p[1])
        e_psi = float(0.0)
        if h > 1.0e-6:
            e_psi = wrap_angle(wp.atan2(-p[1], -p[0]) - yaw)
        r_psi = wp.exp(-(e_psi / c[9]) * (e_psi / c[9]))
    r_p = (r_psi * (wp.exp(-(d / c[6]) * (d / c[6])) + c[1]) + wp.exp(-(d / c[7]) * (d / c[7]))
           + wp.exp(-(d / c[8]) * (d / c[8])))
    roll = wp.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = wp.asin(wp.clamp(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    zz = 1.0 - 2.0 * (qx * qx + qy * qy)  # z_b . z_w
    tilt = (1.0 - zz) / 0.35
    r_stable = wp.exp(-(roll * roll + pitch * pitch) / (c[11] * c[11])) + wp.exp(-tilt * tilt)
    return (c[0] * r_p + c[2] * r_stable + c[3] * wp.dot(v, v) + c[4] * wp.dot(w, w) + c[5] * a2
            + c[12] * wp.exp(-(d / c[13]) * (d / c[13])))


_FUNCS = {"gaussian": gaussian_reward, "survey": survey_reward}


def reward_func(kind: str):
    """The Warp function of a reward kind (for ``wp.static`` in a kernel factory)."""
    return _FUNCS[kind]


@wp.kernel(module="unique")
def _eval_gaussian(p: wp.array[wp.vec3], q: wp.array[wp.quat], qg: wp.array[wp.quat], v: wp.array[wp.vec3],
                   w: wp.array[wp.vec3], a2: wp.array[float], c: Coeffs, out: wp.array[float]):
    i = wp.tid()
    out[i] = gaussian_reward(p[i], q[i], qg[i], v[i], w[i], a2[i], c)


@wp.kernel(module="unique")
def _eval_survey(p: wp.array[wp.vec3], q: wp.array[wp.quat], qg: wp.array[wp.quat], v: wp.array[wp.vec3],
                 w: wp.array[wp.vec3], a2: wp.array[float], c: Coeffs, out: wp.array[float]):
    i = wp.tid()
    out[i] = survey_reward(p[i], q[i], qg[i], v[i], w[i], a2[i], c)


def reward_warp(spec: RewardSpec | str, p, q, q_goal, v, w, a, device="cpu") -> np.ndarray:
    """Evaluate the Warp reward on host arrays (p, v, w (N, 3); q, q_goal (N, 4) xyzw; a (N, 6)) - for tests."""
    spec = reward_spec(spec) if isinstance(spec, str) else spec
    n = len(p)
    f32 = lambda x: np.ascontiguousarray(x, dtype=np.float32)  # noqa: E731
    a2 = (f32(a) ** 2).sum(axis=1)
    out = wp.zeros(n, dtype=float, device=device)
    kernel = _eval_gaussian if spec.kind == "gaussian" else _eval_survey
    wp.launch(kernel, dim=n, device=device,
              inputs=[wp.array(f32(p), dtype=wp.vec3, device=device), wp.array(f32(q), dtype=wp.quat, device=device),
                      wp.array(f32(q_goal), dtype=wp.quat, device=device),
                      wp.array(f32(v), dtype=wp.vec3, device=device), wp.array(f32(w), dtype=wp.vec3, device=device),
                      wp.array(a2, dtype=float, device=device), spec.warp_coeffs()],
              outputs=[out])
    return out.numpy()


# -- numpy references ----------------------------------------------------------------------
def orientation_error_numpy(q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
    """Angle [rad] of q_goal^-1 q, for (N, 4) xyzw unit quaternions."""
    q = np.asarray(q, dtype=np.float64)
    qg = np.asarray(q_goal, dtype=np.float64) * np.array([-1.0, -1.0, -1.0, 1.0])
    r = quat_mul(qg, q)
    return 2.0 * np.arctan2(np.linalg.norm(r[..., :3], axis=-1), np.abs(r[..., 3]))


def roll_pitch_yaw_numpy(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z-Y-X Euler angles (roll, pitch, yaw) [rad] of (N, 4) xyzw quaternions."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def reward_numpy(spec: RewardSpec | str, p, q, q_goal, v, w, a) -> np.ndarray:
    """Reference implementation of :func:`reward_func` in float64 (same arguments as :func:`reward_warp`)."""
    spec = reward_spec(spec) if isinstance(spec, str) else spec
    c = spec.coeffs
    p, v, w, a = (np.asarray(x, dtype=np.float64) for x in (p, v, w, a))
    a2 = (a ** 2).sum(axis=-1)
    if spec.kind == "gaussian":
        e_q = orientation_error_numpy(q, q_goal)
        return (c["lambda_p"] * np.exp(-((p / c["p_scale"]) ** 2).sum(-1)) + c["lambda_q"] * np.exp(-e_q ** 2)
                + c["lambda_v"] * np.exp(-(v ** 2).sum(-1)) + c["lambda_a"] * np.exp(-a2)
                + c["lambda_pw"] * np.exp(-((p / c["pw_scale"]) ** 2).sum(-1))
                + c["lambda_pf"] * np.exp(-((p / c["pf_scale"]) ** 2).sum(-1)))
    d = np.linalg.norm(p, axis=-1)
    roll, pitch, yaw = roll_pitch_yaw_numpy(q)
    bearing = np.arctan2(-p[..., 1], -p[..., 0])
    e_psi = np.where(np.hypot(p[..., 0], p[..., 1]) > 1e-6, np.angle(np.exp(1j * (bearing - yaw))), 0.0)
    r_psi = np.where(d > c["gate"], np.exp(-(e_psi / c["a_psi"]) ** 2), 1.0)
    r_dist = lambda b: np.exp(-(d / b) ** 2)  # noqa: E731
    r_p = r_psi * (r_dist(c["b1"]) + c["lambda_q"]) + r_dist(c["b2"]) + r_dist(c["b3"])
    x, y = np.asarray(q, dtype=np.float64)[..., 0], np.asarray(q, dtype=np.float64)[..., 1]
    zz = 1 - 2 * (x * x + y * y)
    r_stable = np.exp(-(roll ** 2 + pitch ** 2) / c["stable_angle"] ** 2) + np.exp(-((1 - zz) / 0.35) ** 2)
    return (c["lambda_p"] * r_p + c["lambda_stable"] * r_stable + c["lambda_v"] * (v ** 2).sum(-1)
            + c["lambda_w"] * (w ** 2).sum(-1) + c["lambda_a"] * a2 + c["lambda_pw"] * r_dist(c["pw_scale"]))


def _check_layout() -> None:  # pragma: no cover - import-time sanity
    for name, (kind, coeffs) in REWARDS.items():
        assert set(coeffs) == set(_LAYOUT[kind]), name
        assert len(_LAYOUT[kind]) <= NUM_COEFFS


_check_layout()
