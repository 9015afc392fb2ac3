"""PPO training of the pose task with rsl-rl (shared/notes/rsl-rl.md, shared/spec/paper.md).

``train(TrainConfig(...))`` builds the model (``--drag box|linear|sdm`` or a model file), the
:class:`~corl_warp.train.env.AUVPoseEnv`, and rsl-rl's ``OnPolicyRunner`` with the paper's PPO
settings (5 epochs, 4 mini-batches, adaptive-KL schedule, initial lr 5e-4, gamma 0.99; the other
values from warplab/isaac-auv-env, the note's section 6). The output folder holds TensorBoard
logs, ``model_<it>.pt`` checkpoints (written atomically), ``model.toml`` (the model trained on),
``config.json`` and, at the end, ``exported/policy.pt`` (TorchScript) and ``exported/policy.onnx``
(+ ``policy.onnx.data``). One concise line is printed per iteration. Ctrl-C saves a checkpoint.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import statistics
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path, atomic_write_text

__all__ = ["TrainConfig", "TrainResult", "train", "ppo_train_cfg", "resolve_model", "resolve_device",
           "default_num_envs", "DRAG_MODELS"]

DRAG_MODELS = ("box", "linear", "sdm")
from ..assets import LINEAR_SYSID_MODEL as LINEAR_MODEL  # the drag models' files, shipped in the package
from ..assets import SDM_MODEL
CUDA_DEFAULT_ENVS = 10_000
CPU_DEFAULT_ENVS = 1024


@dataclass
class TrainConfig:
    """Flat training configuration (turned into rsl-rl's dict by :func:`ppo_train_cfg`)."""

    drag: str = "box"  # box | linear | sdm (ignored when model is given)
    model: str | None = None  # model file (TOML); overrides drag
    reward: str = "balanced"  # conservative | balanced | aggressive | survey
    reward_overrides: str = ""  # "key=value,..." coefficient overrides (default: the paper's)
    reward_scale: float = 1.0  # PPO sees reward_scale * reward (value targets of order 1; the policy optimum is unchanged)
    num_envs: int | None = None  # parallel worlds; default 10,000 on CUDA, 1024 on the CPU
    iterations: int = 300  # PPO iterations (each num_envs * num_steps_per_env samples)
    out: str = "runs/train"  # output folder
    resume: str | None = None  # checkpoint to resume from
    seed: int = 0
    device: str | None = None  # "cpu", "cuda", "cuda:0"; default CUDA when available
    num_steps_per_env: int = 24  # rollout length per iteration
    save_interval: int = 50  # [iterations] between checkpoints
    # PPO (paper + note section 6)
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    learning_rate: float = 5.0e-4  # initial; the adaptive schedule moves it within [1e-5, 1e-2]
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.0
    value_loss_coef: float = 1.0
    use_clipped_value_loss: bool = True
    max_grad_norm: float = 1.0
    init_std: float = 1.0  # initial action std
    # action-noise cap: from iteration fraction std_anneal_start on, the (learned) std is capped by a
    # bound falling linearly from its value then to final_std at the last iteration (None: no cap).
    # The policy is run deterministically (its mean) after training; the commands' dead band and
    # quadratic thrust curve make a noisy policy behave differently from its mean, and a small final
    # noise lets PPO tune the mean itself.
    final_std: float | None = None
    std_anneal_start: float = 0.5
    std_anneal_end: float = 1.0  # the cap reaches final_std at this fraction of the iterations, then stays
    hidden_dims: tuple[int, ...] = (64, 64)  # actor and critic MLPs, ELU
    obs_normalization: bool = False  # isaac-auv-env: empirical_normalization=False
    check_for_nan: bool = True
    # task
    dr_volume_frac: float = 0.01  # [-] (0.02 for the payload range)
    dr_cob_radius: float = 0.01  # [m] (0.02 for the payload range)
    payload_mass: float = 0.0  # [kg] payload at the stern during training
    export: bool = True  # TorchScript + ONNX at the end
    verbose: bool = False  # print rsl-rl's full block per iteration too
    # live view (corl-warp train --view): stream a few worlds to a viser viewer while training
    view: bool = False
    view_port: int = 8080  # 0: any free port (the URL is printed)
    view_worlds: int = 4  # how many worlds to show
    view_every: int = 5  # [env steps] between frames


@dataclass
class TrainResult:
    out: Path
    checkpoint: Path | None
    history: list[dict] = field(default_factory=list)
    exported: dict[str, Path] = field(default_factory=dict)
    interrupted: bool = False
    seconds: float = 0.0


def ppo_train_cfg(cfg: TrainConfig) -> dict:
    """rsl-rl 5.5.1's ``train_cfg`` dict (the layout of shared/notes/rsl-rl.md section 2)."""
    hidden = [int(h) for h in cfg.hidden_dims]
    return {
        "num_steps_per_env": int(cfg.num_steps_per_env),
        "save_interval": int(cfg.save_interval),
        "run_name": f"pose_{cfg.drag if cfg.model is None else Path(cfg.model).stem}_{cfg.reward}",
        "logger": "tensorboard",
        "check_for_nan": bool(cfg.check_for_nan),
        "torch_compile_mode": None,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": int(cfg.num_learning_epochs), "num_mini_batches": int(cfg.num_mini_batches),
            "learning_rate": float(cfg.learning_rate), "schedule": "adaptive", "desired_kl": float(cfg.desired_kl),
            "gamma": float(cfg.gamma), "lam": float(cfg.lam), "clip_param": float(cfg.clip_param),
            "value_loss_coef": float(cfg.value_loss_coef), "use_clipped_value_loss": bool(cfg.use_clipped_value_loss),
            "entropy_coef": float(cfg.entropy_coef), "max_grad_norm": float(cfg.max_grad_norm),
            "optimizer": "adam", "normalize_advantage_per_mini_batch": False,
            "rnd_cfg": None, "symmetry_cfg": None,
        },
        "actor": {
            "class_name": "MLPModel", "hidden_dims": hidden, "activation": "elu",
            "obs_normalization": bool(cfg.obs_normalization),
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": float(cfg.init_std),
                                 "std_type": "scalar"},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": hidden, "activation": "elu",
                   "obs_normalization": bool(cfg.obs_normalization)},
    }


def resolve_device(device: str | None) -> str:
    """One device string for Warp and torch: "cpu" or "cuda:<k>" (default: CUDA when both have it)."""
    import torch
    import warp as wp

    wp.init()
    if device is None:
        return "cuda:0" if (wp.is_cuda_available() and torch.cuda.is_available()) else "cpu"
    if device.startswith("cuda"):
        if not (wp.is_cuda_available() and torch.cuda.is_available()):
            raise InputError(f"device '{device}' asked for, but CUDA is not available to Warp and torch")
        return device if ":" in device else "cuda:0"
    if device != "cpu":
        raise InputError(f"unknown device '{device}' (allowed: cpu, cuda, cuda:<k>)")
    return device


def default_num_envs(device: str) -> int:
    return CUDA_DEFAULT_ENVS if str(device).startswith("cuda") else CPU_DEFAULT_ENVS


def resolve_model(drag: str | None = "box", model: str | None = None):
    """The hydrodynamic model: a model file, or one of the drag models by name:
    box = buoyancy + inertia_box; linear = ``assets/models/linear_sysid.toml``;
    sdm = ``assets/models/sdm.toml``."""
    from ..model import load_model, model_from_effects
    from ..vehicle import resolve_asset

    if model is not None:
        if model in DRAG_MODELS:
            return resolve_model(model, None)
        return load_model(resolve_asset(model))
    if drag == "box":
        return model_from_effects(["buoyancy", "inertia_box"])
    if drag == "linear":
        return load_model(resolve_asset(LINEAR_MODEL))
    if drag == "sdm":
        try:
            path = resolve_asset(SDM_MODEL)
        except InputError:
            raise InputError(f"the SDM model file '{SDM_MODEL}' does not exist yet: pass --model FILE") from None
        return load_model(path)
    raise InputError(f"unknown drag model '{drag}' (allowed: {', '.join(DRAG_MODELS)})")


RSL_RL_MAJOR = 5  # the runner hooks below read rsl-rl 5.x internals (Logger buffers, PPO.update)


def _check_rsl_rl_version() -> None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("rsl-rl-lib")
    except PackageNotFoundError:
        return  # a source checkout: trust it
    if int(v.split(".")[0]) != RSL_RL_MAJOR:
        raise InputError(f"corl_warp's trainer needs rsl-rl-lib {RSL_RL_MAJOR}.x, found {v}: "
                         f"pip install 'rsl-rl-lib>={RSL_RL_MAJOR}.5,<{RSL_RL_MAJOR + 1}'")


def _runner_class():
    _check_rsl_rl_version()
    from rsl_rl.runners import OnPolicyRunner

    class Runner(OnPolicyRunner):
        """OnPolicyRunner whose checkpoints are written atomically."""

        def save(self, path, infos=None):
            with atomic_path(path) as tmp:
                super().save(str(tmp), infos)

    return Runner


def _use_fused_adam(runner) -> None:
    """On CUDA, rsl-rl's Adam as torch's fused kernel: the same update rule in one launch per step,
    where the default steps each parameter tensor from the host (about 0.8 ms per mini-batch at
    10,000 worlds, torch profiler). Other optimizers, and the CPU, are left as they are."""
    import torch

    opt = runner.alg.optimizer
    if type(opt) is not torch.optim.Adam or opt.defaults.get("fused"):
        return
    groups = [{k: v for k, v in g.items() if k not in ("fused", "foreach")} for g in opt.param_groups]
    runner.alg.optimizer = torch.optim.Adam(groups, fused=True)


def make_runner(env, train_cfg: dict, log_dir: str | None, device: str, verbose: bool = False,
                fused_adam: bool | None = None):
    """rsl-rl's runner (atomic checkpoints) for ``env`` with ``train_cfg`` (:func:`ppo_train_cfg`);
    ``fused_adam`` (default: on CUDA) swaps in torch's fused Adam, before any resume loads its state."""
    quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO())
    with quiet:  # rsl-rl prints the networks here
        runner = _runner_class()(env, json.loads(json.dumps(train_cfg)), log_dir=log_dir, device=device)
    if fused_adam is None:
        fused_adam = str(device).startswith("cuda")
    if fused_adam:
        _use_fused_adam(runner)
    return runner


def _mean(values) -> float:
    import torch

    vals = [v.reshape(-1).float() if isinstance(v, torch.Tensor) else torch.tensor([float(v)]) for v in values]
    vals = [v for v in vals if v.numel()]
    if not vals:
        return math.nan
    return float(torch.cat([v.to(vals[0].device) for v in vals]).mean())  # one host synchronisation


def _fmt_eta(seconds: float) -> str:
    s = int(max(0.0, seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class _StopTraining(Exception):
    """Raised from the per-iteration hook when the ``on_iteration`` callback asks to stop."""


def _install_progress(runner, history: list, verbose: bool, print_fn, on_iteration=None) -> None:
    """Replace rsl-rl's per-iteration block by one line (and keep the figures in ``history``).

    ``on_iteration(runner, record)`` is called after each iteration; a true return value ends training
    there (the policy is saved and exported as at the end of a full run)."""
    logger = runner.logger
    original = logger.log
    t0 = time.time()

    def log(**kw):
        extras = logger.ep_extras
        pick = lambda key: [e[key] for e in extras if key in e]  # noqa: E731
        ep = runner.env.episode_stats(reset=True)  # the episodes that ended in this iteration
        rec = {
            "it": int(kw["it"]),
            "step_reward": _mean(pick("Metrics/step_reward")),
            "pos_err": _mean(pick("Metrics/pos_err")),
            "success": ep["success"],
            "final_pos_err": ep["final_pos_err"],
            "final_ori_err_deg": ep["final_ori_err_deg"],
            "fail_frac": ep["fail_frac"],
            "nan_resets": ep["nan_resets"],
            "mean_return": statistics.mean(logger.rewbuffer) if len(logger.rewbuffer) else math.nan,
            "mean_episode_length": statistics.mean(logger.lenbuffer) if len(logger.lenbuffer) else math.nan,
            "collect_s": float(kw["collect_time"]),
            "learn_s": float(kw["learn_time"]),
            "learning_rate": float(kw["learning_rate"]),
            "action_std": float(kw["action_std"].detach().mean()),
        }
        it_s = rec["collect_s"] + rec["learn_s"]
        rec["env_steps_per_s"] = runner.cfg["num_steps_per_env"] * runner.env.num_envs / max(rec["collect_s"], 1e-9)
        if logger.writer is not None:  # rsl-rl writes the per-step figures of extras["log"]; these are per episode
            for key in ("success", "final_pos_err", "final_ori_err_deg", "fail_frac", "control_effort"):
                if not math.isnan(ep[key]):
                    logger.writer.add_scalar(f"Episode/{key}", ep[key], rec["it"])
        if verbose:
            original(**kw)
        else:
            with contextlib.redirect_stdout(io.StringIO()):
                original(**kw)
        history.append(rec)
        done = rec["it"] + 1 - kw["start_it"]
        eta = (time.time() - t0) / max(done, 1) * (kw["total_it"] - kw["start_it"] - done)
        ok = "" if math.isnan(rec["success"]) else (f" | end {rec['final_pos_err']:.2f} m "
                                                    f"{rec['final_ori_err_deg']:.0f} deg, success {rec['success']:.0%}")
        print_fn(f"it {rec['it'] + 1}/{kw['total_it']} | reward/step {rec['step_reward']:.3f} | "
                 f"return {rec['mean_return']:.1f} | pos err {rec['pos_err']:.2f} m{ok} | "
                 f"{it_s:.2f} s/it ({rec['env_steps_per_s'] / 1e3:.0f}k env-steps/s) | lr {rec['learning_rate']:.1e} | "
                 f"eta {_fmt_eta(eta)}", flush=True)
        if on_iteration is not None and on_iteration(runner, rec):
            raise _StopTraining

    logger.log = log
    if not verbose:
        init_writer = logger.init_logging_writer

        def quiet_init():
            with contextlib.redirect_stdout(io.StringIO()):
                init_writer()

        logger.init_logging_writer = quiet_init


def _std_parameter(runner):
    dist = getattr(runner.alg.actor, "distribution", None)
    for name in ("std_param", "log_std_param"):
        if dist is not None and hasattr(dist, name):
            return name, getattr(dist, name)
    raise InputError("final_std needs the actor's GaussianDistribution (std_param or log_std_param)")


def _install_std_cap(runner, cfg: TrainConfig) -> None:
    """Cap the actor's std after each update (see TrainConfig.final_std)."""
    import torch

    name, param = _std_parameter(runner)
    total = int(cfg.iterations)  # iterations of this learn() call; k counts them from 0
    first = int(round(cfg.std_anneal_start * total))
    last = max(first, min(total, int(round(cfg.std_anneal_end * total))) - 1)
    update = runner.alg.update
    state = {"k": 0, "from": None}

    def capped_update(*args, **kw):
        out = update(*args, **kw)
        k = state["k"]
        state["k"] += 1
        if k >= first:
            with torch.no_grad():
                std = param.exp() if name == "log_std_param" else param
                if state["from"] is None:
                    state["from"] = float(std.max())
                frac = 1.0 if last <= first else min(1.0, (k - first + 1) / (last - first + 1))
                cap = state["from"] + frac * (float(cfg.final_std) - state["from"])
                if name == "log_std_param":
                    param.clamp_(max=math.log(cap))
                else:
                    param.clamp_(max=cap)
        return out

    runner.alg.update = capped_update


def _export(runner, out: Path) -> dict[str, Path]:
    """TorchScript and ONNX into ``out/exported``, each moved into place only when complete."""
    dest = out / "exported"
    dest.mkdir(parents=True, exist_ok=True)
    files = {}
    with atomic_path(dest / "policy.pt") as tmp:
        runner.export_policy_to_jit(str(tmp.parent), tmp.name)
    files["jit"] = dest / "policy.pt"
    try:
        with tempfile.TemporaryDirectory(dir=dest) as tmpdir:
            with contextlib.redirect_stdout(io.StringIO()):
                runner.export_policy_to_onnx(tmpdir, "policy.onnx")
            for name in sorted(os.listdir(tmpdir), key=lambda s: s != "policy.onnx.data"):  # data first
                os.replace(os.path.join(tmpdir, name), dest / name)
        files["onnx"] = dest / "policy.onnx"
    except Exception as e:  # ONNX export depends on optional exporter pieces; keep the JIT file
        print(f"warning: ONNX export failed ({type(e).__name__}: {e}); the TorchScript policy is in {files['jit']}")
    return files


def train(cfg: TrainConfig, model=None, print_fn=print, on_iteration=None) -> TrainResult:
    """Train a pose policy. ``model`` (a HydroModel) overrides ``cfg.drag``/``cfg.model``.

    ``on_iteration(runner, record)``, if given, runs after every iteration (``record`` is the
    iteration's entry of ``TrainResult.history``); returning True stops training early."""
    import torch

    from .env import AUVPoseEnv, PoseEnvConfig

    t_start = time.time()
    # multi-GPU (torchrun): one process per GPU, device cuda:LOCAL_RANK, own env seeds per rank
    rank, local_rank = int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0"))
    distributed = int(os.getenv("WORLD_SIZE", "1")) > 1
    device = resolve_device(cfg.device if cfg.device or not distributed else f"cuda:{local_rank}")
    model = model if model is not None else resolve_model(cfg.drag, cfg.model)
    # seeded after the model is loaded (an SDM's torch module draws from torch's generator while it is
    # built), so a run does not depend on whether its model was loaded here or by the caller
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % (2 ** 32))
    n = int(cfg.num_envs or default_num_envs(device))
    env_cfg = PoseEnvConfig(num_envs=n, reward=cfg.reward, reward_overrides=cfg.reward_overrides,
                            reward_scale=cfg.reward_scale,
                            dr_volume_frac=cfg.dr_volume_frac,
                            dr_cob_radius=cfg.dr_cob_radius, payload_mass=cfg.payload_mass,
                            seed=cfg.seed + 100_003 * rank)
    env = AUVPoseEnv(model, env_cfg, device=device)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.toml")
    train_cfg = ppo_train_cfg(cfg)
    atomic_write_text(out / "config.json", json.dumps(
        {"train": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
         "env": env.cfg, "effects": model.effect_names, "device": device, "obs": list(_obs_names()),
         "rsl_rl": train_cfg}, indent=2, default=str) + "\n")

    runner = make_runner(env, train_cfg, str(out), device, cfg.verbose)
    with contextlib.suppress(Exception):
        import corl_warp

        runner.add_git_repo_to_log(corl_warp.__file__)
    if cfg.resume:
        runner.load(cfg.resume, map_location=device)
        runner.current_learning_iteration += 1  # do not repeat (and overwrite) the loaded iteration
        print_fn(f"resumed from {cfg.resume} at iteration {runner.current_learning_iteration}")
    history: list[dict] = []
    viewer = _attach_viewer(env, model, cfg, print_fn) if cfg.view and rank == 0 else None
    _install_progress(runner, history, cfg.verbose, print_fn, on_iteration)
    if cfg.final_std is not None:
        _install_std_cap(runner, cfg)
    print_fn(f"training {n} envs on {device}: drag {cfg.drag if cfg.model is None else cfg.model}, "
             f"reward {cfg.reward}, {cfg.iterations} iterations x {cfg.num_steps_per_env} steps -> {out}")
    interrupted = False
    checkpoint = None
    try:
        try:
            runner.learn(num_learning_iterations=int(cfg.iterations), init_at_random_ep_len=True)
        except _StopTraining:
            runner.current_learning_iteration = history[-1]["it"]
            runner.save(str(out / f"model_{runner.current_learning_iteration}.pt"))
            if runner.logger.writer is not None:
                runner.logger.stop_logging_writer()
            print_fn(f"stopped by on_iteration after iteration {runner.current_learning_iteration + 1}")
        checkpoint = out / f"model_{runner.current_learning_iteration}.pt"
    except KeyboardInterrupt:
        interrupted = True
        checkpoint = out / f"model_{runner.current_learning_iteration}.pt"
        runner.save(str(checkpoint))
        print_fn(f"interrupted: saved {checkpoint}")
        if runner.logger.writer is not None:
            with contextlib.suppress(Exception):
                runner.logger.writer.close()
    if viewer is not None:
        viewer.close()
    exported = _export(runner, out) if cfg.export and rank == 0 else {}
    if exported:
        print_fn(f"exported {', '.join(str(p) for p in exported.values())}")
    return TrainResult(out, checkpoint, history, exported, interrupted, time.time() - t_start)


def _attach_viewer(env, model, cfg: TrainConfig, print_fn):
    """Stream the first ``cfg.view_worlds`` worlds of the training env to a viser viewer every
    ``cfg.view_every`` env steps (the env's step is wrapped; training itself is unchanged)."""
    from ..viewer import VehicleViewer, stream_worlds

    viewer = VehicleViewer(port=cfg.view_port, title="corl-warp train", verbose=False)
    print_fn(f"live view of {min(cfg.view_worlds, env.num_envs)} training worlds: {viewer.url}")
    worlds = list(range(min(cfg.view_worlds, env.num_envs)))
    step = env.step
    count = [0]

    def step_and_show(actions):
        out = step(actions)
        count[0] += 1
        if count[0] % max(1, cfg.view_every) == 0:
            goals, _ = env.goal_poses()
            stream_worlds(viewer, env.sim, worlds=worlds, goals=goals)
        return out

    env.step = step_and_show
    return viewer


def _obs_names():
    from .env import OBS_NAMES

    return OBS_NAMES
