"""The mean-square and delay-dependent designs' rate search (docs/method.md §4.2).

An adapter of their ``attempt(theta)`` to the one lattice search
(:class:`maglevctl.domain.lattice.LatticeSearch`): every probe is a rate on the
fixed lattice ``i * tol``, chosen from the earlier verdicts alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from maglevctl.domain.errors import DesignError, InfeasibleError
from maglevctl.domain.lattice import LatticeSearch, RateLattice, Verdict

__all__ = ["RateSearch", "search_rate"]


@dataclass(frozen=True)
class RateSearch:
    """Outcome of :func:`search_rate`.

    Attributes
    ----------
    theta_max : float
        Largest lattice rate [1/s] an answer certified (by the caller's own check).
    best : object
        That answer (whatever ``attempt`` returned with it).
    n_solves : int
    trace : tuple of (theta asked, theta certified or -inf)
    """

    theta_max: float
    best: object
    n_solves: int
    trace: tuple[tuple[float, float], ...]


def search_rate(
    attempt: Callable[[float], tuple[float, object] | None],
    start: float,
    cap: float,
    tol: float,
    known: tuple[float, object] | None = None,
) -> RateSearch:
    """Largest certified decay rate: expand upward from ``start``, then bisect to ``tol``.

    ``attempt(theta)`` solves at ``theta`` and returns ``(theta_certified,
    answer)`` when its answer passes the caller's independent check (the
    rate it certifies, possibly above or below theta), else None.  The one
    lattice search (:class:`maglevctl.domain.lattice.LatticeSearch`) runs on
    the verdicts ``theta_certified >= theta``: a rejected start is the upper
    end, and plain stabilisation (0) is solved below it.  theta_max is the
    lattice floor of the largest rate an answer certified (at most the cap).

    ``known``: a rate [1/s] and an answer that the caller's independent check already certified (e.g.
    another design's gain): its lattice floor is the search's floor, taken as passing without a
    solve, so a rejected start bisects down to it instead of to 0, and theta_max is never below it.

    Raises
    ------
    InfeasibleError
        If nothing is certified at ``start`` nor at 0.
    """
    if not tol > 0:
        raise DesignError(f"tol must be > 0 [1/s], got {tol}")

    def verdict(theta: float) -> Verdict:
        got = attempt(float(theta))
        if got is None:
            return Verdict(False)
        return Verdict(bool(got[0] >= theta), float(got[0]), got[1])

    L = RateLattice(tol)
    search = LatticeSearch(verdict, L)
    if known is not None and math.isfinite(known[0]) and L.floor(known[0]) >= 0.0:
        search.best = (float(known[0]), known[1])
        found = search.bracket(start=start, floor=L.floor(known[0]), floor_known=True, cap=cap)
    else:
        found = search.bracket(start=start, floor=0.0, cap=cap)
    if found.lo is None or search.best is None:
        raise InfeasibleError(f"no certified answer at theta = {L.floor(start):.4g} 1/s nor at 0")
    trace = tuple((theta, cert) for theta, _passed, cert in search.trace)
    return RateSearch(min(L.floor(search.best[0]), L.floor(cap)), search.best[1], len(trace), trace)
