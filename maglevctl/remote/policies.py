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

The modes themselves are built in :mod:`maglevctl.lifted.modes` (verify builds
them there too); this module chooses and combines them.

One design's choices are a :class:`DesignPlan` (:func:`design_plan`): its delay
policy (:class:`GriddedDelays`, :class:`BufferedDelays`: the pairs designed on,
the refinement after the common search, the per-delay limits, the dropout modes)
and its written gain (:class:`CommonWorstCase`, :class:`MeanSquare`,
:class:`DelayDependent`), the certified-gain scaffold
:func:`maglevctl.remote.stage.run_design_remote` runs step by step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from dataclasses import replace as _replace
from typing import ClassVar, Union

import numpy as np

from maglevctl.domain.errors import DesignError
from maglevctl.lifted.modes import buffered_pairs, late_key, late_pair, late_pair_augmented, stochastic_modes
from maglevctl.remote.delay_dependent import design_delay_dependent_gain
from maglevctl.remote.family import per_delay_cap
from maglevctl.remote.lmi import best_decay_per_delay, design_rate, solve_at
from maglevctl.remote.mean_square import design_mean_square_gain

Array = np.ndarray

__all__ = [
    "DesignPlan",
    "design_plan",
    "PolicyChoice",
    "resolve",
    "POLICIES",
    "OBJECTIVES",
    "CERTIFICATES",
    "late_pair",
    "late_pair_augmented",
    "late_key",
]

#: Delay policies (spec ``network.policy``, ``design-remote --policy``).
POLICIES: tuple[str, ...] = ("gridded", "buffered")

#: Design objectives (``design-remote --objective``).
OBJECTIVES: tuple[str, ...] = ("worst-case", "mean-square")

#: Lyapunov certificates of a worst-case gridded design (``--certificate``).
CERTIFICATES: tuple[str, ...] = ("common", "delay-dependent")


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
    late = float(spec.network.late_probability)
    if pol == "gridded" and late > 0:
        raise DesignError(f"network.late_probability: {late:g} of the packets arrive after the largest delay, "
                          "and the gridded policy does not model a packet later than the grid (it applies every "
                          "reference on arrival within the period); set network.policy: buffered (or --policy "
                          "buffered), whose dropout mode is designed and verified")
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


def refine_single_pair(A: Mapping[int, Array], B: Mapping[int, Array], T: float, result, *, tol: float,
                       solver: str, backoff: float, theta_design: float | None):
    """The buffered design's rate: the common search's result raised by the single-delay bisection.

    Near its optimum the margin LMI's feasible set is thin and the interior-point answers are not
    monotone in theta (on the rig with the integrator a solve fails at 60 1/s and one at 61.5 certifies
    62.3), so the upward search from the open loop can stop short.  The bisection of the per-delay
    report (:func:`maglevctl.remote.lmi.best_decay_per_delay`: probe the cap, bisect down from it
    on verdicts alone, report the lattice floor of the largest rate an answer certified) is run from
    the search's rate; if it certifies more, that is theta_max, and a backoff-rate gain is re-solved at
    the new rate.
    """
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


@dataclass(frozen=True)
class GriddedDelays:
    """The gridded policy: one gain for every lifted pair of the delay set."""

    name: ClassVar[str] = "gridded"
    #: Several pairs share the gain: the LMI's symmetric split and the per-delay limits
    #: (:func:`maglevctl.remote.family.per_delay_limits`) apply.
    per_delay: ClassVar[bool] = True

    def pairs(self, A: Mapping[int, Array], B: Mapping[int, Array]) -> tuple[Mapping[int, Array], Mapping[int, Array]]:
        """The pairs the gain is designed on: every delay's."""
        return A, B

    def refine(self, A: Mapping[int, Array], B: Mapping[int, Array], T: float, result, opts):
        """The common search's result as it is (its gridded search is the design)."""
        return result

    def late_modes(self, fam, integral: bool, N: int) -> LateModes:
        """No dropout mode: every packet is applied within the period."""
        return LateModes()

    def stochastic_modes(self, A: Mapping[int, Array], B: Mapping[int, Array], probs: Mapping[int, float], spec,
                         late: LateModes) -> tuple[dict[int, Array], dict[int, Array], dict[int, float]]:
        """The mean-square modes: the delays with their probabilities."""
        return stochastic_modes(A, B, probs, self.name, spec.network.late_probability, spec.sampling.N,
                                late.A_gain, late.B_gain)

    def mean_square_start(self, common) -> float:
        """The mean-square search's start: the common X covers every mode, so the common theta_max."""
        return common.theta_max

    def probabilities(self, probs: Mapping[int, float], kept) -> tuple[float, ...]:
        """The stored probabilities of the design's delays: the grid's."""
        return tuple(probs[d] for d in kept)

    def late_probability(self, spec) -> float:
        """The stored late-packet probability: none (refused by :func:`resolve` when the spec has one)."""
        return 0.0


@dataclass(frozen=True)
class BufferedDelays:
    """The buffered policy: one pair, d_max's, and the dropout mode of a late packet."""

    name: ClassVar[str] = "buffered"
    #: One pair: no symmetric split and no per-delay limits.
    per_delay: ClassVar[bool] = False

    def pairs(self, A: Mapping[int, Array], B: Mapping[int, Array]) -> tuple[dict[int, Array], dict[int, Array]]:
        """The pair the gain is designed on: the largest delay's (:func:`maglevctl.lifted.modes.buffered_pairs`)."""
        return buffered_pairs(A, B)

    def refine(self, A: Mapping[int, Array], B: Mapping[int, Array], T: float, result, opts):
        """The common search's rate raised by the single-pair bisection (:func:`refine_single_pair`)."""
        return refine_single_pair(A, B, T, result, tol=opts.tolerance, solver=result.solver,
                                  backoff=opts.backoff, theta_design=opts.theta_design)

    def late_modes(self, fam, integral: bool, N: int) -> LateModes:
        """The dropout mode of a lifted family (:class:`maglevctl.remote.family.LiftedFamily`)."""
        d = max(fam.A_star)
        A_late, B_late = late_pair(fam.A_star[d], fam.B_star[d])
        C_s = (fam.integrator_map @ fam.C_star) if integral else None
        A_g, B_g = late_pair_augmented(fam.A_star[d], fam.B_star[d], C_s)
        return LateModes(A_late, B_late, A_g, B_g, {late_key(N): A_late})

    def stochastic_modes(self, A: Mapping[int, Array], B: Mapping[int, Array], probs: Mapping[int, float], spec,
                         late: LateModes) -> tuple[dict[int, Array], dict[int, Array], dict[int, float]]:
        """The mean-square modes: on time at d_max and the dropout mode (the checked late probability)."""
        return stochastic_modes(A, B, probs, self.name, spec.network.late_probability, spec.sampling.N,
                                late.A_gain, late.B_gain)

    def mean_square_start(self, common) -> float:
        """The mean-square search's start: 0, the common X does not cover the dropout mode."""
        return 0.0

    def probabilities(self, probs: Mapping[int, float], kept) -> tuple[float, ...]:
        """The stored probability of the one delay: 1 (the dropouts are stored apart)."""
        return (1.0,)

    def late_probability(self, spec) -> float:
        """The stored late-packet probability: the spec's."""
        return spec.network.late_probability


DelayPolicy = Union[GriddedDelays, BufferedDelays]


def _search_kw(opts) -> dict:
    """The rate options the objective's own searches share."""
    return dict(tol=opts.tolerance, backoff=opts.backoff, theta_design=opts.theta_design)


@dataclass(frozen=True)
class CommonWorstCase:
    """The worst-case common-X gain: the common search's (or the deployable search's) is written."""

    #: The deployable requirements shape this gain (docs/remote-design.md).
    deployable: ClassVar[bool] = True

    def written(self, delays: DelayPolicy, A: Mapping[int, Array], B: Mapping[int, Array], T: float, common,
                probs: Mapping[int, float], spec, late: LateModes, opts) -> WrittenGain:
        """The common design's gain as it is."""
        return WrittenGain(common.F, common.X, common.theta_max, common.theta_used, common.theta_certified, 0,
                           None, {}, True)


@dataclass(frozen=True)
class MeanSquare:
    """The mean-square gain of the policy's i.i.d. modes (:mod:`maglevctl.remote.mean_square`)."""

    #: A decay-rate design (docs/policies.md): no deployable search.
    deployable: ClassVar[bool] = False

    def written(self, delays: DelayPolicy, A: Mapping[int, Array], B: Mapping[int, Array], T: float, common,
                probs: Mapping[int, float], spec, late: LateModes, opts) -> WrittenGain:
        """The mean-square design started from the common design's rate where its X covers the modes."""
        Am, Bm, pm = delays.stochastic_modes(A, B, probs, spec, late)
        # The common design's certificates (the one at its theta_max and the written gain's) may prove a
        # mean-square rate of these modes too (they do for the gridded modes, which the common X covers):
        # checked, not assumed, the larger is the search's floor.
        floors = [g for g in (common.best, (common.F, common.X)) if g is not None]
        ms = design_mean_square_gain(Am, Bm, pm, T, start=delays.mean_square_start(common), floor_gains=floors,
                                     **_search_kw(opts))
        return WrittenGain(ms.F, ms.X, ms.theta_max, ms.theta_used, ms.theta_certified, ms.n_solves,
                           "CLARABEL (mean-square)", {}, False)


@dataclass(frozen=True)
class DelayDependent:
    """The gridded worst-case gain with one X_d per delay (:mod:`maglevctl.remote.delay_dependent`)."""

    #: A decay-rate design (docs/policies.md): no deployable search.
    deployable: ClassVar[bool] = False

    def written(self, delays: DelayPolicy, A: Mapping[int, Array], B: Mapping[int, Array], T: float, common,
                probs: Mapping[int, float], spec, late: LateModes, opts) -> WrittenGain:
        """The delay-dependent design started from the common design's rate (its LMI contains the common-X one)."""
        dd = design_delay_dependent_gain(A, B, T, start=common.theta_max, **_search_kw(opts))
        # X holds the most probable delay's X_d (what a reader of the common-X layout finds there)
        main = max(dd.X, key=lambda d: probs.get(d, 0.0))
        return WrittenGain(dd.F, dd.X[main], dd.theta_max, dd.theta_used, dd.theta_certified, dd.n_solves,
                           "CLARABEL (delay-dependent)", dict(dd.X), False)


GainObjective = Union[CommonWorstCase, MeanSquare, DelayDependent]


@dataclass(frozen=True)
class DesignPlan:
    """One design's delay policy and written gain: what :func:`maglevctl.remote.stage.run_design_remote` asks.

    ``choice`` is the validated :class:`PolicyChoice`; ``delays`` decides the pairs, the refinement
    after the common search, the per-delay limits and the dropout modes; ``gain`` the gain written
    from the common search's result.
    """

    choice: PolicyChoice
    delays: DelayPolicy
    gain: GainObjective
    #: The LMI is split by the plant's symmetry (``remote_design.symmetry``, and several pairs).
    symmetric_split: bool = False
    #: The deployable search writes the gain (``remote_design.deployable``, no theta_design, and a
    #: worst-case common-X gain: of either policy, buffered on the d_max pair).
    deployable: bool = False

    def written_gain(self, A: Mapping[int, Array], B: Mapping[int, Array], T: float, common,
                     probs: Mapping[int, float], spec, late: LateModes, opts) -> WrittenGain:
        """The gain the objective writes from ``common``, the :class:`maglevctl.remote.lmi.CommonGainResult`
        of the same pairs (its theta_max is certified by the other objectives' LMIs as well: they contain
        the common-X LMI, so their searches start there)."""
        return self.gain.written(self.delays, A, B, T, common, probs, spec, late, opts)


_DELAY_POLICIES: dict[str, DelayPolicy] = {"gridded": GriddedDelays(), "buffered": BufferedDelays()}


def design_plan(spec, policy: str | None = None, objective: str | None = None,
                certificate: str | None = None) -> DesignPlan:
    """The :class:`DesignPlan` of the spec's choices overridden by the given ones (validated by :func:`resolve`)."""
    choice = resolve(spec, policy, objective, certificate)
    if choice.objective == "mean-square":
        gain: GainObjective = MeanSquare()
    elif choice.certificate == "delay-dependent":
        gain = DelayDependent()
    else:
        gain = CommonWorstCase()
    delays = _DELAY_POLICIES[choice.policy]
    opts = spec.remote_design
    return DesignPlan(choice, delays, gain, symmetric_split=bool(opts.symmetry) and delays.per_delay,
                      deployable=bool(opts.deployable and opts.theta_design is None and gain.deployable))
