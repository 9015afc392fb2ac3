"""The control inputs and the thrust state of every world, in the manner of Newton's ``Control``."""

from __future__ import annotations

import warp as wp

__all__ = ["Control"]


class Control:
    """Thruster commands and the thrust they have built up.

    Attributes:
        commands: (N, T) thruster commands [-1, 1] (clipped in the kernel), held over a control step.
        thrust: (N, T) thrust state [N]: the thrust of the last substep, which the
            ``thruster_lag`` effect makes lag the commanded value.
    """

    def __init__(self, num_worlds: int, num_thrusters: int, device):
        shape = (int(num_worlds), int(num_thrusters))
        self.commands = wp.zeros(shape, dtype=float, device=device)
        self.thrust = wp.zeros(shape, dtype=float, device=device)
