"""The actor's action distribution: rsl-rl's Gaussian, sampled in a way a CUDA graph can record.

rsl-rl's :class:`~rsl_rl.modules.GaussianDistribution` samples with ``torch.normal(mean, std)``,
whose CUDA kernel first checks ``std >= 0`` by reading the minimum back to the host: an H100 capture
of the rollout and of the update failed there ("operation not permitted when stream is capturing").
:class:`CapturableGaussian` draws the same numbers the way that kernel computes them after its check
(standard normal draws, times std, plus mean: bit for bit the same, ``tests/test_capture_ready.py``)
without the check; its std is clamped to a positive range by rsl-rl already.
"""

from __future__ import annotations

import torch
from rsl_rl.modules.distribution import GaussianDistribution

__all__ = ["CapturableGaussian"]


class CapturableGaussian(GaussianDistribution):
    """rsl-rl's Gaussian distribution with a sample that reads nothing back to the host."""

    def sample(self) -> torch.Tensor:
        """A sample: the same draws as ``torch.normal(mean, std)`` on the same generator state."""
        d = self._distribution
        with torch.no_grad():
            out = torch.empty(torch.broadcast_shapes(d.loc.shape, d.scale.shape), dtype=d.loc.dtype,
                              device=d.loc.device).normal_()
            return out.mul_(d.scale).add_(d.loc)
