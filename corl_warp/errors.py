"""Exceptions raised at the library's boundaries (files in, simulation health)."""

from __future__ import annotations

__all__ = ["CorlWarpError", "InputError", "SimulationDiverged", "first_line"]


def first_line(error: BaseException) -> str:
    """The first line of an exception's message (its type's name when the message is empty): what a one-line
    error or warning quotes of a library's exception."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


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
