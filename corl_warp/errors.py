"""Exceptions raised at the library's boundaries (files in, simulation health)."""

from __future__ import annotations

__all__ = ["CorlWarpError", "InputError", "SimulationDiverged"]


class CorlWarpError(Exception):
    """Base class of the library's errors."""


class InputError(CorlWarpError, ValueError):
    """Bad input: the message names the file and the line, row, column, prim or field."""


class SimulationDiverged(CorlWarpError, RuntimeError):
    """A world's state became non-finite or left the physical range.

    Attributes: ``worlds`` (indices), ``step`` (first bad control step), ``quantity``.
    """

    def __init__(self, message: str, worlds=(), step: int = -1, quantity: str = ""):
        super().__init__(message)
        self.worlds = list(worlds)
        self.step = step
        self.quantity = quantity
