"""The late-packet (dropout) mode and the i.i.d. modes of the lifted loop (docs/method.md §4.1, docs/policies.md).

Buffered policy: each slave holds a packet that arrives early and applies it
at the d_max-th T0 tick of the period.  A packet that arrives after d_max is a
*dropout*: it is discarded and the previous reference holds for the whole
period.  With Psi = (chi, r_held) that period is

    chi+ = A0^N chi + (sum_{j<N} A0^j B0) r_held,   r_held+ = r_held,

i.e. ``A_late = [[A0^N, B1(d) + B2(d)], [0, I]]`` (for any d, since
B1(d) + B2(d) = sum_{j<N} A0^j B0) and ``B_late = 0``: the gain does not act
in that period.  The dropout mode is keyed ``N`` (the packet is applied no
earlier than the next period) wherever modes are keyed by delay.

The mean-square analysis treats the modes as i.i.d.: the delays with their
probabilities (gridded), or the on-time pair at d_max and the dropout mode
(buffered).  Both design-remote and verify build these modes here, verify
from its own rebuilt lifted pairs (:mod:`maglevctl.certify.rebuild`); a test
checks the dropout mode of the rebuilt pairs against a step-by-step
simulation of a period with the reference held.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any

import numpy as np

from maglevctl.domain.design import RemoteController
from maglevctl.domain.errors import DesignError
from maglevctl.lifted.integrators import augment_integral
from maglevctl.network.grid import design_grid

Array = np.ndarray

__all__ = [
    "LATE_PROBABILITY_CHECKED_MIN",
    "late_key",
    "late_pair",
    "late_pair_augmented",
    "checked_late_probability",
    "probabilities_of",
    "buffered_pairs",
    "stochastic_modes",
    "design_modes",
    "restrict_family",
]


def late_key(N: int) -> int:
    """Key of the dropout mode among delay-keyed modes: N (applied no earlier than the next period)."""
    return int(N)


def late_pair(A_star: Array, B_star: Array) -> tuple[Array, Array]:
    """The dropout mode (previous reference held for the whole period) from any lifted pair of the loop.

    Parameters
    ----------
    A_star, B_star : ndarray
        A lifted pair (A*(d), B*(d)) of :func:`maglevctl.lifted.lifting.lift_dual_rate`,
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
    return augment_integral(A_late, B_late, C_s)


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
    A_g = B_g = None
    if r.policy == "buffered":
        d = max(A_star)
        A_g, B_g = late_pair_augmented(A_star[d], B_star[d], C_s)
    grid = design_grid(spec)
    probs = dict(zip(grid.delays, grid.probabilities))
    return stochastic_modes(A, B, probs, r.policy, spec.network.late_probability, r.N, A_g, B_g)


def restrict_family(fam: Any, r: RemoteController) -> tuple[Any, list[str]]:
    """A lifted family (rebuilt, :class:`maglevctl.certify.rebuild.SimulatedFamily`, or design-side,
    :class:`maglevctl.remote.family.LiftedFamily`) restricted to the design's delays: all of them
    (gridded) or d_max (buffered)."""
    if r.policy != "buffered":
        return fam, []
    d = max(fam.A_star)
    problems = [] if tuple(r.delays) == (d,) else [
        f"a buffered design must hold the largest delay {d} alone, it holds {list(r.delays)}"]

    def keep(m: Mapping[int, Array]) -> dict[int, Array]:
        return {k: v for k, v in m.items() if k == d}

    # per-delay maps of either family: rebuilt (G, H: voltage maps) or design-side (A_aug, B_aug)
    per_delay = {f.name for f in fields(fam)} & {"A_star", "B_star", "A_aug", "B_aug", "G", "H"}
    return replace(fam, **{name: keep(getattr(fam, name)) for name in per_delay}), problems
