"""The SDM's nets through torch: the CPU path of the ``sdm`` effect, and how baking tabulates them.

torch is imported on first use (the fused Warp paths do not need it).
"""

from __future__ import annotations

__all__ = ["torch_layers", "torch_mlp"]


def torch_layers(net, device="cpu", dtype=None) -> list:
    """(W^T, b) torch tensor pairs of a folded net (:class:`corl_warp.sdm.weights.FoldedNet`) on ``device``."""
    import torch

    return [(torch.from_numpy(w).to(device, dtype), torch.from_numpy(b).to(device, dtype))
            for w, b in zip(net.weights_t, net.biases)]


def torch_mlp(layers: list, h):
    """The ReLU MLP of ``layers`` (from :func:`torch_layers`) on the rows of ``h``; call under inference mode."""
    import torch

    for k, (w, b) in enumerate(layers):
        h = torch.addmm(b, h, w)
        if k < len(layers) - 1:
            h = torch.relu(h)
    return h
