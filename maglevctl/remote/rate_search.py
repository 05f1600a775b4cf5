"""The one rate search of the mean-square and delay-dependent designs (docs/method.md §4.2).

Every probe is a rate on the fixed lattice ``i * tol`` (:class:`maglevctl.domain.lattice.RateLattice`):
the same rates are tried on every machine.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from maglevctl.domain.errors import DesignError, InfeasibleError
from maglevctl.domain.lattice import RateLattice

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
) -> RateSearch:
    """Largest certified decay rate: expand upward from ``start``, then bisect to ``tol``.

    ``attempt(theta)`` solves at ``theta`` and returns ``(theta_certified,
    answer)`` when its answer passes the caller's independent check (the
    rate it certifies, possibly above theta), else None.  Every certified
    answer raises the lower bound to its certified rate, as in the common
    design's search.

    Raises
    ------
    InfeasibleError
        If nothing is certified at ``start``.
    """
    if not tol > 0:
        raise DesignError(f"tol must be > 0 [1/s], got {tol}")
    trace: list[tuple[float, float]] = []
    best: tuple[float, object] | None = None

    def run(theta: float) -> bool:
        nonlocal best
        got = attempt(float(theta))
        trace.append((float(theta), float("-inf") if got is None else float(got[0])))
        if got is None or not got[0] >= theta:
            if got is not None and (best is None or got[0] > best[0]):
                best = (float(got[0]), got[1])
            return False
        if best is None or got[0] > best[0]:
            best = (float(got[0]), got[1])
        return True

    # Every probe is a lattice rate i * tol (docs/method.md §4.2): the same rates on every machine.
    L = RateLattice(tol)
    start, cap = L.floor(start), L.floor(cap)
    hi = None
    if not run(start):
        # The start was not reached (a less accurate solver than the one that found it): bisect below
        # it from the best answer so far, or from plain stabilisation.
        hi = start
        if best is None and (start <= 0 or not run(0.0)):
            raise InfeasibleError(f"no certified answer at theta = {start:.4g} 1/s nor at 0")
    lo = L.floor(max(0.0 if hi is not None else start, best[0]))
    step = max(lo, 10.0 * tol)
    while hi is None:
        if lo >= cap:
            return RateSearch(min(L.floor(best[0]), cap), best[1], len(trace), tuple(trace))
        trial = min(L.ceil(lo + step), cap)
        if run(trial):
            lo = max(trial, L.floor(best[0]))
            step *= 2.0
        else:
            hi = trial
    while (mid := L.mid(lo, hi)) is not None:
        if run(mid):
            lo = max(mid, L.floor(best[0]))
        else:
            hi = mid
    return RateSearch(L.floor(best[0]), best[1], len(trace), tuple(trace))
