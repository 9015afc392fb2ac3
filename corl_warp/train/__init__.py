"""Training and evaluation of pose controllers with rsl-rl PPO.

- :mod:`corl_warp.train.config`: the configuration, stated once: :class:`TrainConfig` with its
  sections :class:`PoseEnvConfig`, :class:`PPOConfig`, :class:`PolicyConfig`, :class:`ViewConfig`;
  ``ppo_train_cfg`` makes rsl-rl's dict of it.
- :mod:`corl_warp.train.env`: :class:`AUVPoseEnv`, the rsl-rl ``VecEnv`` of the pose task.
- :mod:`corl_warp.train.rewards`: the paper's rewards (Warp functions + numpy references).
- :mod:`corl_warp.train.randomization`: buoyancy domain randomisation and payloads.
  ``main_job_config`` is what the main job and the study's cells train with.
- :mod:`corl_warp.train.runner`: :func:`train`, with :class:`PoseRunner` (rsl-rl's ``OnPolicyRunner``).
- :mod:`corl_warp.train.collect`: :class:`~corl_warp.train.collect.Rollout`, an iteration's rollout
  (one CUDA graph on CUDA, ``ppo.cuda_graph``).
- :mod:`corl_warp.train.ppo`: :class:`PosePPO` (rsl-rl's PPO on the device alone, one CUDA graph on
  CUDA when asked for; fused Adam, action-std cap).
- :mod:`corl_warp.train.distribution`: :class:`CapturableGaussian`, rsl-rl's Gaussian action
  distribution with a sample a CUDA graph can record.
- :mod:`corl_warp.train.graphs`: ``recover_generator`` after a failed CUDA graph capture.
- :mod:`corl_warp.train.logger`: :class:`IterationLogger` (one line per iteration, per-episode figures).
- :mod:`corl_warp.train.distributed`: several processes under torchrun (ranks, devices, seeds, the
  process group: gloo on the CPU, NCCL on GPUs).
- :mod:`corl_warp.train.wrappers`: :class:`RenderWrapper` (the live view as a VecEnv wrapper).
- :mod:`corl_warp.train.evaluate`: :func:`evaluate` a TorchScript policy on held-out episodes.
- :mod:`corl_warp.train.policy`: :func:`load_policy`, the one loader of exported policies.

Names are imported lazily (torch and rsl-rl are heavy).
"""

from __future__ import annotations

from .._lazy import lazy_names

_WHERE = {"AUVPoseEnv": "env", "PoseEnvConfig": "config", "PPOConfig": "config", "PolicyConfig": "config",
          "ViewConfig": "config", "TrainConfig": "config", "ppo_train_cfg": "config", "apply_overrides": "config",
          "main_job_config": "config",
          "TrainResult": "runner", "train": "runner", "PoseRunner": "runner", "PosePPO": "ppo",
          "IterationLogger": "logger", "RenderWrapper": "wrappers", "EvalConfig": "evaluate",
          "evaluate": "evaluate", "load_policy": "policy", "reward_spec": "rewards", "REWARDS": "rewards",
          "payload_mass_properties": "randomization"}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
