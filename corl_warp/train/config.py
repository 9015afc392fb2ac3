"""The training configuration, stated once: stdlib dataclasses, nested by what they configure.

:class:`TrainConfig` holds the run (model, iterations, output folder, device) and one section per
part: ``env`` (:class:`PoseEnvConfig`, the task), ``ppo`` (:class:`PPOConfig`, the algorithm),
``policy`` (:class:`PolicyConfig`, the actor and critic networks and the action noise) and
``view`` (:class:`ViewConfig`, the live view). rsl-rl's dict is made from it only at that
boundary, by :func:`ppo_train_cfg`. The command line (``corl-warp train``), the examples and the
benchmarks read their defaults from these classes; :func:`apply_overrides` sets any field from
``"path=value"`` strings (``"ppo.desired_kl=0.02"``, or ``"desired_kl=0.02"`` where the name is
unique).

The PPO defaults are the paper's (5 learning epochs, 4 mini-batches, adaptive-KL schedule, initial
learning rate 5e-4, gamma 0.99); what the paper leaves open (rollout length 24, clip 0.2, lambda
0.95, value-loss coefficient 1, no entropy bonus, gradient-norm clip 1, 64-64 ELU networks, initial
action std 1, no observation normalisation) follows the public 6-DOF AUV task of
warplab/isaac-auv-env (``agents/rsl_rl_ppo_cfg.py``).

This module imports neither Warp nor torch.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import InputError

__all__ = ["PoseEnvConfig", "PPOConfig", "PolicyConfig", "ViewConfig", "TrainConfig", "ppo_train_cfg",
           "apply_overrides", "override_items", "config_fields", "get_field", "set_field", "default_num_envs",
           "DRAG_MODELS", "CUDA_DEFAULT_ENVS", "CPU_DEFAULT_ENVS", "MAIN_JOB_SHAPING", "main_job_config"]

DRAG_MODELS = ("box", "linear", "sdm")
CUDA_DEFAULT_ENVS = 10_000  # parallel worlds when num_envs is not given, on CUDA
CPU_DEFAULT_ENVS = 1024  # ... and on the CPU


def default_num_envs(device) -> int:
    """The number of worlds used when ``PoseEnvConfig.num_envs`` is None, for ``device``."""
    return CUDA_DEFAULT_ENVS if str(device).startswith("cuda") else CPU_DEFAULT_ENVS


@dataclass
class PoseEnvConfig:
    """The pose task of :class:`~corl_warp.train.env.AUVPoseEnv` (``env.cfg`` is its dict)."""

    num_envs: int | None = None  # parallel worlds; None: 10,000 on CUDA, 1024 on the CPU
    dt: float = 0.02  # [s] control step
    substeps: int = 2  # physics substeps per control step
    episode_length_s: float = 10.0  # [s]
    reward: str = "balanced"  # conservative | balanced | aggressive | survey
    reward_overrides: str = ""  # coefficient overrides "key=value,...", e.g. "p_scale=3.0" (default: the paper's)
    reward_scale: float = 1.0  # the reward handed to PPO is this times the reward (the logs show it unscaled)
    spawn_radius: float = 5.0  # [m] start position uniform in this ball about the goal
    spawn_yaw_range: float = math.pi  # [rad] start yaw uniform in +/- this
    spawn_tilt_range: float = math.radians(15.0)  # [rad] start roll and pitch uniform in +/- this
    goal_yaw_range: float = math.pi  # [rad] goal yaw uniform in +/- this (goal roll = pitch = 0)
    fail_radius: float = 10.0  # [m] failure when the COM is farther than this from the goal
    success_pos: float = 0.20  # [m] success tolerance on ||p||
    success_ori_deg: float = 25.0  # [deg] success tolerance on the orientation error
    success_hold_s: float = 1.0  # [s] tolerances must hold over the last this-long of the episode
    dr_volume_frac: float = 0.01  # [-] volume uniform in V0 (1 +/- this) per reset; 0 = off (0.02: payload range)
    dr_cob_radius: float = 0.01  # [m] COB offset += uniform in a ball of this radius per reset; 0 = off
    payload_mass: float = 0.0  # [kg] point payload (0 = none)
    payload_x: float = -0.35  # [m] payload position, body frame, from the nominal COM (stern)
    payload_y: float = 0.0  # [m]
    payload_z: float = 0.0  # [m]
    payload_volume: float = 0.0  # [m^3] the payload's own displaced volume
    seed: int = 0  # seed of the spawn / goal / DR streams (training also seeds torch with it)
    seed_stream: int = 0  # 0 training, 1 evaluation: disjoint random streams for one seed

    def validate(self) -> None:
        from .rewards import reward_spec

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"env.{f.name} must be a finite number, got {v}")
        if self.num_envs is not None and self.num_envs < 1:
            raise InputError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.dt <= 0 or self.episode_length_s < self.dt:
            raise InputError(f"need dt > 0 and episode_length_s >= dt (got {self.dt}, {self.episode_length_s})")
        if not self.reward_scale > 0:
            raise InputError(f"reward_scale must be > 0, got {self.reward_scale}")
        for name in ("spawn_radius", "fail_radius", "dr_volume_frac", "dr_cob_radius", "payload_mass",
                     "payload_volume", "success_hold_s"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.dr_volume_frac >= 1.0:
            raise InputError(f"dr_volume_frac must be < 1, got {self.dr_volume_frac}")
        reward_spec(self.reward, self.reward_overrides)


@dataclass
class PPOConfig:
    """rsl-rl's PPO (the paper's settings; see the module docstring)."""

    num_steps_per_env: int = 24  # rollout length per iteration; batch = num_envs * this
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    learning_rate: float = 5.0e-4  # initial; the adaptive schedule moves it within [1e-5, 1e-2]
    schedule: str = "adaptive"  # adaptive (KL-driven learning rate) | fixed
    desired_kl: float = 0.01  # KL target of the adaptive schedule
    gamma: float = 0.99  # discount per control step
    lam: float = 0.95  # GAE lambda
    clip_param: float = 0.2  # policy-ratio clip (and value clip)
    entropy_coef: float = 0.0
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    max_grad_norm: float = 1.0
    fused_adam: bool | None = None  # torch's fused Adam (one kernel per step); None: on CUDA only
    cuda_graph: bool | None = None  # rollout and update as CUDA graphs; None: on one CUDA device (eager if a capture fails)
    # CPU: the critic's share of each mini-batch step on a second thread (the same numbers); None: where a core is free
    parallel_critic: bool | None = None


@dataclass
class PolicyConfig:
    """The actor and critic MLPs and the actor's action noise."""

    hidden_dims: tuple[int, ...] = (64, 64)  # widths of the hidden layers of actor and critic
    activation: str = "elu"
    obs_normalization: bool = False  # empirical observation normalisation in actor and critic
    init_std: float = 1.0  # initial action std (commands are clipped to [-1, 1] by the env)
    # action-noise cap: from iteration fraction std_anneal_start on, the (learned) std is capped by a
    # bound falling linearly from its value then to final_std at iteration fraction std_anneal_end
    # (None: no cap). The policy is run deterministically (its mean) after training; the commands'
    # dead band and quadratic thrust curve make a noisy policy behave differently from its mean, and
    # a small final noise lets PPO tune the mean itself.
    final_std: float | None = None
    std_anneal_start: float = 0.5  # [-] fraction of the iterations
    std_anneal_end: float = 1.0  # [-] the cap reaches final_std at this fraction, then stays


@dataclass
class ViewConfig:
    """The live view of training (``corl-warp train --view``): a few worlds streamed to a viser viewer."""

    enabled: bool = False
    port: int = 8080  # 0: any free port (the URL is printed)
    worlds: int = 4  # how many worlds to show (the first ones)
    every: int = 5  # [env steps] between frames


@dataclass
class TrainConfig:
    """One training run (see the module docstring); :func:`ppo_train_cfg` makes rsl-rl's dict of it."""

    drag: str = "box"  # box | linear | sdm (ignored when model is given)
    model: str | None = None  # model file (TOML); overrides drag
    iterations: int = 300  # PPO iterations (each num_envs * ppo.num_steps_per_env samples)
    out: str = "runs/train"  # output folder
    resume: str | None = None  # checkpoint (model_<it>.pt) to resume from
    device: str | None = None  # "cpu", "cuda", "cuda:0"; None: CUDA when available
    save_interval: int = 50  # [iterations] between checkpoints
    check_for_nan: bool = True  # rsl-rl checks observations, rewards and dones every step
    export: bool = True  # TorchScript + ONNX at the end
    verbose: bool = False  # print rsl-rl's full block per iteration too
    env: PoseEnvConfig = field(default_factory=PoseEnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    view: ViewConfig = field(default_factory=ViewConfig)

    def validate(self) -> None:
        """Refuse a configuration that cannot train (InputError naming the field): every number finite,
        counts >= 1, rates and scales > 0, fractions in [0, 1], the port 0..65535; then the env's
        own checks (:meth:`PoseEnvConfig.validate`)."""
        for path, (t, _) in config_fields(type(self)).items():
            v = get_field(self, path)
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"{path} must be a finite number, got {v}")
        rules = {
            "iterations": (1, None), "save_interval": (1, None), "ppo.num_steps_per_env": (1, None),
            "ppo.num_learning_epochs": (1, None), "ppo.num_mini_batches": (1, None),
            "ppo.learning_rate": (0, None, "open"), "ppo.desired_kl": (0, None, "open"), "ppo.gamma": (0, 1),
            "ppo.lam": (0, 1), "ppo.clip_param": (0, None, "open"), "ppo.entropy_coef": (0, None),
            "ppo.value_loss_coef": (0, None), "ppo.max_grad_norm": (0, None, "open"),
            "policy.init_std": (0, None, "open"), "policy.std_anneal_start": (0, 1), "policy.std_anneal_end": (0, 1),
            "view.port": (0, 65535), "view.worlds": (1, None), "view.every": (1, None),
        }
        for path, (lo, hi, *open_) in rules.items():
            v = get_field(self, path)
            if (v <= lo if open_ else v < lo) or (hi is not None and v > hi):
                rng = f"{'>' if open_ else '>='} {lo}" + (f" and <= {hi}" if hi is not None else "")
                raise InputError(f"{path} must be {rng}, got {v}")
        if self.policy.final_std is not None and not self.policy.final_std > 0:
            raise InputError(f"policy.final_std must be > 0 (or none), got {self.policy.final_std}")
        if not self.policy.hidden_dims or any(int(h) < 1 for h in self.policy.hidden_dims):
            raise InputError(f"policy.hidden_dims must be widths >= 1, got {list(self.policy.hidden_dims)}")
        self.env.validate()


PPO_CLASS = "corl_warp.train.ppo:PosePPO"  # rsl-rl resolves "module:Class"


def ppo_train_cfg(cfg: TrainConfig) -> dict:
    """rsl-rl 6's ``train_cfg`` dict for ``cfg`` (the only place the dataclasses become rsl-rl's layout)."""
    ppo, pol = cfg.ppo, cfg.policy
    hidden = [int(h) for h in pol.hidden_dims]
    std_cap = None
    if pol.final_std is not None:
        std_cap = {"final_std": float(pol.final_std), "start": float(pol.std_anneal_start),
                   "end": float(pol.std_anneal_end), "updates": int(cfg.iterations)}
    return {
        "num_steps_per_env": int(ppo.num_steps_per_env),
        "save_interval": int(cfg.save_interval),
        "run_name": f"pose_{cfg.drag if cfg.model is None else Path(cfg.model).stem}_{cfg.env.reward}",
        "logger": "tensorboard",
        "check_for_nan": bool(cfg.check_for_nan),
        "torch_compile_mode": None,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": PPO_CLASS,
            "num_learning_epochs": int(ppo.num_learning_epochs), "num_mini_batches": int(ppo.num_mini_batches),
            "learning_rate": float(ppo.learning_rate), "schedule": str(ppo.schedule),
            "desired_kl": float(ppo.desired_kl), "gamma": float(ppo.gamma), "lam": float(ppo.lam),
            "clip_param": float(ppo.clip_param), "value_loss_coef": float(ppo.value_loss_coef),
            "use_clipped_value_loss": bool(ppo.use_clipped_value_loss), "entropy_coef": float(ppo.entropy_coef),
            "max_grad_norm": float(ppo.max_grad_norm), "optimizer": "adam",
            "normalize_advantage_per_mini_batch": False, "rnd_cfg": None, "symmetry_cfg": None,
            "fused_adam": ppo.fused_adam, "cuda_graph": ppo.cuda_graph, "std_cap": std_cap,
            "parallel_critic": ppo.parallel_critic,
        },
        "actor": {
            "class_name": "MLPModel", "hidden_dims": hidden, "activation": str(pol.activation),
            "obs_normalization": bool(pol.obs_normalization),
            "distribution_cfg": {"class_name": "corl_warp.train.distribution:CapturableGaussian", "init_std": float(pol.init_std),
                                 "std_type": "scalar"},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": hidden, "activation": str(pol.activation),
                   "obs_normalization": bool(pol.obs_normalization)},
    }


# -- fields by path ----------------------------------------------------------------------------
def config_fields(cls=TrainConfig, prefix: str = "") -> dict[str, tuple[type, dataclasses.Field]]:
    """Every leaf field of ``cls`` by dotted path (``"ppo.entropy_coef"``): (its type, the field)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            out.update(config_fields(t, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = (t, f)
    return out


def _resolve_path(cls, key: str) -> str:
    fields = config_fields(cls)
    if key in fields:
        return key
    matches = [p for p in fields if p.rsplit(".", 1)[-1] == key]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise InputError(f"'{key}' is ambiguous: write one of {', '.join(matches)}")
    raise InputError(f"no {cls.__name__} field '{key}' (fields: {', '.join(fields)})")


def get_field(cfg, path: str):
    """The value at dotted ``path`` of a (nested) config."""
    for part in path.split("."):
        cfg = getattr(cfg, part)
    return cfg


def set_field(cfg, path: str, value):
    """A copy of the (nested) config ``cfg`` with the field at dotted ``path`` set to ``value``."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: set_field(getattr(cfg, head), rest, value)})


def _parse(text: str, t, key: str):
    args = typing.get_args(t)
    if type(None) in args:
        if text.strip().lower() in ("none", "null", ""):
            return None
        t = next(a for a in args if a is not type(None))
    try:
        if t is bool:
            low = text.strip().lower()
            if low not in ("1", "true", "yes", "on", "0", "false", "no", "off"):
                raise ValueError(text)
            return low in ("1", "true", "yes", "on")
        if typing.get_origin(t) is tuple:
            return tuple(int(v) for v in text.replace(",", " ").split())
        return t(text)
    except ValueError:
        raise InputError(f"{key}={text!r}: expected a value of type {getattr(t, '__name__', t)}") from None


def apply_overrides(cfg, items, cls=None):
    """``cfg`` with each ``"path=value"`` of ``items`` set (path dotted, or a field name unique in the
    tree; the value parsed by the field's type, "none" for None)."""
    cls = cls or type(cfg)
    fields = config_fields(cls)
    for item in items:
        key, sep, text = str(item).partition("=")
        if not sep:
            raise InputError(f"override {item!r}: expected PATH=VALUE, e.g. ppo.desired_kl=0.02")
        path = _resolve_path(cls, key.strip())
        cfg = set_field(cfg, path, _parse(text, fields[path][0], path))
    return cfg


def _format(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return ",".join(str(int(v)) for v in value)
    return repr(value) if isinstance(value, float) else str(value)


def override_items(cfg, skip: tuple[str, ...] = ()) -> list[str]:
    """The ``"path=value"`` strings that make ``cfg`` from its class's defaults (the inverse of
    :func:`apply_overrides`: ``apply_overrides(type(cfg)(), override_items(cfg)) == cfg``), leaving out
    the paths in ``skip``."""
    defaults = type(cfg)()
    items = []
    for path in config_fields(type(cfg)):
        value = get_field(cfg, path)
        if path not in skip and value != get_field(defaults, path):
            items.append(f"{path}={_format(value)}")
    return items


#: the main job's reward shaping on top of the paper's balanced reward: a wide (3 m) and a fine (0.2 m)
#: position Gaussian (examples/train_sdm.py says why); the study's tank reward sets use it too
MAIN_JOB_SHAPING = "lambda_pw=1.0,pw_scale=3.0,lambda_pf=0.5,pf_scale=0.2"


def main_job_config() -> TrainConfig:
    """What the CPU main job (``examples/train_sdm.py``, whose docstring says why) and the study's cells train
    with: TrainConfig's defaults (the paper's PPO and balanced reward) with these changes."""
    d = TrainConfig()
    return replace(
        d, iterations=700,
        env=replace(d.env, num_envs=1024, reward_overrides=MAIN_JOB_SHAPING),
        policy=replace(d.policy, obs_normalization=True, init_std=0.5, final_std=0.05),
        ppo=replace(d.ppo, entropy_coef=0.005, use_clipped_value_loss=False, desired_kl=0.02))
