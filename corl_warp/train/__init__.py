"""Training and evaluation of pose controllers with rsl-rl PPO.

- :mod:`corl_warp.train.env`: :class:`AUVPoseEnv`, the rsl-rl ``VecEnv`` of the pose task, and
  :class:`PoseEnvConfig`.
- :mod:`corl_warp.train.rewards`: the paper's rewards (Warp functions + numpy references).
- :mod:`corl_warp.train.randomization`: buoyancy domain randomisation and payloads.
- :mod:`corl_warp.train.runner`: :func:`train` (rsl-rl ``OnPolicyRunner``).
- :mod:`corl_warp.train.evaluate`: :func:`evaluate` a TorchScript policy on held-out episodes.

Names are imported lazily (torch and rsl-rl are heavy).
"""

from __future__ import annotations

from .._lazy import lazy_names

_WHERE = {"AUVPoseEnv": "env", "PoseEnvConfig": "env", "TrainConfig": "runner", "TrainResult": "runner",
          "train": "runner", "EvalConfig": "evaluate", "evaluate": "evaluate", "reward_spec": "rewards",
          "REWARDS": "rewards", "payload_mass_properties": "randomization"}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
