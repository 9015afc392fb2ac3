"""A policy file checked against the vehicle before it flies: observation size in, thruster count out.

The policies that fly missions are the TorchScript files training exports (``exported/policy.pt``):
(B, 17) observations (docs/spec: the pose task's observation, :data:`corl_warp.missions.OBS_SIZE`)
to (B, T) thruster commands, T the vehicle's ``num_thrusters``. A policy made for another
observation or another vehicle is refused with the file named, before anything is simulated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..missions import OBS_SIZE

__all__ = ["CheckedPolicy", "load_checked_policy", "input_size"]


def input_size(net) -> int | None:
    """The input width of a policy network: the second dimension of its first 2-D parameter (the first
    linear layer's weight), or None for a module without one (e.g. the PD stand-in)."""
    for _, p in net.named_parameters():
        if p.dim() == 2:
            return int(p.shape[1])
    return None


class CheckedPolicy:
    """A loaded policy as a numpy callable: (N, 17) float32 observations -> (N, T) commands in [-1, 1]."""

    def __init__(self, net, path: str, num_actions: int, device: str = "cpu"):
        self.net, self.path, self.num_actions, self.device = net, str(path), int(num_actions), device

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            out = self.net(torch.as_tensor(np.atleast_2d(obs), dtype=torch.float32, device=self.device))
        if isinstance(out, (tuple, list)):
            out = out[0]
        return np.clip(out.detach().cpu().numpy().astype(np.float64), -1.0, 1.0)


def load_checked_policy(path: str | Path, num_actions: int, device: str = "cpu") -> CheckedPolicy:
    """Load the TorchScript policy ``path`` and check that it takes the 17-float observation and returns
    ``num_actions`` commands (InputError naming the file and the mismatched size otherwise)."""
    import torch

    from ..train.policy import load_policy

    net = load_policy(path, device, check=False)
    width = input_size(net)
    if width is not None and width != OBS_SIZE:
        raise InputError(f"{path}: observation size: the policy's first layer takes {width} inputs, but the pose "
                         f"task's observation has {OBS_SIZE} (goal quat 4, quat 4, body velocity 3, body rates 3, "
                         "goal offset 3)")
    try:
        with torch.inference_mode():
            out = net(torch.zeros(1, OBS_SIZE, device=device))
    except RuntimeError as e:
        first = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        raise InputError(f"{path}: observation size: the policy does not accept a ({1}, {OBS_SIZE}) observation "
                         f"({first})") from None
    if isinstance(out, (tuple, list)):
        out = out[0]
    if tuple(out.shape) != (1, num_actions):
        raise InputError(f"{path}: action size: the policy returns shape {tuple(out.shape)} for one observation; the "
                         f"vehicle has {num_actions} thrusters, so (1, {num_actions}) is needed")
    return CheckedPolicy(net, str(path), num_actions, device)
