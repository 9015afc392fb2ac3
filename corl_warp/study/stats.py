"""Medians, gains and their bootstrap intervals over runs and seeds.

Data of one study arm (a drag model with a reward set) are nested: seeds -> runs -> per-segment
values. The bootstrap resamples that hierarchy: seeds with replacement, then within each drawn seed
its runs with replacement, and pools the drawn runs' segments; the statistic (a median, or the
median gain of one arm over another, both arms resampled independently) is computed on every
replicate, and the 95% interval is the 2.5th to 97.5th percentile of the replicates. A difference
is called significant when its interval excludes 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Interval", "pooled", "median_gain", "bootstrap_median_gain", "bootstrap_median", "resample"]

Nested = list[list[list[float]]]  # seeds -> runs -> values


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap 95% interval (None where undefined)."""

    value: float | None
    low: float | None
    high: float | None
    n: int  # values behind the estimate (both arms for a gain)

    @property
    def significant(self) -> bool:
        return self.low is not None and self.high is not None and (self.low > 0 or self.high < 0)

    def text(self, fmt: str = ".1f", unit: str = "") -> str:
        if self.value is None:
            return "n/a"
        if self.low is None:
            return f"{self.value:{fmt}}{unit}"
        return f"{self.value:{fmt}}{unit} [{self.low:{fmt}}, {self.high:{fmt}}]"


def pooled(data: Nested) -> np.ndarray:
    """Every finite value of the nested data, pooled."""
    vals = [v for seed in data for run in seed for v in run]
    a = np.asarray(vals, dtype=float)
    return a[np.isfinite(a)]


def resample(data: Nested, rng: np.random.Generator) -> np.ndarray:
    """One hierarchical bootstrap replicate: seeds, then runs within each drawn seed; values pooled."""
    seeds = [s for s in data if len(s)]
    if not seeds:
        return np.zeros(0)
    out = []
    for i in rng.integers(0, len(seeds), len(seeds)):
        runs = seeds[i]
        for j in rng.integers(0, len(runs), len(runs)):
            out.extend(runs[j])
    a = np.asarray(out, dtype=float)
    return a[np.isfinite(a)]


def median_gain(base: np.ndarray, other: np.ndarray) -> float | None:
    """100 (median(base) - median(other)) / median(base): how much lower ``other``'s median is [%]."""
    if len(base) == 0 or len(other) == 0:
        return None
    mb = float(np.median(base))
    return None if mb == 0 else 100.0 * (mb - float(np.median(other))) / mb


def bootstrap_median(data: Nested, reps: int = 2000, seed: int = 0) -> Interval:
    """The median of the pooled values, with its hierarchical bootstrap 95% interval."""
    a = pooled(data)
    if len(a) == 0:
        return Interval(None, None, None, 0)
    rng = np.random.default_rng(seed)
    meds = [np.median(r) for r in (resample(data, rng) for _ in range(reps)) if len(r)]
    return Interval(float(np.median(a)), float(np.percentile(meds, 2.5)), float(np.percentile(meds, 97.5)), len(a))


def bootstrap_median_gain(base: Nested, other: Nested, reps: int = 2000, seed: int = 0) -> Interval:
    """:func:`median_gain` of ``other`` over ``base`` on the pooled values, with its hierarchical bootstrap
    95% interval (both arms resampled independently)."""
    a, b = pooled(base), pooled(other)
    g = median_gain(a, b)
    if g is None:
        return Interval(None, None, None, len(a) + len(b))
    rng = np.random.default_rng(seed)
    gains = []
    for _ in range(reps):
        x = median_gain(resample(base, rng), resample(other, rng))
        if x is not None:
            gains.append(x)
    if not gains:
        return Interval(g, None, None, len(a) + len(b))
    return Interval(g, float(np.percentile(gains, 2.5)), float(np.percentile(gains, 97.5)), len(a) + len(b))
