"""PPO training of the pose task with rsl-rl 6, through its extension points.

``train(TrainConfig(...))`` builds the model (``drag`` box | linear | sdm, or a model file), the
:class:`~corl_warp.train.env.AUVPoseEnv` and a :class:`PoseRunner`: rsl-rl's ``OnPolicyRunner``
whose algorithm is :class:`~corl_warp.train.ppo.PosePPO` (named in the config, rsl-rl resolves
it), whose rollout is :class:`~corl_warp.train.collect.Rollout` (with PosePPO's update, one CUDA
graph each per iteration on CUDA, ``ppo.cuda_graph``), whose logger is
:class:`~corl_warp.train.logger.IterationLogger` (one line per iteration, per-episode figures in
TensorBoard), whose checkpoints are written atomically and whose resume loads weights only. The
settings are :class:`~corl_warp.train.config.TrainConfig`'s, made into rsl-rl's dict by
:func:`~corl_warp.train.config.ppo_train_cfg`.

The output folder holds TensorBoard logs, ``model_<it>.pt`` checkpoints, ``model.toml`` (the
model trained on), ``config.json`` and, at the end, ``exported/policy.pt`` (TorchScript) and
``exported/policy.onnx`` (+ ``policy.onnx.data``). Ctrl-C (and SIGTERM from the command line)
saves a checkpoint and exports nothing (a finished run's policy is never replaced by a half-trained
one). A ``resume`` checkpoint is read (weights only) and fitted to the networks before anything is
written to the output folder. ``view.enabled`` streams a few worlds to a viser viewer through
:class:`~corl_warp.train.wrappers.RenderWrapper`.

Under torchrun (``corl-warp train --nproc N``) every process runs :func:`train` with its own device
and seeds (:mod:`corl_warp.train.distributed`); rsl-rl's multi-GPU PPO keeps one policy in all of
them; rank 0 alone prints, writes the folder, checkpoints and exports; ``on_iteration`` runs in every
process, and the run stops where any of them asks to.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from rsl_rl.runners import OnPolicyRunner

from ..assets import LINEAR_SYSID_MODEL, SDM_MODEL, resolve_asset  # the drag models' files, shipped in the package
from ..errors import InputError, first_line
from ..io.atomic import atomic_path, atomic_write_text
from .config import DRAG_MODELS, TrainConfig, ppo_train_cfg

__all__ = ["TrainResult", "train", "PoseRunner", "StopTraining", "resolve_model", "resolve_device", "read_checkpoint"]


@dataclass
class TrainResult:
    out: Path
    checkpoint: Path | None
    history: list[dict] = field(default_factory=list)
    exported: dict[str, Path] = field(default_factory=dict)
    interrupted: bool = False
    seconds: float = 0.0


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


def resolve_model(drag: str | None = "box", model: str | None = None):
    """The hydrodynamic model: a model file, or one of the drag models by name:
    box = buoyancy + inertia_box; linear = ``assets/models/linear_sysid.toml``;
    sdm = ``assets/models/sdm.toml``."""
    from ..model import load_model, model_from_effects

    if model is not None:
        if model in DRAG_MODELS:
            return resolve_model(model, None)
        return load_model(resolve_asset(model))
    if drag == "box":
        return model_from_effects(["buoyancy", "inertia_box"])
    if drag == "linear":
        return load_model(resolve_asset(LINEAR_SYSID_MODEL))
    if drag == "sdm":
        try:
            path = resolve_asset(SDM_MODEL)
        except InputError:
            raise InputError(f"the SDM model file '{SDM_MODEL}' does not exist yet: pass --model FILE") from None
        return load_model(path)
    raise InputError(f"unknown drag model '{drag}' (allowed: {', '.join(DRAG_MODELS)})")


RSL_RL_MAJOR = 6  # PoseRunner, PosePPO and IterationLogger follow rsl-rl 6's runner, PPO and Logger


def _check_rsl_rl_version() -> None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("rsl-rl-lib")
    except PackageNotFoundError:
        return  # a source checkout: trust it
    if int(v.split(".")[0]) != RSL_RL_MAJOR:
        raise InputError(f"corl_warp's trainer needs rsl-rl-lib {RSL_RL_MAJOR}.x, found {v}: "
                         f"pip install 'rsl-rl-lib>={RSL_RL_MAJOR}.1,<{RSL_RL_MAJOR + 1}'")


class StopTraining(Exception):
    """Raised by ``on_iteration`` handling to end training after the current iteration."""


class PoseRunner(OnPolicyRunner):
    """rsl-rl's ``OnPolicyRunner`` with :class:`~corl_warp.train.logger.IterationLogger` as its logger,
    atomic checkpoints and a weights-only resume.

    Args (besides the runner's ``env, train_cfg, log_dir, device``):
        print_fn: prints the line of each iteration.
        verbose: rsl-rl's own output too (networks, the block per iteration).
        on_record: ``on_record(record)`` after each iteration (see ``IterationLogger``).
    """

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu", *, print_fn=print,
                 verbose: bool = False, on_record=None) -> None:
        _check_rsl_rl_version()
        from .logger import IterationLogger

        quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO())
        with quiet:  # rsl-rl prints the networks here
            super().__init__(env, json.loads(json.dumps(train_cfg)), log_dir=log_dir, device=device)
        self.logger = IterationLogger(
            log_dir=log_dir, cfg=self.cfg, env_cfg=self.env.cfg, num_envs=self.env.num_envs,
            is_distributed=self.is_distributed, gpu_world_size=self.gpu_world_size,
            gpu_global_rank=self.gpu_global_rank, device=self.device,
            episode_stats=getattr(env, "episode_stats", None), print_fn=print_fn, verbose=verbose,
            on_record=on_record)

    def _configure_multi_gpu(self) -> None:
        """rsl-rl's multi-GPU configuration (the ranks, ``cfg["multi_gpu"]`` that its PPO reads, the process
        group, torch's current GPU), with the backend chosen by the device: NCCL on ``cuda:<local_rank>``
        as rsl-rl's own, gloo on the CPU (rsl-rl's own knows NCCL only); a process group made before (by
        the caller) is used as it is. Its PPO then broadcasts the parameters at the start and all-reduces
        the gradients (:mod:`corl_warp.train.distributed`)."""
        from .distributed import init_process_group, ranks_from_env

        ranks = ranks_from_env()
        self.gpu_world_size, self.is_distributed = ranks.world_size, ranks.distributed
        self.gpu_local_rank, self.gpu_global_rank = ranks.local_rank, ranks.rank
        if not ranks.distributed:
            self.cfg["multi_gpu"] = None
            return
        self.cfg["multi_gpu"] = {"global_rank": ranks.rank, "local_rank": ranks.local_rank,
                                 "world_size": ranks.world_size}
        on_cuda = str(self.device).startswith("cuda")
        if on_cuda and self.device != f"cuda:{ranks.local_rank}":
            raise InputError(f"device '{self.device}' does not match this process's cuda:{ranks.local_rank}")
        if not on_cuda and self.device != "cpu":
            raise InputError(f"device '{self.device}': several processes run on cuda:<local_rank> or the cpu")
        init_process_group(self.device, ranks)
        if on_cuda:
            import torch

            torch.cuda.set_device(ranks.local_rank)

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        """rsl-rl's learning loop (random initial episode lengths, parameter broadcast, logging, callbacks,
        checkpoints every ``save_interval`` and at the end), with each iteration's rollout run by
        :class:`~corl_warp.train.collect.Rollout`: one CUDA graph on CUDA (with ``alg.cuda_graph`` and an env
        that declares itself ``capturable``), the same calls eagerly elsewhere."""
        import torch

        from .collect import Rollout

        env, alg, logger = self.env, self.alg, self.logger
        if init_at_random_ep_len:
            env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
        alg.train_mode()
        if self.is_distributed:
            alg.broadcast_parameters()
        logger.init_logging_writer()
        capture = bool(getattr(alg, "cuda_graph", False) and getattr(env, "capturable", False))
        rollout = Rollout(alg, env, self.cfg["num_steps_per_env"], cuda_graph=capture,
                          check_nonfinite=self.cfg.get("check_for_nan", True))
        start_it = 0 if self.current_learning_iteration is None else self.current_learning_iteration + 1
        total_it = start_it + num_learning_iterations
        try:
            for it in range(start_it, total_it):
                start = time.time()
                rollout.run()
                rollout.log_steps(logger)
                stop = time.time()
                collect_time, start = stop - start, stop
                loss_dict, stats_dict = alg.update()
                learn_time = time.time() - start
                self.current_learning_iteration = it
                for callback in self.iteration_callbacks:
                    callback(self, it, loss_dict, stats_dict)
                logger.log(it=it, start_it=start_it, total_it=total_it, collect_time=collect_time,
                           learn_time=learn_time, loss_dict=loss_dict, stats_dict=stats_dict)
                if logger.writer is not None and it % self.cfg["save_interval"] == 0:
                    self.save(os.path.join(logger.log_dir, f"model_{it}.pt"))
            if logger.writer is not None and self.current_learning_iteration is not None:
                self.save(os.path.join(logger.log_dir, f"model_{self.current_learning_iteration}.pt"))
        except BaseException:
            logger.abort_logging_writer()
            raise
        finally:
            rollout.close()
            if hasattr(alg, "release_cuda_graphs"):
                alg.release_cuda_graphs()
        logger.stop_logging_writer()

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl-rl's checkpoint, moved into place only when complete."""
        with atomic_path(path) as tmp:
            super().save(str(tmp), infos)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict | None:
        """rsl-rl's load, reading the checkpoint with ``torch.load(weights_only=True)`` (tensors and plain
        containers only: no Python object of the file is unpickled); InputError for a file that is not
        a checkpoint or does not fit this run's networks."""
        loaded = read_checkpoint(path, map_location)
        try:
            if self.alg.load(loaded, load_cfg, strict):
                self.current_learning_iteration = loaded["iter"]
        except (RuntimeError, KeyError, TypeError, ValueError) as e:
            raise InputError(f"{path}: the checkpoint does not fit this run's networks (hidden sizes, observation "
                             f"normalisation): {first_line(e)[:300]}") from None
        return loaded.get("infos")


CHECKPOINT_KEYS = ("actor_state_dict", "critic_state_dict", "optimizer_state_dict", "iter")


def read_checkpoint(path: str | os.PathLike, map_location: str | None = None) -> dict:
    """A training checkpoint (``model_<it>.pt``) read weights-only; InputError naming the file when it
    does not exist, holds Python objects, or lacks a checkpoint's fields."""
    from ..io.torchfile import load_tensors

    loaded = load_tensors(path, "training checkpoint", map_location=map_location)
    if not isinstance(loaded, dict) or any(k not in loaded for k in CHECKPOINT_KEYS):
        raise InputError(f"{path}: not a training checkpoint (needs {', '.join(CHECKPOINT_KEYS)})")
    if isinstance(loaded["iter"], bool) or not isinstance(loaded["iter"], int) or loaded["iter"] < 0:
        raise InputError(f"{path}: not a training checkpoint (field 'iter' is {loaded['iter']!r})")
    return loaded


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


def _config_json(cfg: TrainConfig) -> dict:
    def plain(x):
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        return list(x) if isinstance(x, tuple) else x

    return plain(asdict(cfg))


def train(cfg: TrainConfig, model=None, print_fn=print, on_iteration=None) -> TrainResult:
    """Train a pose policy. ``model`` (a HydroModel) overrides ``cfg.drag``/``cfg.model``.

    ``on_iteration(runner, record)``, if given, runs after every iteration (``record`` is the
    iteration's entry of ``TrainResult.history``); returning True stops training there (the policy is
    saved and exported as at the end of a full run)."""
    import torch

    from .distributed import agree_any, rank_device, rank_seed, ranks_from_env
    from .env import AUVPoseEnv

    t_start = time.time()
    cfg.validate()
    # several processes (torchrun): each on its own device with its own seeds; rank 0 alone writes
    ranks = ranks_from_env()
    device = rank_device(cfg.device, ranks)
    if ranks.distributed and device.startswith("cuda"):
        torch.cuda.set_device(device)  # this process's GPU is torch's current one from the start, not cuda:0
    main = ranks.main
    if not main:
        print_fn = _silent
    if cfg.resume:  # a missing or unreadable checkpoint fails now, before any work or any file written
        read_checkpoint(cfg.resume)
    model = model if model is not None else resolve_model(cfg.drag, cfg.model)
    # seeded after the model is loaded (an SDM's torch module draws from torch's generator while it is
    # built), so a run does not depend on whether its model was loaded here or by the caller
    seed = rank_seed(cfg.env.seed, ranks)
    torch.manual_seed(seed)
    np.random.seed(seed % (2 ** 32))
    env = AUVPoseEnv(model, replace(cfg.env, seed=seed), device=device)
    n = env.num_envs
    out = Path(cfg.out)
    train_cfg = ppo_train_cfg(cfg)

    def on_record(rec):  # every process calls it: the processes stop together when any asks to
        if on_iteration is not None and agree_any(bool(on_iteration(runner, rec)), device):
            raise StopTraining

    interrupted = False
    with contextlib.ExitStack() as closing:
        if ranks.distributed:  # the process group PoseRunner makes is closed with the run (one made before is kept)
            closing.callback(_close_group_made_here, _group_exists())
        if cfg.view.enabled and main:
            env, viewer = _with_live_view(env, cfg, print_fn)
            closing.callback(viewer.close)  # frees its port however training ends
        runner = PoseRunner(env, train_cfg, str(out), device, print_fn=print_fn, verbose=cfg.verbose,
                            on_record=on_record)
        with contextlib.suppress(Exception):
            import corl_warp

            runner.add_git_repo_to_log(corl_warp.__file__)
        if cfg.resume:  # a checkpoint that does not fit fails here, before anything is written to out
            runner.load(cfg.resume, map_location=device)
            it = runner.current_learning_iteration
            print_fn(f"resumed from {cfg.resume}: {0 if it is None else it + 1} iterations done")
        if main:
            out.mkdir(parents=True, exist_ok=True)
            if not (model.path is not None and _same_file(model.path, out / "model.toml")):  # never over its input
                model.save(out / "model.toml")
            atomic_write_text(out / "config.json", json.dumps(
                {"train": _config_json(cfg), "env": env.cfg, "effects": model.effect_names, "device": device,
                 "processes": ranks.world_size, "obs": list(_obs_names()), "rsl_rl": train_cfg},
                indent=2, default=str) + "\n")
        where = device if not ranks.distributed else f"each of {ranks.world_size} processes ({_devices(device, ranks)})"
        print_fn(f"training {n} envs on {where}: drag {cfg.drag if cfg.model is None else cfg.model}, "
                 f"reward {cfg.env.reward}, {cfg.iterations} iterations x {cfg.ppo.num_steps_per_env} steps -> {out}")
        try:
            try:
                with _rank_output(main, closing):  # rsl-rl's own prints (its parameter sync) from rank 0 only
                    runner.learn(num_learning_iterations=int(cfg.iterations), init_at_random_ep_len=True)
            except StopTraining:
                if main:
                    runner.save(str(_checkpoint_path(runner, out)))
                print_fn(f"stopped by on_iteration after iteration {runner.current_learning_iteration + 1}")
            checkpoint = _checkpoint_path(runner, out)
        except KeyboardInterrupt:
            interrupted = True
            checkpoint = _checkpoint_path(runner, out)
            if main:
                runner.save(str(checkpoint))
            print_fn(f"interrupted: saved {checkpoint}"
                     + ("; the policy is exported when a run finishes (--resume it)" if cfg.export else ""))
    # an interrupted run leaves exported/ as it was: a half-trained policy never replaces a finished one
    exported = _export(runner, out) if cfg.export and main and not interrupted else {}
    if exported:
        print_fn(f"exported {', '.join(str(p) for p in exported.values())}")
    return TrainResult(out, checkpoint, runner.logger.history, exported, interrupted, time.time() - t_start)


def _group_exists() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized()


def _close_group_made_here(existed_before: bool) -> None:
    import torch.distributed as dist

    if not existed_before and _group_exists():
        dist.destroy_process_group()


def _rank_output(main: bool, closing: contextlib.ExitStack):
    """Standard output as it is on rank 0; discarded on the other ranks."""
    if main:
        return contextlib.nullcontext()
    return contextlib.redirect_stdout(closing.enter_context(open(os.devnull, "w")))


def _silent(*args, **kwargs) -> None:
    """The print of the processes other than rank 0."""


def _devices(device: str, ranks) -> str:
    return "cpu, gloo" if device == "cpu" else "cuda:<local rank>, nccl"


def _same_file(a: Path, b: Path) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve() or (Path(b).exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _checkpoint_path(runner, out: Path) -> Path:
    """``model_<it>.pt`` of the last finished iteration (``model_0.pt`` before the first one)."""
    it = runner.current_learning_iteration
    return out / f"model_{0 if it is None else it}.pt"


def _with_live_view(env, cfg: TrainConfig, print_fn):
    """``env`` wrapped to stream its first ``cfg.view.worlds`` worlds to a viser viewer every
    ``cfg.view.every`` env steps, and the viewer."""
    from .. import viewer as viewer_pkg
    from .wrappers import RenderWrapper

    viewer = viewer_pkg.VehicleViewer(port=cfg.view.port, title="corl-warp train", verbose=False)
    worlds = list(range(min(cfg.view.worlds, env.num_envs)))
    print_fn(f"live view of {len(worlds)} training worlds: {viewer.url}")

    def render(e):
        goals, _ = e.goal_poses()
        viewer_pkg.stream_worlds(viewer, e.sim, worlds=worlds, goals=goals)

    return RenderWrapper(env, render, cfg.view.every), viewer


def _obs_names():
    from .env import OBS_NAMES

    return OBS_NAMES
