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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Bracket", "LatticeSearch", "RateLattice", "Verdict"]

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


@dataclass(frozen=True)
class Verdict:
    """What one probe of a rate search says.

    Attributes
    ----------
    passed : bool
        Whether the answer at the rate asked passed the caller's independent check there: the only
        thing that moves the bracket.
    certified : float
        The rate [1/s] the answer certifies by that check (possibly above or below the rate asked;
        -inf if nothing was certified).  Recorded for the caller, never used to choose a probe.
    answer : object
        The answer itself (e.g. the gain and its certificate), or None if there is none to keep.
    """

    passed: bool
    certified: float = float("-inf")
    answer: Any = None


@dataclass(frozen=True)
class Bracket:
    """Where :meth:`LatticeSearch.bracket` stopped.

    Attributes
    ----------
    lo : float or None
        Largest lattice rate [1/s] known to pass (a passed probe, or the floor given as known);
        None if neither the start nor the floor passed.
    hi : float or None
        Smallest lattice rate [1/s] that was rejected (``lo`` itself when the search stopped at the
        cap; None when ``lo`` is).
    at_lo : object
        The answer of the probe that passed at ``lo`` (None if ``lo`` was the known floor).
    """

    lo: float | None
    hi: float | None
    at_lo: Any = None


class LatticeSearch:
    """The one rate search (docs/method.md §4.2): doubling, then bisection, on a :class:`RateLattice`.

    ``verdict(theta)`` solves at the lattice rate ``theta`` and returns a :class:`Verdict`.  The
    bracket moves on verdicts alone -- a passed rate raises the lower end, a rejected one lowers the
    upper end -- so which rate is probed next never depends on a solver's continuous output, and a
    rounding difference between two machines changes the probes only where a verdict itself sits at
    the boundary.  What the answers certify (often more than the rate asked, and also from rejected
    answers) is recorded in :attr:`best` for the caller.

    Attributes
    ----------
    lattice : RateLattice
    best : (float, object) or None
        The largest finite rate any answer certified, and that answer (the first one, on a tie).
    trace : list of (theta, passed, certified)
        Every probe, in order (:meth:`probe` calls made by the caller included).
    """

    def __init__(self, verdict: Callable[[float], Verdict], lattice: RateLattice) -> None:
        self._verdict = verdict
        self.lattice = lattice
        self.best: tuple[float, Any] | None = None
        self.trace: list[tuple[float, bool, float]] = []

    def probe(self, theta: float) -> Verdict:
        """One probe at ``theta`` (a lattice rate inside the search; any rate for the caller's own re-solve)."""
        v = self._verdict(float(theta))
        cert = float(v.certified)
        self.trace.append((float(theta), bool(v.passed), cert))
        if v.answer is not None and math.isfinite(cert) and (self.best is None or cert > self.best[0]):
            self.best = (cert, v.answer)
        return v

    def bracket(
        self,
        *,
        cap: float,
        start: float | None = None,
        floor: float | None = None,
        floor_known: bool = False,
        hi: float | None = None,
        first_step: float | None = None,
        width: float | None = None,
        start_bounds: bool = True,
        ahead: Callable[[float, float | None, float | None], None] | None = None,
    ) -> Bracket:
        """Bracket the largest passing lattice rate in [floor, cap].

        Parameters
        ----------
        cap : float
            No rate above the lattice floor of ``cap`` [1/s] is probed; reaching it ends the search.
        start : float, optional
            Probed first (rounded down to the lattice; ignored at or below the floor).
        floor : float, optional
            Probed if there is no start or it is rejected (rounded down to the lattice).
        floor_known : bool
            The floor is known to pass (e.g. certified by another design): it costs no probe.
        hi : float, optional
            A rate taken as rejected without a probe (rounded up to the lattice); None: expand upward.
        first_step : float, optional
            The first upward jump [1/s] from a lower end of at most ten lattice steps (default ten
            steps); from a larger lower end the jump is the lower end itself.  Each passed jump doubles.
        width : float, optional
            Stop bisecting once ``hi - lo <= width`` [1/s]; default: once lo and hi are neighbours.
        start_bounds : bool
            A rejected start is the upper end of the bracket (default); False: it was only a hint, and
            the search climbs from the floor as if there had been none.
        ahead : callable, optional
            Called before each bisection probe with its rate and the bisection's next probe if it
            passes and if it is rejected (None where the bisection would stop): for a caller that
            solves the next probe side by side with this one.  It changes no probe.

        Returns
        -------
        Bracket
        """
        L = self.lattice
        cap = L.floor(cap)
        floor_ = None if floor is None else L.floor(floor)
        if start is not None:
            start = L.floor(start)
            if floor_ is not None and start <= floor_:
                start = None
        lo: float | None = None
        at_lo: Any = None
        upper: float | None = None
        if start is not None:
            v = self.probe(start)
            if v.passed:
                lo, at_lo = start, v.answer
            elif start_bounds:
                upper = start
        if lo is None and floor_ is not None:
            if floor_known:
                lo = floor_
            else:
                v = self.probe(floor_)
                if v.passed:
                    lo, at_lo = floor_, v.answer
        if lo is None:
            return Bracket(None, None)
        if hi is not None:
            upper = L.ceil(hi) if upper is None else min(upper, L.ceil(hi))
            if upper <= lo:
                return Bracket(lo, upper, at_lo)
        # From a positive lower end, double it; from ~0, jump by first_step.
        ten = 10.0 * L.step
        step = lo if lo > ten else (ten if first_step is None else float(first_step))
        while upper is None:  # expand until a probe is rejected or the cap
            if lo >= cap:
                return Bracket(lo, lo, at_lo)
            trial = min(L.ceil(lo + step), cap)
            trial = max(trial, L.at(L.index_floor(lo) + 1))
            v = self.probe(trial)
            if v.passed:
                lo, at_lo = trial, v.answer
                step *= 2.0
            else:
                upper = trial
        while width is None or upper - lo > width:
            mid = L.mid(lo, upper)
            if mid is None:  # lo and upper are neighbours on the lattice
                break
            if ahead is not None:
                ahead(mid, self._next(mid, upper, width), self._next(lo, mid, width))
            v = self.probe(mid)
            if v.passed:
                lo, at_lo = mid, v.answer
            else:
                upper = mid
        return Bracket(lo, upper, at_lo)

    def _next(self, lo: float, hi: float, width: float | None) -> float | None:
        """The bisection's probe on (lo, hi), or None if it stops there."""
        if width is not None and not hi - lo > width:
            return None
        return self.lattice.mid(lo, hi)
