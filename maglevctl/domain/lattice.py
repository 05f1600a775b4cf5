"""A fixed lattice of decay rates for every theta search (docs/method.md §4.2).

A search that probes wherever interpolation or bisection of floating-point
values points probes other rates on another machine: a certified rate that
differs in the 12th digit between two BLAS kernels moves every later probe,
and the answer with them (measured: the integral design's theta_max 32.37
on one CPU, 32.41 on another, and the deployable rate 9.84 against 10.15).
On a lattice ``theta = i * step`` with integer ``i`` the probes are integers:
rounding can change which rate is probed only where a feasibility decision
really sits at a lattice point, and every answer is a lattice point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RateLattice"]

#: A rate within this many lattice steps of a lattice point is taken to be
#: on it when rounding down or up (the rounding error of ``i * step`` and of
#: a sum of a few such rates is ~1e-15 relative, far below this).
ON_POINT = 1e-9


@dataclass(frozen=True)
class RateLattice:
    """The rates ``i * step`` [1/s], i an integer."""

    step: float

    def __post_init__(self) -> None:
        if not (self.step > 0 and math.isfinite(self.step)):
            raise ValueError(f"lattice step must be a positive finite rate [1/s], got {self.step}")

    def at(self, i: int) -> float:
        """The i-th lattice rate [1/s]."""
        return float(i) * self.step

    def index_floor(self, theta: float) -> int:
        """Largest i with ``i * step <= theta`` (theta finite)."""
        return math.floor(theta / self.step + ON_POINT)

    def index_ceil(self, theta: float) -> int:
        """Smallest i with ``i * step >= theta`` (theta finite)."""
        return math.ceil(theta / self.step - ON_POINT)

    def floor(self, theta: float) -> float:
        """The largest lattice rate at or below ``theta``."""
        return self.at(self.index_floor(theta))

    def ceil(self, theta: float) -> float:
        """The smallest lattice rate at or above ``theta``."""
        return self.at(self.index_ceil(theta))

    def between(self, lo: float, hi: float, guess: float) -> float | None:
        """The lattice rate nearest ``guess`` strictly between the lattice rates ``lo`` and ``hi``; None if none."""
        i_lo, i_hi = self.index_floor(lo), self.index_ceil(hi)
        if i_hi - i_lo < 2:
            return None
        i = min(max(int(round(guess / self.step)), i_lo + 1), i_hi - 1)
        return self.at(i)

    def mid(self, lo: float, hi: float) -> float | None:
        """The lattice midpoint of ``lo`` and ``hi`` (rounded down), strictly between them; None if none."""
        i_lo, i_hi = self.index_floor(lo), self.index_ceil(hi)
        if i_hi - i_lo < 2:
            return None
        return self.at((i_lo + i_hi) // 2)
