"""Delay policies of the remote level: gridded (any delay of the set) or buffered (every slave waits for d_max).

Gridded (the default)
    Each slave applies a new reference as soon as it arrives, d T0 after the
    period starts, d in the delay set D.  One gain must serve every lifted
    pair (A*(d), B*(d)): the gridded LMI of :mod:`maglevctl.remote.lmi`.

Buffered
    Each slave holds a packet that arrives early and applies it at the
    d_max-th T0 tick of the period, d_max = max D.  The delay is then
    constant and one lifted pair (A*(d_max), B*(d_max)) is designed and
    certified.  A packet that arrives after d_max is a *dropout*: it is
    discarded and the previous reference holds for the whole period.  With
    Psi = (chi, r_held) that period is

        chi+ = A0^N chi + (sum_{j<N} A0^j B0) r_held,   r_held+ = r_held,

    i.e. ``A_late = [[A0^N, B1(d) + B2(d)], [0, I]]`` (for any d, since
    B1(d) + B2(d) = sum_{j<N} A0^j B0) and ``B_late = 0``: the gain does not
    act in that period.  A_late has the eigenvalue 1 of the held reference,
    so no decay holds under arbitrary dropouts; the dropout mode is certified
    in the mean-square sense with its probability (``verify``'s late-packet
    check), i.i.d. with the on-time mode.

The remote side learns from the bus timing whether the previous packet was
late, exactly as it learns the previous delay in the gridded policy, so its
observer predicts with A_late after a late period.  The dropout mode is keyed
``N`` (the packet is applied no earlier than the next period) wherever modes
are keyed by delay.

This module also holds the one rate search the mean-square and the
delay-dependent designs share (:func:`search_rate`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from maglevctl.domain.errors import DesignError, InfeasibleError
from maglevctl.domain.lattice import RateLattice

Array = np.ndarray

__all__ = [
    "POLICIES",
    "OBJECTIVES",
    "CERTIFICATES",
    "late_pair",
    "late_pair_augmented",
    "late_key",
    "RateSearch",
    "search_rate",
]

#: Delay policies (spec ``network.policy``, ``design-remote --policy``).
POLICIES: tuple[str, ...] = ("gridded", "buffered")

#: Design objectives (``design-remote --objective``).
OBJECTIVES: tuple[str, ...] = ("worst-case", "mean-square")

#: Lyapunov certificates of a worst-case gridded design (``--certificate``).
CERTIFICATES: tuple[str, ...] = ("common", "delay-dependent")


def late_key(N: int) -> int:
    """Key of the dropout mode among delay-keyed modes: N (applied no earlier than the next period)."""
    return int(N)


def late_pair(A_star: Array, B_star: Array) -> tuple[Array, Array]:
    """The dropout mode (previous reference held for the whole period) from any lifted pair of the loop.

    Parameters
    ----------
    A_star, B_star : ndarray
        A lifted pair (A*(d), B*(d)) of :func:`maglevctl.remote.lifting.lift_dual_rate`,
        shapes (n_chi + n, n_chi + n) and (n_chi + n, n).

    Returns
    -------
    A_late : ndarray, shape (n_chi + n, n_chi + n)
        ``[[A0^N, B1(d) + B2(d)], [0, I]]``.
    B_late : ndarray, shape (n_chi + n, n)
        Zero: the reference computed for that period is never applied.
    """
    A_star = np.asarray(A_star, dtype=float)
    B_star = np.asarray(B_star, dtype=float)
    n_psi, n = B_star.shape
    n_chi = n_psi - n
    if A_star.shape != (n_psi, n_psi) or n_chi <= 0:
        raise DesignError(f"late_pair: A* {A_star.shape} and B* {B_star.shape} are not a lifted pair")
    A_late = np.zeros_like(A_star)
    A_late[:n_chi, :n_chi] = A_star[:n_chi, :n_chi]
    # B1(d) + B2(d) = sum_{j<N} A0^j B0 whatever d: the held reference over the whole period.
    A_late[:n_chi, n_chi:] = A_star[:n_chi, n_chi:] + B_star[:n_chi]
    A_late[n_chi:, n_chi:] = np.eye(n)
    return A_late, np.zeros_like(B_star)


def late_pair_augmented(A_star: Array, B_star: Array, C_s: Array | None) -> tuple[Array, Array]:
    """The dropout mode on the state the gain acts on: with integral action (C_s not None) the
    integrators still accumulate the measured outputs, ``s+ = s - C_s Psi``."""
    A_late, B_late = late_pair(A_star, B_star)
    if C_s is None:
        return A_late, B_late
    from maglevctl.remote.lifting import augment_integral

    return augment_integral(A_late, B_late, C_s)


# --------------------------------------------------------------------------
# The rate search shared by the mean-square and delay-dependent designs
# --------------------------------------------------------------------------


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


def probabilities_of(delays: Mapping[int, float] | None, ds: list[int]) -> dict[int, float]:
    """Probabilities for delays ``ds`` (uniform if None); checked to be a distribution."""
    if delays is None:
        return {d: 1.0 / len(ds) for d in ds}
    p = {int(d): float(delays[d]) for d in ds}
    if any(not np.isfinite(v) or v < 0 for v in p.values()) or abs(sum(p.values()) - 1.0) > 1e-6:
        raise DesignError(f"delay probabilities must be a distribution over {ds}, got {p}")
    return p


#: The dropout mode is designed for and checked at no less than this late-packet probability: the
#: rig's 1.5 million delay samples saw none beyond d_max, but a certificate that a single late packet
#: in a hundred breaks would be fragile; a spec's larger network.late_probability is used as given.
LATE_PROBABILITY_CHECKED_MIN = 0.01


def checked_late_probability(late_probability: float) -> float:
    """The late-packet probability the dropout mode is designed for and verified at."""
    return max(float(late_probability), LATE_PROBABILITY_CHECKED_MIN)


def buffered_pairs(A: Mapping[int, Array], B: Mapping[int, Array]) -> tuple[dict[int, Array], dict[int, Array]]:
    """The one pair of the buffered policy: the largest delay's."""
    d = max(A)
    return {d: A[d]}, {d: B[d]}


def stochastic_modes(A: Mapping[int, Array], B: Mapping[int, Array], probs: Mapping[int, float],
                     policy: str, late_probability: float, N: int,
                     A_late: Array | None = None, B_late: Array | None = None
                     ) -> tuple[dict[int, Array], dict[int, Array], dict[int, float]]:
    """The i.i.d. modes of the mean-square analysis: the delays with their probabilities (gridded), or
    the on-time pair at d_max and the dropout mode keyed N (buffered, with the checked late probability).

    ``A_late``, ``B_late``: the dropout mode on the gain's state (required for the buffered policy).
    """
    if policy != "buffered":
        ds = sorted(A)
        return dict(A), dict(B), probabilities_of(probs, ds)
    if A_late is None or B_late is None:
        raise DesignError("the buffered policy's mean-square modes need the dropout mode")
    d = max(A)
    p = checked_late_probability(late_probability)
    k = late_key(N)
    return {d: A[d], k: A_late}, {d: B[d], k: B_late}, {d: 1.0 - p, k: p}


def design_modes(r, A: Mapping[int, Array], B: Mapping[int, Array], A_star: Mapping[int, Array],
                 B_star: Mapping[int, Array], C_s: Array | None, spec
                 ) -> tuple[dict[int, Array], dict[int, Array], dict[int, float]]:
    """:func:`stochastic_modes` of design ``r`` (a RemoteController) on a lifted family: ``(A, B)`` the
    pairs on the gain's state, ``A_star``, ``B_star`` per delay on Psi (the dropout mode is built from
    d_max's under the buffered policy, with the integrators summing ``C_s`` Psi), the probabilities
    those of the spec's design grid (measured delays, or the bus model's)."""
    from maglevctl.network.grid import design_grid

    A_g = B_g = None
    if r.policy == "buffered":
        d = max(A_star)
        A_g, B_g = late_pair_augmented(A_star[d], B_star[d], C_s)
    grid = design_grid(spec)
    probs = dict(zip(grid.delays, grid.probabilities))
    return stochastic_modes(A, B, probs, r.policy, spec.network.late_probability, r.N, A_g, B_g)


@dataclass(frozen=True)
class PolicyChoice:
    """Delay policy, objective and certificate of one design (validated together)."""

    policy: str = "gridded"
    objective: str = "worst-case"
    certificate: str = "common"

    @property
    def label(self) -> str:
        cert = "" if self.certificate == "common" else f", {self.certificate} P"
        return f"{self.policy}, {self.objective}{cert}"


def resolve(spec, policy: str | None = None, objective: str | None = None,
            certificate: str | None = None) -> PolicyChoice:
    """The spec's choices overridden by the given ones; DesignError for unknown or incompatible ones."""
    pol = spec.network.policy if policy is None else policy
    obj = spec.remote_design.objective if objective is None else objective
    cert = spec.remote_design.certificate if certificate is None else certificate
    for name, value, allowed in (("policy", pol, POLICIES), ("objective", obj, OBJECTIVES),
                                 ("certificate", cert, CERTIFICATES)):
        if value not in allowed:
            raise DesignError(f"{name}: unknown {name} '{value}' (choose {', '.join(allowed)})")
    if cert == "delay-dependent" and (pol != "gridded" or obj != "worst-case"):
        raise DesignError("certificate: the delay-dependent certificate is for the gridded worst-case design "
                          "(the buffered policy has one delay; the mean-square design has its own certificate)")
    return PolicyChoice(pol, obj, cert)


@dataclass(frozen=True)
class LateModes:
    """The buffered policy's dropout mode: on Psi (stored, and the observer's model after a late
    period) and on the gain's state (with the integrators); empty for the gridded policy."""

    A_late: Array | None = None
    B_late: Array | None = None
    A_gain: Array | None = None
    B_gain: Array | None = None
    #: Extra observer modes for the Kalman design: {N: A_late} under the buffered policy.
    kalman_modes: dict = field(default_factory=dict)


def late_modes(fam, policy: str, integral: bool, N: int) -> LateModes:
    """The dropout mode of a lifted family (:class:`maglevctl.remote.family.LiftedFamily`) under ``policy``."""
    if policy != "buffered":
        return LateModes()
    d = max(fam.A_star)
    A_late, B_late = late_pair(fam.A_star[d], fam.B_star[d])
    C_s = (fam.integrator_map @ fam.C_star) if integral else None
    A_g, B_g = late_pair_augmented(fam.A_star[d], fam.B_star[d], C_s)
    return LateModes(A_late, B_late, A_g, B_g, {late_key(N): A_late})


@dataclass(frozen=True)
class WrittenGain:
    """The gain design-remote writes and what certifies it."""

    F: Array
    X: Array
    theta_max: float
    theta_used: float
    theta_certified: float
    n_solves: int
    solver: str | None
    X_delay: dict
    is_common: bool


def written_gain(choice: PolicyChoice, A: Mapping[int, Array], B: Mapping[int, Array], T: float, common,
                 probs: Mapping[int, float], spec, late: LateModes, opts) -> WrittenGain:
    """The common design's gain, or the mean-square / delay-dependent design started from its rate.

    ``common`` is the :class:`maglevctl.remote.lmi.CommonGainResult` of the same pairs: its theta_max
    is certified by the other two LMIs as well (they contain the common-X LMI), so their searches start
    there.
    """
    kw = dict(tol=opts.tolerance, backoff=opts.backoff, theta_design=opts.theta_design)
    if choice.objective == "mean-square":
        from maglevctl.remote.mean_square import design_mean_square_gain

        Am, Bm, pm = stochastic_modes(A, B, probs, choice.policy, spec.network.late_probability,
                                      spec.sampling.N, late.A_gain, late.B_gain)
        start = common.theta_max if choice.policy == "gridded" else 0.0
        ms = design_mean_square_gain(Am, Bm, pm, T, start=start, **kw)
        return WrittenGain(ms.F, ms.X, ms.theta_max, ms.theta_used, ms.theta_certified, ms.n_solves,
                           "CLARABEL (mean-square)", {}, False)
    if choice.certificate == "delay-dependent":
        from maglevctl.remote.delay_dependent import design_delay_dependent_gain

        dd = design_delay_dependent_gain(A, B, T, start=common.theta_max, **kw)
        # X holds the most probable delay's X_d (what a reader of the common-X layout finds there)
        main = max(dd.X, key=lambda d: probs.get(d, 0.0))
        return WrittenGain(dd.F, dd.X[main], dd.theta_max, dd.theta_used, dd.theta_certified, dd.n_solves,
                           "CLARABEL (delay-dependent)", dict(dd.X), False)
    return WrittenGain(common.F, common.X, common.theta_max, common.theta_used, common.theta_certified, 0,
                       None, {}, True)


def refine_single_pair(A: Mapping[int, Array], B: Mapping[int, Array], T: float, result, *, tol: float,
                       solver: str, backoff: float, theta_design: float | None):
    """The buffered design's rate: the common search's result raised by the single-delay bisection.

    Near its optimum the margin LMI's feasible set is thin and the interior-point answers are not
    monotone in theta (on the rig with the integrator a solve fails at 60 1/s and one at 61.5 certifies
    62.3), so the upward search from the open loop can stop short.  The bisection of the per-delay
    report (:func:`maglevctl.remote.lmi.best_decay_per_delay`: probe the cap, bisect down from it,
    every verified answer lifting the floor) is run from the search's rate; if it certifies more, that
    is theta_max, and a backoff-rate gain is re-solved at the new rate.
    """
    from dataclasses import replace as _replace

    from maglevctl.remote.family import per_delay_cap
    from maglevctl.remote.lmi import best_decay_per_delay, design_rate, solve_at

    (d,) = tuple(A)
    found = best_decay_per_delay(A, B, T, tol=tol, solver=solver, theta_floor=result.theta_max,
                                 theta_cap=per_delay_cap(result.theta_max, T), floor_gain=result.F)[d]
    if not found.theta_max > result.theta_max:
        return result
    out = _replace(result, theta_max=float(found.theta_max),
                   backoff=float(result.theta_used / found.theta_max))
    if theta_design is None:
        rate = design_rate(found.theta_max, backoff, None)
        got = solve_at(A, B, T, rate, solver)
        if got is not None:
            F, X, cert, _ = got
            out = _replace(out, F=F, X=X, theta_used=float(rate), theta_certified=float(cert),
                           backoff=float(backoff), lam=float(np.exp(-2 * rate * T)))
    return out
