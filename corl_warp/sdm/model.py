"""The surrogate drag model (SDM): two MLPs from body velocity to hydrodynamic wrench.

``wrench = lin(u, v, w) + ang(p, q, r)``, with (docs/spec/vehicle.md)

- input ``nu`` (N, 6): (u, v, w) [m/s] body-frame COM velocity, (p, q, r) [rad/s] body-frame
  angular velocity;
- output (N, 6): (Fx, Fy, Fz) [N], (Mx, My, Mz) [N m], hydrodynamic wrench, body frame,
  about the COM.

Contract for other back ends (the Warp SDM kernel reads exactly this)
-------------------------------------------------------------------------
For each ``net`` in ``("lin", "ang")``:

- ``model.lin_net`` / ``model.ang_net`` is a ``torch.nn.Sequential`` of plain
  ``nn.Linear`` layers with ``nn.ReLU`` between them (none after the last); the first layer
  has 3 inputs, the last 6 outputs. ``model.linear_layers(net)`` lists the Linear layers.
- Normalisation is NOT folded into the layers. It is held as float32 buffers
  ``model.lin_in_mean``, ``lin_in_std`` (3,), ``lin_out_mean``, ``lin_out_std`` (6,) and the
  same with ``ang_``; ``model.normalisation(net)`` returns them as a dict with keys
  ``in_mean, in_std, out_mean, out_std``. Per net:
  ``y = net((x - in_mean) / in_std) * out_std + out_mean``, with x = nu[:, :3] for
  ``lin`` and nu[:, 3:] for ``ang``.

The saved file (:mod:`corl_warp.sdm.file`) stores the same vectors in its metadata.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

__all__ = ["SurrogateDragModel", "make_mlp", "NETS", "INPUTS", "OUTPUTS", "ACTIVATIONS"]

NETS = ("lin", "ang")
INPUTS = {"lin": ("u", "v", "w"), "ang": ("p", "q", "r")}  # [m/s], [rad/s], body frame
OUTPUTS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")  # [N, N m], body frame, about the COM
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}


def make_mlp(hidden: Sequence[int], activation: str = "relu", n_in: int = 3, n_out: int = 6) -> nn.Sequential:
    """``Linear(n_in, h0), act, ..., Linear(h_last, n_out)``."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}, got '{activation}'")
    sizes = [n_in, *[int(h) for h in hidden], n_out]
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


class SurrogateDragModel(nn.Module):
    """Sum of a linear-velocity MLP and an angular-velocity MLP (see the module docstring).

    Args:
        hidden: hidden layer widths, shared by both nets unless ``hidden_ang`` is given.
        activation: ``relu`` (paper), ``tanh`` or ``silu``.
        hidden_ang: hidden widths of the angular net (default: ``hidden``).
    Normalisation buffers start as identity (mean 0, std 1); set them with
    :meth:`set_normalisation`.
    """

    def __init__(self, hidden: Sequence[int] = (1024, 1024), activation: str = "relu",
                 hidden_ang: Sequence[int] | None = None):
        super().__init__()
        self.hidden = {"lin": [int(h) for h in hidden],
                       "ang": [int(h) for h in (hidden if hidden_ang is None else hidden_ang)]}
        self.activation = activation
        self.lin_net = make_mlp(self.hidden["lin"], activation)
        self.ang_net = make_mlp(self.hidden["ang"], activation)
        for net in NETS:
            self.register_buffer(f"{net}_in_mean", torch.zeros(3))
            self.register_buffer(f"{net}_in_std", torch.ones(3))
            self.register_buffer(f"{net}_out_mean", torch.zeros(6))
            self.register_buffer(f"{net}_out_std", torch.ones(6))

    def net(self, net: str) -> nn.Sequential:
        """The Sequential of ``net`` (``lin`` or ``ang``)."""
        if net not in NETS:
            raise KeyError(f"net must be one of {NETS}, got '{net}'")
        return getattr(self, f"{net}_net")

    def linear_layers(self, net: str) -> list[nn.Linear]:
        """The ``nn.Linear`` layers of ``net`` in order (weights (out, in), bias (out,))."""
        return [m for m in self.net(net) if isinstance(m, nn.Linear)]

    def normalisation(self, net: str) -> dict[str, torch.Tensor]:
        """``{in_mean, in_std}`` (3,) and ``{out_mean, out_std}`` (6,) of ``net``."""
        self.net(net)
        return {k: getattr(self, f"{net}_{k}") for k in ("in_mean", "in_std", "out_mean", "out_std")}

    @torch.no_grad()
    def set_normalisation(self, net: str, in_mean, in_std, out_mean, out_std) -> None:
        """Set the normalisation of ``net`` (stds must be positive)."""
        for k, v in (("in_mean", in_mean), ("in_std", in_std), ("out_mean", out_mean), ("out_std", out_std)):
            buf = getattr(self, f"{net}_{k}")
            t = torch.as_tensor(v, dtype=buf.dtype).reshape(buf.shape)
            if k.endswith("std") and not bool((t > 0).all()):
                raise ValueError(f"{net} {k} must be positive, got {t.tolist()}")
            buf.copy_(t)

    def forward_net(self, net: str, x: torch.Tensor, normalised_output: bool = False) -> torch.Tensor:
        """One net on its 3-vector input x (N, 3) [m/s or rad/s] -> (N, 6) wrench [N, N m].

        With ``normalised_output`` the de-normalisation is skipped (the training target space).
        """
        n = self.normalisation(net)
        y = self.net(net)((x - n["in_mean"]) / n["in_std"])
        return y if normalised_output else y * n["out_std"] + n["out_mean"]

    def forward(self, nu: torch.Tensor) -> torch.Tensor:
        """nu (N, 6) body velocity [m/s, rad/s] -> (N, 6) hydrodynamic wrench [N, N m], body frame, about COM."""
        return self.forward_net("lin", nu[:, :3]) + self.forward_net("ang", nu[:, 3:])
