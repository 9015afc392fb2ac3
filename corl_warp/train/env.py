"""The pose-regulation task as an rsl-rl ``VecEnv``: N worlds of one :class:`~corl_warp.simulator.Simulator`.

Episode (paper "PPO and task"): 10 s at dt = 0.02 s (500 control steps). The goal pose is a
position (``goal_pos``, the origin by default) and an orientation of random yaw (roll = pitch = 0).
The vehicle spawns at rest at a position uniform in the ball of 5 m about the goal, with yaw
uniform in [-pi, pi] and roll and pitch uniform in +/-15 deg: the vehicle is passively stable in
roll and pitch (COB 1 cm above the COM), so large tilts are not realistic starts, and a small
range still teaches the policy to level itself.

Observation (17 float32, group "policy"): goal orientation quaternion (4), current orientation
quaternion (4) (both xyzw, world-from-body, sign chosen so that qw >= 0), body-frame linear
velocity [m/s] (3), body-frame angular velocity [rad/s] (3), goal position minus COM position in
the body frame [m] (3). Actions: one command per thruster of the vehicle (``num_actions`` = ``vehicle.num_thrusters``), clipped to [-1, 1] here (rsl-rl never
clips).

Termination: time-out at ``max_episode_length`` (``extras["time_outs"]``, also in ``dones``);
failure when the COM leaves the 10 m ball about the goal, or when the simulator's health kernel
flags the world (non-finite or out-of-range state; counted in ``extras["log"]["Episode/nan_resets"]``;
its reward is 0). Finished worlds are reset inside the same kernel (per-world randomness from
``wp.rand_init(seed, world)`` with a seed that changes every step), together with their
domain randomisation (:mod:`corl_warp.train.randomization`). All per-step work is Warp kernels,
and the step's seed is advanced on the device (:func:`step_seed` of a counter in device memory), so
that a step can be captured in a CUDA graph and replayed (:mod:`corl_warp.train.collect`). On CUDA the
kernels run on torch's current stream, in order with torch's work and inside its graph captures.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, replace

import numpy as np
import torch
import warp as wp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from ..errors import InputError
from ..simulator import STATE_WIDTH
from ..simulator import Simulator
from .config import PoseEnvConfig, default_num_envs
from .randomization import (MassProperties, buoyancy_arrays, payload_mass_properties, per_world_buoyancy,
                            private_model, sample_attitude, sample_ball)
from .rewards import Coeffs, orientation_error, quat_canonical, reward_func, reward_spec

__all__ = ["AUVPoseEnv", "OBS_NAMES", "FAIL_NONE", "FAIL_RANGE", "FAIL_UNHEALTHY"]

OBS_NAMES = ("qg_x", "qg_y", "qg_z", "qg_w", "q_x", "q_y", "q_z", "q_w", "u", "v", "w", "p", "q", "r",
             "dx_b", "dy_b", "dz_b")
NUM_OBS = len(OBS_NAMES)

FAIL_NONE = wp.constant(0)  # episode still running, or ended by time-out
FAIL_RANGE = wp.constant(1)  # left the fail radius
FAIL_UNHEALTHY = wp.constant(2)  # non-finite or out-of-range state (simulator health kernel)


# -- seeds ---------------------------------------------------------------------------------
_M64 = (1 << 64) - 1


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def step_seed(seed: int, stream: int, counter: int) -> int:
    """A 31-bit kernel seed for (seed, stream, counter); streams never share seeds in practice.
    The kernels compute the same number on the device (:func:`counter_seed`)."""
    return _splitmix64(seed_key(seed, stream) ^ (counter & _M64)) & 0x7FFFFFFF


def seed_key(seed: int, stream: int) -> int:
    """The 64-bit key of (seed, stream) that :func:`counter_seed` mixes with the step counter."""
    return _splitmix64(_splitmix64(seed & _M64) ^ (stream & _M64))


@wp.func
def splitmix64(x: wp.uint64) -> wp.uint64:
    x = x + wp.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> wp.uint64(30))) * wp.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> wp.uint64(27))) * wp.uint64(0x94D049BB133111EB)
    return x ^ (x >> wp.uint64(31))


@wp.func
def counter_seed(key: wp.uint64, counter: wp.array[wp.uint64]):
    """``step_seed(seed, stream, counter[0])`` for ``key = seed_key(seed, stream)``, on the device."""
    return int(splitmix64(key ^ counter[0]) & wp.uint64(0x7FFFFFFF))


@wp.kernel
def advance_counter_kernel(counter: wp.array[wp.uint64]):
    counter[0] = counter[0] + wp.uint64(1)


# -- kernels -------------------------------------------------------------------------------
@wp.func
def spawn_world(
    i: int,
    seed: int,
    # Task parameters:
    spawn_radius: float,
    spawn_yaw: float,
    spawn_tilt: float,
    goal_yaw: float,
    dr_vol: float,
    dr_cob: float,
    has_dr: int,
    # Nominal buoyancy per world:
    vol0: wp.array[float],
    cob0: wp.array[wp.vec3],
    # Out:
    state: wp.array2d[float],
    goal_pos: wp.array[wp.vec3],
    goal_quat: wp.array[wp.quat],
    volume: wp.array[float],
    cob: wp.array[wp.vec3],
):
    """New goal orientation, start pose at rest (row ``i`` of ``state``), and DR draws for world i."""
    s = wp.rand_init(seed, i)
    qg, s = sample_attitude(s, goal_yaw, 0.0)
    goal_quat[i] = qg
    d, s = sample_ball(s, spawn_radius)
    x = goal_pos[i] + d
    q, s = sample_attitude(s, spawn_yaw, spawn_tilt)
    for k in range(3):
        state[i, k] = x[k]
    for k in range(4):
        state[i, 3 + k] = q[k]
    for k in range(6):
        state[i, 7 + k] = 0.0
    if has_dr != 0:
        volume[i] = vol0[i] * (1.0 + wp.randf(s, -dr_vol, dr_vol))
        off, s = sample_ball(s, dr_cob)
        cob[i] = cob0[i] + off


@wp.kernel
def clip_actions_kernel(actions: wp.array2d[float], commands: wp.array2d[float]):
    i, j = wp.tid()
    commands[i, j] = wp.clamp(actions[i, j], -1.0, 1.0)


@wp.kernel
def reset_kernel(
    mask: wp.array[wp.int32],
    key: wp.uint64,
    counter: wp.array[wp.uint64],
    # Task parameters:
    spawn_radius: float,
    spawn_yaw: float,
    spawn_tilt: float,
    goal_yaw: float,
    dr_vol: float,
    dr_cob: float,
    has_dr: int,
    vol0: wp.array[float],
    cob0: wp.array[wp.vec3],
    # Out:
    state: wp.array2d[float],
    goal_pos: wp.array[wp.vec3],
    goal_quat: wp.array[wp.quat],
    volume: wp.array[float],
    cob: wp.array[wp.vec3],
    ep_len: wp.array[wp.int32],
    hold: wp.array[wp.int32],
    effort: wp.array[float],
):
    i = wp.tid()
    if mask[i] == 0:
        return
    spawn_world(i, counter_seed(key, counter), spawn_radius, spawn_yaw, spawn_tilt, goal_yaw, dr_vol, dr_cob, has_dr, vol0, cob0,
                state, goal_pos, goal_quat, volume, cob)
    ep_len[i] = 0
    hold[i] = 0
    effort[i] = 0.0


@wp.func
def finite_row(state: wp.array2d[float], i: int):
    ok = bool(True)
    for k in range(13):
        if not wp.isfinite(state[i, k]):
            ok = False
    return ok


_POST_STEP_KERNELS: dict = {}


def post_step_kernel(kind: str):
    """The per-step kernel (reward, termination, auto-reset) specialised for a reward kind."""
    if kind in _POST_STEP_KERNELS:
        return _POST_STEP_KERNELS[kind]
    reward = reward_func(kind)

    @wp.kernel(module="unique")
    def kernel(
        key: wp.uint64,
        counter: wp.array[wp.uint64],
        # Reward and task parameters:
        coeffs: Coeffs,
        dt: float,
        max_len: int,
        fail_radius: float,
        success_pos: float,
        success_ori: float,
        hold_steps: int,
        spawn_radius: float,
        spawn_yaw: float,
        spawn_tilt: float,
        goal_yaw: float,
        dr_vol: float,
        dr_cob: float,
        has_dr: int,
        vol0: wp.array[float],
        cob0: wp.array[wp.vec3],
        # Simulator in:
        commands: wp.array2d[float],
        bad_step: wp.array[int],
        # In/out: states (N, 13) as read, reset rows rewritten; episode bookkeeping
        state: wp.array2d[float],
        goal_pos: wp.array[wp.vec3],
        goal_quat: wp.array[wp.quat],
        volume: wp.array[float],
        cob: wp.array[wp.vec3],
        ep_len: wp.array[wp.int32],
        hold: wp.array[wp.int32],
        effort: wp.array[float],
        # Out: this step
        rew: wp.array[float],
        done: wp.array[wp.bool],
        time_out: wp.array[wp.bool],
        fail_code: wp.array[wp.int32],
        err_pos: wp.array[float],
        err_ori: wp.array[float],
        mask: wp.array[wp.int32],
        # Out: the episode that just ended (valid where done)
        term_pos: wp.array[float],
        term_ori: wp.array[float],
        term_effort: wp.array[float],
        term_success: wp.array[wp.bool],
    ):
        i = wp.tid()
        x = wp.vec3(state[i, 0], state[i, 1], state[i, 2])
        q = wp.normalize(wp.quat(state[i, 3], state[i, 4], state[i, 5], state[i, 6]))
        v = wp.vec3(state[i, 7], state[i, 8], state[i, 9])
        w = wp.vec3(state[i, 10], state[i, 11], state[i, 12])
        a2 = float(0.0)
        for j in range(commands.shape[1]):
            a2 += commands[i, j] * commands[i, j]
        p = x - goal_pos[i]
        qg = goal_quat[i]
        d = wp.length(p)
        e_ori = orientation_error(q, qg)
        r = wp.static(reward)(p, q, qg, v, w, a2, coeffs)
        bad = bad_step[i] >= 0 or not finite_row(state, i) or not wp.isfinite(r)
        code = int(FAIL_NONE)
        if bad:
            code = FAIL_UNHEALTHY
            r = 0.0
            d = float(1.0e9)
            e_ori = wp.pi
        elif d > fail_radius:
            code = FAIL_RANGE
        n = int(ep_len[i]) + 1
        eff = effort[i] + dt * a2
        h = int(0)
        if d <= success_pos and e_ori <= success_ori:
            h = int(hold[i]) + 1
        failed = code != FAIL_NONE
        to = n >= max_len and not failed
        rew[i] = r
        done[i] = failed or to
        time_out[i] = to
        fail_code[i] = code
        err_pos[i] = d
        err_ori[i] = e_ori
        if failed or to:
            term_pos[i] = d
            term_ori[i] = e_ori
            term_effort[i] = eff
            term_success[i] = to and h >= hold_steps  # the one success rule: held to the end
            spawn_world(i, counter_seed(key, counter), spawn_radius, spawn_yaw, spawn_tilt, goal_yaw, dr_vol, dr_cob,
                        has_dr, vol0, cob0, state, goal_pos, goal_quat, volume, cob)
            mask[i] = 1
            n = 0
            eff = 0.0
            h = 0
        else:
            mask[i] = 0
        ep_len[i] = wp.int32(n)
        effort[i] = eff
        hold[i] = wp.int32(h)

    _POST_STEP_KERNELS[kind] = kernel
    return kernel


@wp.kernel
def observation_kernel(
    state: wp.array2d[float],
    goal_pos: wp.array[wp.vec3],
    goal_quat: wp.array[wp.quat],
    # Out (N, 17):
    obs: wp.array2d[float],
):
    i = wp.tid()
    x = wp.vec3(state[i, 0], state[i, 1], state[i, 2])
    q = quat_canonical(wp.normalize(wp.quat(state[i, 3], state[i, 4], state[i, 5], state[i, 6])))
    qg = quat_canonical(goal_quat[i])
    dx = wp.quat_rotate_inv(q, goal_pos[i] - x)
    for k in range(4):
        obs[i, k] = qg[k]
        obs[i, 4 + k] = q[k]
    for k in range(6):
        obs[i, 8 + k] = state[i, 7 + k]
    for k in range(3):
        obs[i, 14 + k] = dx[k]


#: per-step figures of ``extras["log"]`` (reduced on the device: no host synchronisation in the rollout)
STEP_STATS = ("Metrics/step_reward", "Metrics/pos_err", "Episode/nan_resets", "Episode/out_of_range")
#: sums over the episodes that ended since the last :meth:`AUVPoseEnv.episode_stats` reset: counts,
#: then the figures whose means it reports
EPISODE_COUNTS = ("episodes", "timeouts", "successes", "failures", "nan_resets", "out_of_range")
EPISODE_SUMS = EPISODE_COUNTS + ("final_pos_err", "final_ori_err_deg", "control_effort")
# each slot's position, looked up by name, for the kernel below
_ST_REWARD, _ST_POS_ERR, _ST_NAN, _ST_RANGE = (
    wp.constant(STEP_STATS.index(k))
    for k in ("Metrics/step_reward", "Metrics/pos_err", "Episode/nan_resets", "Episode/out_of_range"))
_ES_EPISODES, _ES_TIMEOUTS, _ES_SUCCESSES, _ES_FAILURES, _ES_NAN, _ES_RANGE, _ES_POS, _ES_ORI, _ES_EFFORT = (
    wp.constant(EPISODE_SUMS.index(k))
    for k in ("episodes", "timeouts", "successes", "failures", "nan_resets", "out_of_range", "final_pos_err",
              "final_ori_err_deg", "control_effort"))


@wp.kernel
def step_stats_kernel(
    rew: wp.array[float],
    err_pos: wp.array[float],
    fail_code: wp.array[wp.int32],
    done: wp.array[wp.bool],
    time_out: wp.array[wp.bool],
    term_pos: wp.array[float],
    term_ori: wp.array[float],
    term_effort: wp.array[float],
    term_success: wp.array[wp.bool],
    pos_clip: float,
    inv_n: float,
    # Out: this step's STEP_STATS (zeroed before the launch), and the EPISODE_SUMS (accumulated)
    step: wp.array[float],
    sums: wp.array[wp.float64],
):
    i = wp.tid()
    one = wp.float64(1.0)
    wp.atomic_add(step, _ST_REWARD, rew[i] * inv_n)
    wp.atomic_add(step, _ST_POS_ERR, wp.min(err_pos[i], pos_clip) * inv_n)
    code = fail_code[i]
    if code == FAIL_UNHEALTHY:
        wp.atomic_add(step, _ST_NAN, 1.0)
        wp.atomic_add(sums, _ES_NAN, one)
    if code == FAIL_RANGE:
        wp.atomic_add(step, _ST_RANGE, 1.0)
        wp.atomic_add(sums, _ES_RANGE, one)
    if done[i]:
        wp.atomic_add(sums, _ES_EPISODES, one)
        if time_out[i]:
            wp.atomic_add(sums, _ES_TIMEOUTS, one)
        if term_success[i]:
            wp.atomic_add(sums, _ES_SUCCESSES, one)
        if code != FAIL_NONE:
            wp.atomic_add(sums, _ES_FAILURES, one)
        wp.atomic_add(sums, _ES_POS, wp.float64(wp.min(term_pos[i], pos_clip)))
        wp.atomic_add(sums, _ES_ORI, wp.float64(wp.degrees(term_ori[i])))
        wp.atomic_add(sums, _ES_EFFORT, wp.float64(term_effort[i]))


# -- the env -------------------------------------------------------------------------------
class AUVPoseEnv(VecEnv):
    """rsl-rl ``VecEnv`` for the pose task (see module docstring).

    Args:
        model: the :class:`~corl_warp.model.HydroModel` (copied; the caller's is not modified).
        cfg: :class:`~corl_warp.train.config.PoseEnvConfig` (``num_envs=None``: the device's default).
        device: Warp/torch device ("cpu", "cuda:0"); default Warp's preferred device.
    """

    #: its ``step`` can be recorded in a CUDA graph (device work only, seeds on the device)
    capturable = True

    def __init__(self, model, cfg: PoseEnvConfig | None = None, device=None):
        cfg = cfg or PoseEnvConfig()
        cfg.validate()
        wp.init()
        wdev = wp.get_device(device)
        self.device = str(wdev)  # "cpu" | "cuda:0": the same string for Warp and torch
        if cfg.num_envs is None:
            cfg = replace(cfg, num_envs=default_num_envs(self.device))
        self.config = cfg
        self.cfg = asdict(cfg)  # rsl-rl's Logger and W&B read this
        self.reward = reward_spec(cfg.reward, cfg.reward_overrides)
        n = self.num_envs = int(cfg.num_envs)
        self.num_actions = model.vehicle.num_thrusters
        self.num_obs = NUM_OBS
        self.max_episode_length = int(round(cfg.episode_length_s / cfg.dt))
        self.hold_steps = max(1, int(round(cfg.success_hold_s / cfg.dt)))

        self.model = private_model(model)
        self.dr = cfg.dr_volume_frac > 0 or cfg.dr_cob_radius > 0
        buoy = self.model.effect("buoyancy")
        if buoy is not None or self.dr or cfg.payload_volume > 0:
            per_world_buoyancy(self.model, n)  # one row per world; raises if DR needs a missing effect
        self.sim = Simulator(self.model, n, device=wdev, dt=cfg.dt, substeps=cfg.substeps, check_every=0)

        with wp.ScopedDevice(wdev):
            z = lambda *shape, dtype=float: wp.zeros(shape, dtype=dtype)  # noqa: E731
            self._state = z(n, STATE_WIDTH)
            self._goal_pos = z(n, dtype=wp.vec3)  # [m] world frame
            self._goal_quat = wp.array(np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1)), dtype=wp.quat)
            self._ep_len = z(n, dtype=wp.int32)
            self._hold = z(n, dtype=wp.int32)
            self._effort = z(n)
            self._rew = z(n)
            self._done = z(n, dtype=wp.bool)
            self._time_out = z(n, dtype=wp.bool)
            self._fail_code = z(n, dtype=wp.int32)
            self._err_pos = z(n)
            self._err_ori = z(n)
            self._mask = z(n, dtype=wp.int32)
            self._term_pos = z(n)
            self._term_ori = z(n)
            self._term_effort = z(n)
            self._term_success = z(n, dtype=wp.bool)
            self._obs = z(n, NUM_OBS)
            self._step_stats = z(len(STEP_STATS))
            self._ep_sums = z(len(EPISODE_SUMS), dtype=wp.float64)
            self._seed_counter = z(1, dtype=wp.uint64)  # steps seeded so far (advanced on the device)
            self._apply_mass_properties(buoy)

        t = wp.to_torch
        self._ep_len_t = t(self._ep_len)
        self._rew_t, self._done_t, self._time_out_t = t(self._rew), t(self._done), t(self._time_out)
        self._fail_code_t, self._err_pos_t, self._err_ori_t = t(self._fail_code), t(self._err_pos), t(self._err_ori)
        self._term_pos_t, self._term_ori_t = t(self._term_pos), t(self._term_ori)
        self._term_effort_t, self._term_success_t = t(self._term_effort), t(self._term_success)
        self._obs_t = t(self._obs)
        self._step_stats_t = t(self._step_stats)
        self._coeffs = self.reward.warp_coeffs()
        self._post_kernel = post_step_kernel(self.reward.kind)
        self._seed_key = seed_key(cfg.seed, cfg.seed_stream)
        self._streams: dict[int, wp.Stream] = {}  # torch's CUDA streams as Warp streams, by handle
        self.reset()

    # -- setup ---------------------------------------------------------------------------
    def _apply_mass_properties(self, buoy) -> None:
        cfg, n, m = self.config, self.num_envs, self.sim.newton_model
        # nominal buoyancy per world (the model's rows), then the payload; DR draws are about these
        if buoy is not None:
            vol = buoy.values["volume"].reshape(-1).astype(np.float64)
            cob = buoy.values["cob"].reshape(-1, 3).astype(np.float64)
        else:
            vol, cob = np.zeros(n), np.zeros((n, 3))
        base = MassProperties(float(m.body_mass.numpy()[0]), m.body_com.numpy()[0].astype(np.float64),
                              m.body_inertia.numpy()[0].astype(np.float64), vol, cob)
        props = base
        if cfg.payload_mass > 0 or cfg.payload_volume > 0:
            props = payload_mass_properties(base, cfg.payload_mass, (cfg.payload_x, cfg.payload_y, cfg.payload_z),
                                            cfg.payload_volume)
            self.sim.set_mass_properties(mass=props.mass, com=props.com, inertia=props.inertia)
        self.mass_properties = props
        self._vol0 = wp.array(np.broadcast_to(props.volume, (n,)).astype(np.float32), dtype=float)
        self._cob0 = wp.array(np.broadcast_to(props.cob_from_com, (n, 3)).astype(np.float32), dtype=wp.vec3)
        if buoy is not None:
            self._volume, self._cob = buoyancy_arrays(buoy)
            self._volume.assign(self._vol0)  # nominal (incl. payload) until the first draw
            self._cob.assign(self._cob0)
        else:
            self._volume, self._cob = wp.zeros(1, dtype=float), wp.zeros(1, dtype=wp.vec3)
        self._has_dr = int(buoy is not None)  # spawns write nominal + draws (draws are 0 with DR off)

    def _task_args(self) -> list:
        c = self.config
        return [c.spawn_radius, c.spawn_yaw_range, c.spawn_tilt_range, c.goal_yaw_range,
                c.dr_volume_frac, c.dr_cob_radius, self._has_dr, self._vol0, self._cob0]

    def _ordered(self):
        """Warp's launches on torch's current CUDA stream (ordered with torch's work, and recorded when torch
        captures a graph on it); nothing to do on the CPU."""
        if not self.device.startswith("cuda"):
            return contextlib.nullcontext()
        ts = torch.cuda.current_stream(self.device)
        if ts.cuda_stream == 0:  # torch's legacy default stream: ordered with Warp's blocking default stream
            return contextlib.nullcontext()
        ws = self._streams.get(ts.cuda_stream)
        if ws is None:
            ws = self._streams[ts.cuda_stream] = wp.stream_from_torch(ts)
        # entering waits for Warp's previous stream, except inside a capture (which cannot wait on outside work)
        return wp.ScopedStream(ws, sync_enter=not torch.cuda.is_current_stream_capturing())

    def _seed_args(self) -> list:
        """Advance the device's step counter; the kernel arguments that seed this step from it."""
        wp.launch(advance_counter_kernel, dim=1, device=self.device, inputs=[self._seed_counter])
        return [self._seed_key, self._seed_counter]

    # -- rsl-rl VecEnv -------------------------------------------------------------------
    @property
    def episode_length_buf(self) -> torch.Tensor:
        """(N,) int32 steps into the current episode; a view of the Warp buffer."""
        return self._ep_len_t

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl reassigns it (learn(init_at_random_ep_len=True)): copy into the Warp buffer
        self._ep_len_t.copy_(torch.as_tensor(value, device=self.device).to(self._ep_len_t.dtype))

    def get_observations(self) -> TensorDict:
        """The current observations as fresh tensors (no side effects)."""
        return TensorDict({"policy": self._obs_t.clone()}, batch_size=[self.num_envs], device=self.device)

    def reset(self, worlds=None) -> TensorDict:
        """Start new episodes in ``worlds`` (indices or an (N,) bool mask; all when None)."""
        mask = np.zeros(self.num_envs, np.int32)
        if worlds is None:
            mask[:] = 1
        else:
            w = torch.as_tensor(worlds).cpu().numpy() if not isinstance(worlds, np.ndarray) else worlds
            if w.dtype == bool:
                mask[w.reshape(-1)] = 1
            else:
                mask[w.astype(np.int64).reshape(-1)] = 1
        with self._ordered():
            self._mask.assign(mask)
            self.sim.read_states(self._state)
            wp.launch(reset_kernel, dim=self.num_envs, device=self.device,
                      inputs=[self._mask, *self._seed_args(), *self._task_args()],
                      outputs=[self._state, self._goal_pos, self._goal_quat, self._volume, self._cob, self._ep_len,
                               self._hold, self._effort])
            self.sim.write_states(self._state, self._mask)
            self._observe()
        return self.get_observations()

    def _observe(self) -> None:
        wp.launch(observation_kernel, dim=self.num_envs, device=self.device,
                  inputs=[self._state, self._goal_pos, self._goal_quat], outputs=[self._obs])

    def step(self, actions: torch.Tensor):
        n, t = self.num_envs, self.num_actions
        a = actions.to(device=self.device, dtype=torch.float32).contiguous()
        if tuple(a.shape) != (n, t):
            raise InputError(f"actions must have shape ({n}, {t}), got {tuple(a.shape)}")
        sim, c = self.sim, self.config
        with self._ordered():
            wp.launch(clip_actions_kernel, dim=(n, t), device=self.device, inputs=[wp.from_torch(a)],
                      outputs=[sim.control.commands])
            sim.step()
            sim.read_states(self._state)
            wp.launch(self._post_kernel, dim=n, device=self.device,
                      inputs=[*self._seed_args(), self._coeffs, c.dt, self.max_episode_length, c.fail_radius, c.success_pos,
                              math.radians(c.success_ori_deg), self.hold_steps, *self._task_args(), sim.control.commands,
                              sim.bad_step],
                      outputs=[self._state, self._goal_pos, self._goal_quat, self._volume, self._cob, self._ep_len,
                               self._hold, self._effort, self._rew, self._done, self._time_out, self._fail_code,
                               self._err_pos, self._err_ori, self._mask, self._term_pos, self._term_ori,
                               self._term_effort, self._term_success])
            sim.write_states(self._state, self._mask)
            self._observe()
            self._step_stats.zero_()
            wp.launch(step_stats_kernel, dim=n, device=self.device,
                      inputs=[self._rew, self._err_pos, self._fail_code, self._done, self._time_out, self._term_pos,
                              self._term_ori, self._term_effort, self._term_success,
                              2.0 * c.fail_radius, 1.0 / n], outputs=[self._step_stats, self._ep_sums])
        stats = self._step_stats_t.clone()  # fresh: rsl-rl keeps every step's log until the iteration ends
        extras = {"time_outs": self._time_out_t.clone(), "log": {k: stats[j] for j, k in enumerate(STEP_STATS)}}
        rew = self._rew_t.clone() if c.reward_scale == 1.0 else self._rew_t * c.reward_scale
        return self.get_observations(), rew, self._done_t.clone(), extras

    # -- logging -------------------------------------------------------------------------
    def episode_stats(self, reset: bool = True) -> dict[str, float]:
        """The episodes that ended since the last reset of these sums (the trainer reads them once per
        iteration; one host synchronisation): counts of ``episodes``, ``timeouts``, ``successes``,
        ``failures``, ``nan_resets`` (worlds reset for NaN or explosion) and ``out_of_range``, and the
        means over those episodes of ``success``, ``fail_frac``, ``final_pos_err`` [m] (clipped at twice
        the fail radius), ``final_ori_err_deg`` and ``control_effort`` [s] (NaN when none ended)."""
        with self._ordered():
            v = dict(zip(EPISODE_SUMS, self._ep_sums.numpy().tolist()))
            if reset:
                self._ep_sums.zero_()
        out = {k: int(round(v[k])) for k in EPISODE_COUNTS}
        n = out["episodes"]
        mean = (lambda x: x / n) if n else (lambda x: math.nan)
        out.update(success=mean(v["successes"]), fail_frac=mean(v["failures"]), final_pos_err=mean(v["final_pos_err"]),
                   final_ori_err_deg=mean(v["final_ori_err_deg"]), control_effort=mean(v["control_effort"]))
        return out

    # -- views for evaluation and tests ----------------------------------------------------
    def episode_results(self) -> dict[str, torch.Tensor]:
        """Per-world figures of the episode that ended at the last step (valid where ``dones``):
        final position error [m], orientation error [rad], control effort [s], success, failure code."""
        return {"done": self._done_t.clone(), "time_out": self._time_out_t.clone(),
                "pos_err": self._term_pos_t.clone(), "ori_err": self._term_ori_t.clone(),
                "effort": self._term_effort_t.clone(),
                "success": self._term_success_t.clone(),
                "fail_code": self._fail_code_t.clone()}

    def goal_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Goal positions (N, 3) [m] and orientations (N, 4) xyzw."""
        return self._goal_pos.numpy().copy(), self._goal_quat.numpy().copy()

    def buoyancy_values(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-world volume (N,) [m^3] and COB relative to the COM (N, 3) [m] now in use."""
        return self._volume.numpy().copy(), self._cob.numpy().copy()

    def states(self) -> np.ndarray:
        """(N, 13) vehicle states now (see :mod:`corl_warp.simulator.state_io`)."""
        return self.sim.states()
