"""rsl-rl 6's PPO with the two things the pose task adds: torch's fused Adam and a cap on the action std.

:class:`PosePPO` is named in rsl-rl's config as ``"corl_warp.train.ppo:PosePPO"``
(:func:`~corl_warp.train.config.ppo_train_cfg`); its update is rsl-rl's own, unchanged.

- ``fused_adam`` (default: on CUDA): the same Adam update rule as torch's fused kernel, one launch
  per optimizer step, where the default steps each parameter tensor from the host (about 0.8 ms per
  mini-batch at 10,000 worlds on an H100, torch profiler).
- ``std_cap``: from update ``round(start * updates)`` on, the actor's learned std is clamped after
  each update to a bound falling linearly from its value then to ``final_std`` at update
  ``round(end * updates)`` (see :class:`~corl_warp.train.config.PolicyConfig`). The cap's clock
  (updates run, the std it started from) is saved in the checkpoint and restored on resume, so a
  resumed run continues the schedule where it stopped.
"""

from __future__ import annotations

import math

import torch
from rsl_rl.algorithms import PPO

from ..errors import InputError

__all__ = ["PosePPO", "std_cap_bound"]


def std_cap_bound(k: int, first: int, last: int, start_value: float, final_std: float) -> float:
    """The std bound after update ``k`` (``k >= first``): linear from ``start_value`` (reached after
    update ``first - 1``) to ``final_std`` at update ``last``, constant after it."""
    frac = 1.0 if last <= first else min(1.0, (k - first + 1) / (last - first + 1))
    return start_value + frac * (final_std - start_value)


class PosePPO(PPO):
    """rsl-rl's :class:`~rsl_rl.algorithms.PPO` with optional fused Adam and action-std cap.

    Args (besides PPO's):
        fused_adam: torch's fused Adam instead of the default one (None: on CUDA). Only rsl-rl's
            ``optimizer="adam"`` is swapped.
        std_cap: None, or ``{"final_std", "start", "end", "updates"}`` (fractions of ``updates``,
            the number of updates the schedule spans).
    """

    def __init__(self, actor, critic, storage, *, fused_adam: bool | None = None, std_cap: dict | None = None,
                 **kwargs) -> None:
        super().__init__(actor, critic, storage, **kwargs)
        if fused_adam is None:
            fused_adam = str(self.device).startswith("cuda")
        self.fused_adam = bool(fused_adam) and type(self.optimizer) is torch.optim.Adam
        if self.fused_adam:
            groups = [{k: v for k, v in g.items() if k not in ("fused", "foreach")} for g in self.optimizer.param_groups]
            self.optimizer = torch.optim.Adam(groups, fused=True)
        self.num_updates = 0  # updates run by this object (the std cap's clock)
        self._cap = None
        if std_cap:
            self._std_name, self._std_param = self._std_parameter()
            n = int(std_cap["updates"])
            first = int(round(float(std_cap["start"]) * n))
            last = max(first, min(n, int(round(float(std_cap["end"]) * n))) - 1)
            self._cap = {"first": first, "last": last, "final": float(std_cap["final_std"]), "from": None}

    def _std_parameter(self):
        dist = getattr(self.get_policy(), "distribution", None)
        for name in ("std_param", "log_std_param"):
            if dist is not None and hasattr(dist, name):
                return name, getattr(dist, name)
        raise InputError("the action-std cap (policy.final_std) needs the actor's GaussianDistribution "
                         "(std_param or log_std_param)")

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        """rsl-rl's PPO update, then the std cap (the stats report the std the update used)."""
        out = super().update()
        k = self.num_updates
        self.num_updates += 1
        cap = self._cap
        if cap is not None and k >= cap["first"]:
            with torch.no_grad():
                log = self._std_name == "log_std_param"
                std = self._std_param.exp() if log else self._std_param
                if cap["from"] is None:
                    cap["from"] = float(std.max())
                bound = std_cap_bound(k, cap["first"], cap["last"], cap["from"], cap["final"])
                self._std_param.clamp_(max=math.log(bound) if log else bound)
        return out

    def save(self) -> dict:
        """rsl-rl's checkpoint dict plus the std cap's clock (plain numbers: loads with weights_only)."""
        saved = super().save()
        saved["std_cap_clock"] = {"updates": int(self.num_updates),
                                  "from": None if self._cap is None else self._cap["from"]}
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl-rl's load; the optimizer stays fused when it is (a checkpoint carries its own flag); the std
        cap's clock continues from the checkpoint's."""
        iteration = super().load(loaded_dict, load_cfg, strict)
        clock = loaded_dict.get("std_cap_clock")
        if clock is not None:
            self.num_updates = int(clock["updates"])
            if self._cap is not None:
                self._cap["from"] = clock["from"]
        if self.fused_adam:
            for g in self.optimizer.param_groups:
                g["foreach"], g["fused"] = None, True
        return iteration
