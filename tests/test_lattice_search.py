"""The one lattice rate search (maglevctl.domain.lattice.LatticeSearch, docs/method.md §4.2).

The expected values come from synthetic feasibility oracles with a known
threshold, not from the search: a rate passes iff it lies below the threshold,
so the right answer is the pair of lattice neighbours around it, found here by
integer arithmetic on the lattice index (``floor(threshold / step)``).  The
oracles also "certify" rates beyond the one asked, as a solver's answer does;
perturbing those extras by a rounding-sized (or any) amount must not change a
single probe, since only verdicts move the bracket.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglevctl.domain.lattice import LatticeSearch, RateLattice, Verdict

#: A rate is a lattice point if ``theta / step`` is within this of an integer (i * step is exact to
#: ~1e-15 relative for the indices used here).
ON_LATTICE = 1e-9


def oracle(threshold: float, extra=lambda theta: 0.0):
    """Passes iff theta < threshold; certifies a rate below the threshold (theta plus ``extra``, capped)."""

    def verdict(theta: float) -> Verdict:
        cert = min(theta + extra(theta), threshold * (1 - 1e-12)) if theta < threshold else threshold - 0.3
        return Verdict(theta < threshold, cert, ("answer at", theta))

    return verdict


def neighbours(threshold: float, step: float) -> tuple[float, float]:
    """The lattice rates just below and at-or-above an off-lattice threshold, by integer arithmetic."""
    i = math.floor(threshold / step)
    return i * step, (i + 1) * step


def on_lattice(theta: float, step: float) -> bool:
    return abs(theta / step - round(theta / step)) < ON_LATTICE


@pytest.mark.parametrize("threshold", [math.pi * 10, 46.83, 0.47, 199.95, math.e])
@pytest.mark.parametrize("step", [0.1, 2.34 / 8])
def test_bisection_returns_the_lattice_bracket_around_the_threshold(threshold, step):
    search = LatticeSearch(oracle(threshold), RateLattice(step))
    found = search.bracket(floor=0.0, hi=200.0, cap=200.0)
    lo, hi = neighbours(threshold, step)
    assert found.lo == pytest.approx(lo, abs=1e-12)
    assert found.hi == pytest.approx(hi, abs=1e-12)
    assert found.at_lo == ("answer at", found.lo)
    assert all(on_lattice(theta, step) for theta, _, _ in search.trace)
    # bisection: about log2 of the lattice points in [0, 200], plus the floor's probe
    assert len(search.trace) <= math.ceil(math.log2(200.0 / step)) + 2


@pytest.mark.parametrize("start, first_step, climb", [
    # from a lower end of at most ten steps (1.0 1/s): jumps of first_step, doubling: 0.5 + 0.7, + 1.4, ...
    (0.5, 0.7, [0.5, 1.2, 2.6, 5.4, 11.0, 22.2, 44.6]),
    # from a larger one the jump is the lower end itself: doubling the rate
    (2.0, 0.7, [2.0, 4.0, 8.0, 16.0, 32.0]),
])
def test_expansion_doubles_from_the_start_then_bisects(start, first_step, climb):
    threshold, step = math.pi * 10, 0.1
    search = LatticeSearch(oracle(threshold), RateLattice(step))
    found = search.bracket(start=start, floor=0.0, cap=1000.0, first_step=first_step)
    lo, hi = neighbours(threshold, step)
    assert (found.lo, found.hi) == (pytest.approx(lo, abs=1e-12), pytest.approx(hi, abs=1e-12))
    probes = [theta for theta, _, _ in search.trace]
    assert probes[: len(climb)] == pytest.approx(climb, abs=1e-12)
    assert all(on_lattice(theta, step) for theta in probes)


def test_certified_extras_never_change_the_probes():
    """The same rates are probed whatever the answers certify beyond the rate asked (rounding noise, or
    a solver that certifies far more): only the verdicts choose the next probe."""
    threshold, step = 46.83, 0.1
    rng = np.random.default_rng(7)
    plain = LatticeSearch(oracle(threshold), RateLattice(step))
    plain.bracket(floor=0.0, hi=200.0, cap=200.0)
    noisy = LatticeSearch(oracle(threshold, lambda th: float(rng.uniform(0, 1e-9)) * th), RateLattice(step))
    noisy.bracket(floor=0.0, hi=200.0, cap=200.0)
    generous = LatticeSearch(oracle(threshold, lambda th: 5.0), RateLattice(step))
    generous.bracket(floor=0.0, hi=200.0, cap=200.0)
    probes = [theta for theta, _, _ in plain.trace]
    assert [theta for theta, _, _ in noisy.trace] == probes
    assert [theta for theta, _, _ in generous.trace] == probes
    # ... and what they certify is recorded for the caller: the largest certified rate and its answer
    assert generous.best[0] == pytest.approx(threshold * (1 - 1e-12))
    assert plain.best[0] == pytest.approx(neighbours(threshold, step)[0], abs=1e-12)


def test_a_rejected_start_bounds_the_bracket_or_is_only_a_hint():
    threshold, step = 12.34, 0.1
    # start above the threshold: rejected, so it is the upper end; the floor is solved and bisected up
    bounded = LatticeSearch(oracle(threshold), RateLattice(step))
    found = bounded.bracket(start=50.0, floor=0.0, cap=200.0)
    assert [theta for theta, _, _ in bounded.trace][:2] == [50.0, 0.0]
    assert found.lo == pytest.approx(12.3, abs=1e-12) and found.hi == pytest.approx(12.4, abs=1e-12)
    # as a hint only: the search climbs from the floor as if there had been no start
    hint = LatticeSearch(oracle(threshold), RateLattice(step))
    found = hint.bracket(start=50.0, floor=0.0, cap=200.0, start_bounds=False, first_step=1.0)
    assert found.lo == pytest.approx(12.3, abs=1e-12) and found.hi == pytest.approx(12.4, abs=1e-12)
    assert [theta for theta, _, _ in hint.trace][:4] == pytest.approx([50.0, 0.0, 1.0, 3.0])  # jumps 1, then 2


def test_a_known_floor_costs_no_probe_and_width_stops_early():
    threshold, step, width = 61.7, 0.25, 2.0
    search = LatticeSearch(oracle(threshold), RateLattice(step))
    found = search.bracket(start=100.0, floor=40.0, floor_known=True, cap=100.0, width=width)
    assert 40.0 not in [theta for theta, _, _ in search.trace]
    assert found.hi - found.lo <= width and found.lo < threshold <= found.hi
    assert on_lattice(found.lo, step) and on_lattice(found.hi, step)


def test_nothing_passes_and_the_cap():
    never = LatticeSearch(lambda theta: Verdict(False), RateLattice(0.1))
    found = never.bracket(start=5.0, floor=0.0, cap=10.0)
    assert found.lo is None and never.best is None and len(never.trace) == 2
    always = LatticeSearch(lambda theta: Verdict(True, theta, theta), RateLattice(0.1))
    found = always.bracket(floor=0.0, cap=123.456)
    assert found.lo == found.hi == pytest.approx(123.4, abs=1e-12)
    assert max(theta for theta, _, _ in always.trace) == pytest.approx(123.4, abs=1e-12)


def test_ahead_names_both_successors_of_each_bisection_probe():
    """The look-ahead hook is told, before each bisection probe, the probe that follows it if it passes and
    if it is rejected; the probe that does follow is always one of the two (and the hook changes none)."""
    threshold, step, width = 33.3, 0.125, 2.0
    told = []
    search = LatticeSearch(oracle(threshold), RateLattice(step))
    search.bracket(floor=0.0, floor_known=True, hi=100.0, cap=100.0, width=width,
                   ahead=lambda mid, if_passes, if_fails: told.append((mid, if_passes, if_fails)))
    plain = LatticeSearch(oracle(threshold), RateLattice(step))
    plain.bracket(floor=0.0, floor_known=True, hi=100.0, cap=100.0, width=width)
    assert search.trace == plain.trace
    probes = [theta for theta, _, _ in search.trace]
    assert [mid for mid, _, _ in told] == probes
    for (mid, if_passes, if_fails), (theta, passed, _), nxt in zip(told, search.trace, probes[1:] + [None]):
        assert nxt == (if_passes if passed else if_fails)
    # the first bisection of [0, 100] on the 1/8 lattice: 50, then 75 if it passes or 25 if not
    assert told[0] == (50.0, 75.0, 25.0)


def test_search_rate_never_returns_less_than_a_known_certified_rate():
    """search_rate's ``known`` (a rate another design's gain was checked to certify) is the floor: with
    a solver that certifies nothing the result is that rate's lattice floor and its answer; with one that
    passes below 5 1/s (certifying the rate asked), a rejected start at 6 bisects down to the known
    floor, not to 0, and ends on the lattice step below 5."""
    from maglevctl.remote.rate_search import search_rate

    asked: list[float] = []

    def nothing(theta):
        asked.append(theta)
        return None

    got = search_rate(nothing, start=6.0, cap=50.0, tol=0.1, known=(3.14, "the other gain"))
    assert got.theta_max == pytest.approx(3.1) and got.best == "the other gain"
    assert asked and all(t >= 3.1 for t in asked)  # never below the known floor

    asked.clear()

    def below_five(theta):
        asked.append(theta)
        return (theta, f"gain at {theta:g}") if theta < 5.0 else None

    got = search_rate(below_five, start=6.0, cap=50.0, tol=0.1, known=(3.14, "the other gain"))
    assert got.theta_max == pytest.approx(4.9) and got.best == "gain at 4.9"
    assert min(asked) > 3.1 and asked[0] == pytest.approx(6.0)
    without = search_rate(below_five, start=6.0, cap=50.0, tol=0.1)
    assert without.theta_max == pytest.approx(4.9)  # the same answer, from the 0 floor
