"""Loading an exported pose policy (the one loader; the evaluation and the viewer use it).

A policy file is the TorchScript module that training exports (``<out>/exported/policy.pt``):
observations (B, 17) float32 -> thruster commands (B, T), T the vehicle's thruster count, the
observation normaliser inside.
TorchScript files hold code and tensors only; nothing of the file is unpickled as Python objects.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError

__all__ = ["load_policy"]


NUM_OBS = 17  # the pose task's observations (corl_warp.train.env)


def load_policy(path: str | Path, device: str = "cpu", num_actions: int | None = None, check: bool = True):
    """The TorchScript policy in ``path`` on ``device``, in eval mode; checked to map a (1, 17) batch of
    observations to (1, T) finite commands, T = ``num_actions`` (the vehicle's thruster count) when
    given, else any T >= 1 (InputError naming the file otherwise)."""
    try:
        import torch
    except ImportError as e:  # pragma: no cover
        raise ImportError("policies need torch: pip install torch") from e

    path = Path(path)
    if not path.is_file():
        raise InputError(f"policy file '{path}' does not exist")
    try:
        policy = torch.jit.load(str(path), map_location=device)
    except Exception as e:
        raise InputError(f"{path}: not a TorchScript policy ({type(e).__name__}); a training checkpoint "
                         "(model_<it>.pt) is not one: pass <out>/exported/policy.pt") from None
    policy = policy.eval()
    if not check:  # the caller checks the sizes itself, naming them
        return policy
    try:
        with torch.inference_mode():
            out = policy(torch.zeros(1, NUM_OBS, device=device))
        out = out[0] if isinstance(out, (tuple, list)) else out
        ok = (isinstance(out, torch.Tensor) and out.ndim == 2 and out.shape[0] == 1 and out.shape[1] >= 1
              and (num_actions is None or out.shape[1] == num_actions) and bool(torch.isfinite(out).all()))
    except Exception:  # the module's own code failed on a valid batch
        ok = False
    if not ok:
        width = num_actions if num_actions is not None else "T"
        raise InputError(f"{path}: not a pose policy: it must map (B, {NUM_OBS}) observations to (B, {width}) "
                         f"finite thruster commands")
    return policy
