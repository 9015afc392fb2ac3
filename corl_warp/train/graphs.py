"""What the captured rollout and update share: recovering torch's CUDA generator after a failed capture.

A CUDA graph capture registers torch's default CUDA generator, which then counts its random offsets
for the graph until the capture ends. A capture that fails (an operation the stream cannot record)
ends without that step, and the generator stays in capture mode: every later random draw of the
process raises "Offset increment outside graph capture encountered unexpectedly". The eager fallback
after a failed capture would then fail at its first random draw; :func:`recover_generator` gives the
generator a fresh state holding the same seed and offset, out of capture mode.
"""

from __future__ import annotations

import torch

__all__ = ["recover_generator"]


def recover_generator(device) -> None:
    """Take torch's default generator of CUDA ``device`` out of a failed capture's mode (the same seed and
    offset: the draws go on where they stood); nothing on the CPU."""
    dev = torch.device(device)
    if dev.type != "cuda":
        return
    gen = torch.cuda.default_generators[dev.index if dev.index is not None else torch.cuda.current_device()]
    gen.graphsafe_set_state(gen.clone_state())
