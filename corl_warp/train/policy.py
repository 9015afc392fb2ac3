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


def load_policy(path: str | Path, device: str = "cpu"):
    """The TorchScript policy in ``path`` on ``device``, in eval mode."""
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
    return policy.eval()
