"""Wrench-table generation: the CFD stand-in (a model's hydrodynamic wrench at sampled velocities)."""

from .sample import KINDS, sample_velocities, sample_wrench_table

__all__ = ["KINDS", "sample_velocities", "sample_wrench_table"]
