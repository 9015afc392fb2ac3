"""SDM weights as plain arrays for the kernels: normalisation folded into the first and last layers.

For each net (``lin``, ``ang``): y = W_L relu(... relu(W_1 x + b_1) ...) + b_L with the input
normalisation (x - in_mean) / in_std folded into (W_1, b_1) and the output scaling
y * out_std + out_mean folded into (W_L, b_L). Matrices are stored transposed, (in, out),
as the batch-major kernels multiply ``x @ W^T``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["FoldedNet", "FoldedSDM", "fold_sdm", "load_folded"]


@dataclass
class FoldedNet:
    weights_t: list[np.ndarray]  # (in, out) float32 per layer
    biases: list[np.ndarray]  # (out,) float32
    lo: np.ndarray  # (3,) training range [input units]
    hi: np.ndarray

    @property
    def hidden(self) -> list[int]:
        return [w.shape[1] for w in self.weights_t[:-1]]

    def forward(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=np.float64)
        for k, (w, b) in enumerate(zip(self.weights_t, self.biases)):
            h = h @ w.astype(np.float64) + b
            if k < len(self.weights_t) - 1:
                h = np.maximum(h, 0.0)
        return h


@dataclass
class FoldedSDM:
    lin: FoldedNet
    ang: FoldedNet
    path: Path | None = None
    metadata: dict | None = None

    def forward(self, nu: np.ndarray) -> np.ndarray:
        nu = np.asarray(nu)
        return self.lin.forward(nu[:, :3]) + self.ang.forward(nu[:, 3:])


def fold_sdm(model, metadata: dict) -> FoldedSDM:
    nets = {}
    for net in ("lin", "ang"):
        layers = model.linear_layers(net)
        n = {k: v.detach().cpu().double().numpy() for k, v in model.normalisation(net).items()}
        ws = [layer.weight.detach().cpu().double().numpy().T.copy() for layer in layers]
        bs = [layer.bias.detach().cpu().double().numpy().copy() for layer in layers]
        # input: W1 (x - m) / s + b1 = (W1 / s) x + (b1 - W1 (m / s))
        bs[0] = bs[0] - (n["in_mean"] / n["in_std"]) @ ws[0]
        ws[0] = ws[0] / n["in_std"][:, None]
        # output: (W h + b) * s + m
        ws[-1] = ws[-1] * n["out_std"][None, :]
        bs[-1] = bs[-1] * n["out_std"] + n["out_mean"]
        tr = metadata["nets"][net]["training_range"]
        nets[net] = FoldedNet([w.astype(np.float32) for w in ws], [b.astype(np.float32) for b in bs],
                              np.asarray(tr["min"], dtype=np.float64), np.asarray(tr["max"], dtype=np.float64))
    return FoldedSDM(nets["lin"], nets["ang"], metadata=metadata)


def load_folded(path, expect_vehicle=None) -> tuple[FoldedSDM, object]:
    """Load an SDM file (checked by :func:`corl_warp.sdm.file.load_sdm`) and fold it."""
    from .file import load_sdm

    model, md = load_sdm(path, expect_vehicle=expect_vehicle)
    folded = fold_sdm(model, md)
    folded.path = Path(path)
    return folded, model
