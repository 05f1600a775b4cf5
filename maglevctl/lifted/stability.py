"""Stability mathematics of a family of closed loops, shared by design-remote and verify.

Pure numerical linear algebra on given matrices (nothing here designs or
rebuilds a model): the floating-point Lyapunov check with exact power-of-two
scaling, the P-norm bound of switching products (an upper bound of the joint
spectral radius), switching stability under arbitrary delay switching, and
mean-square stability of i.i.d. switching.  verify's exact (rational) checks
and its own-P searches are in :mod:`maglevctl.certify.checks`; design-remote
uses these functions to judge its scenario plants.

Conventions as in :mod:`maglevctl.certify.checks`: ``Acls`` maps a delay to a
square closed-loop matrix, ``lam`` is a per-period Lyapunov decrease factor.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from maglevctl.domain.checks import CheckResult
from maglevctl.domain.errors import ArgumentError, MaglevError
from maglevctl.domain.linalg import pow2, spectral_radius

Array = np.ndarray

__all__ = [
    "FLOAT_LYAPUNOV_MARGIN",
    "PRODUCT_NORM_MARGIN",
    "PRODUCT_LENGTHS",
    "spectral_radius",
    "lyapunov_check_float",
    "product_norm_bound",
    "SwitchingStability",
    "switching_stability",
    "mean_square_stability",
]

#: Relative margin of the floating-point Lyapunov check: the smallest
#: eigenvalue of ``P`` and of ``lam P - Acl' P Acl`` (after exact power-of-two
#: Jacobi scaling) must exceed this times ``||P||_2``.  Reason: the computed
#: eigenvalues of a symmetric matrix carry an absolute error of order
#: ``n eps ||M||`` and forming ``Acl' P Acl`` adds ``n eps ||Acl||^2 ||P||``;
#: with ``n <= ~100`` and scaled ``||Acl|| <= ~10`` that is below ``1e-11``, so
#: ``1e-9`` leaves two decades of headroom while still accepting designs whose
#: LMI was solved to the usual interior-point accuracy (~1e-8).
FLOAT_LYAPUNOV_MARGIN = 1e-9

#: Safety factor applied to the a-priori rounding bound ``n eps (lam + ||Acl||^2) ||P||``
#: of the float check; the bound is a first-order estimate, the factor covers
#: the constants dropped from it.
ROUNDING_BOUND_FACTOR = 10.0

#: A probability vector must sum to one within this: probabilities read from
#: a spec with a few decimal digits (8.21 %, 72.3 %, 19.49 %) sum to one only
#: to ~1e-12 in binary.
PROBABILITY_SUM_TOLERANCE = 1e-9

#: Largest state dimension for which mean-square stability uses the dense
#: ``n^2 x n^2`` Kronecker matrix.  Dense ``eigvals`` costs ``O(n^6)``: 3 s at
#: n = 21 and 7.5 s at n = 24 on the shared 2-core machine, against 0.03 s for
#: ARPACK at n = 66, so only tiny systems (100 x 100 Kronecker) go dense.
MSS_DENSE_MAX_DIM = 10

#: Krylov subspace size for ARPACK in the mean-square check, and the larger
#: one of the single retry when ARPACK does not converge.
MSS_ARPACK_NCV = (20, 60)

#: Relative tolerance requested from ARPACK for the dominant eigenvalue in the
#: mean-square check; the verdict compares ``rho`` with 1, so 1e-10 is far
#: below any margin that matters.
MSS_ARPACK_TOL = 1e-10


# --------------------------------------------------------------------------
# helpers


def square_family(Acls: Mapping[int, np.ndarray]) -> dict[int, np.ndarray]:
    if len(Acls) == 0:
        raise ArgumentError("no closed-loop matrices given")
    out: dict[int, np.ndarray] = {}
    n: int | None = None
    for d in sorted(Acls):
        A = np.asarray(Acls[d], dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ArgumentError(f"Acl({d}) must be square, got shape {A.shape}")
        if n is None:
            n = A.shape[0]
        elif A.shape[0] != n:
            raise ArgumentError(f"Acl({d}) is {A.shape[0]}x{A.shape[0]}, expected {n}x{n}")
        if not np.all(np.isfinite(A)):
            raise ArgumentError(f"Acl({d}) has non-finite entries")
        out[int(d)] = A
    return out


def check_P(P: np.ndarray, n: int) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.shape != (n, n):
        raise ArgumentError(f"P must be {n}x{n}, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ArgumentError("P has non-finite entries")
    return P


def check_result(*, passed: bool, method: str, tolerances: Mapping[str, float] | None = None, **numbers: object) -> CheckResult:
    """A :class:`CheckResult` from keyword numbers (what every check below returns)."""
    return CheckResult(passed=bool(passed), method=method, tolerances=dict(tolerances or {}), numbers=numbers)


def sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def p_norm(A: np.ndarray, P: np.ndarray) -> float:
    """``||A||_P = sqrt(lambda_max(A' P A, P))`` (generalised symmetric eigenproblem)."""
    w = sla.eigh(sym(A.T @ P @ A), sym(P), eigvals_only=True)
    return float(np.sqrt(max(w[-1], 0.0)))


#: A product-norm certificate (:func:`product_norm_bound`) must stay this far below 1 (relative):
#: a 2-norm of a ~20 x 20 matrix is accurate to ~1e-15, so 1e-9 is rounding with room.
PRODUCT_NORM_MARGIN = 1e-9


def product_norm_bound(Acls: Mapping[int, np.ndarray], P: np.ndarray, length: int) -> float:
    """``max_W ||W||_P^(1/length)`` over every product ``W`` of ``length`` members (an upper JSR bound).

    Below 1, every switching sequence converges: an infinite product is a
    product of length-``length`` blocks, each contracting the ``P``-norm by
    this factor (to the power ``length``), times a bounded remainder.  It
    certifies stability under arbitrary switching where ``P`` itself does not
    decrease on every member (``length = 1``).  ``||W||_P = ||L' W L^-T||_2``
    with ``P = L L'``.
    """
    mats = [np.asarray(A, dtype=np.float64) for _, A in sorted(Acls.items())]
    L = np.linalg.cholesky(sym(P))
    tr = np.stack([sla.solve_triangular(L, (L.T @ A).T, lower=True).T for A in mats])  # L' A L^-T
    level = tr
    for _ in range(length - 1):
        # every member times every product so far, as one stack (p^k matrices at length k)
        level = np.matmul(tr[None, :], level[:, None]).reshape(-1, *tr.shape[1:])
    # one batched SVD for the whole level instead of a 2-norm call per product
    return float(np.max(np.linalg.svd(level, compute_uv=False)[:, 0])) ** (1.0 / length)


# --------------------------------------------------------------------------
# checks


def lyapunov_check_float(
    Acls: Mapping[int, np.ndarray],
    P: np.ndarray,
    lam: float,
    margin: float = FLOAT_LYAPUNOV_MARGIN,
) -> CheckResult:
    """Floating-point check that ``P > 0`` and ``lam P - Acl' P Acl > 0`` for every delay.

    The state is first scaled by ``D = diag(2^round(-log2(P_ii)/2))``: the
    congruence ``D P D`` and the similarity ``D^-1 Acl D`` are exact in
    binary floating point and do not change definiteness, and they bring the
    diagonal of ``P`` to about 1 so that eigenvalues relative to ``||P||`` mean
    something for amps-metres-volts states.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    P : ndarray, shape (n, n)
        Candidate Lyapunov matrix (symmetrised here).
    lam : float
        Decrease factor.
    margin : float
        Relative margin; see :data:`FLOAT_LYAPUNOV_MARGIN`.

    Returns
    -------
    CheckResult
        ``lam``; ``p_min_eig_rel`` (``lambda_min(P~)/||P~||_2``, ``P~`` the scaled
        ``P``); ``decrease_min_eig_rel`` (d -> ``lambda_min(lam P~ - Acl~' P~ Acl~)/||P~||_2``);
        ``rounding_bound_rel`` (d -> the a-priori rounding bound of that eigenvalue);
        ``contraction`` (d -> ``||Acl(d)||_P``, below ``sqrt(lam)`` when the decrease holds).
    """
    fam = square_family(Acls)
    n = next(iter(fam.values())).shape[0]
    P = sym(check_P(P, n))
    eps = float(np.finfo(np.float64).eps)
    diag = np.diag(P)
    if np.any(diag <= 0):
        # Not positive definite; no scaling is meaningful.
        D = np.ones(n)
    else:
        D = pow2(1.0 / np.sqrt(diag))
    Ps = P * D[:, None] * D[None, :]
    norm_P = float(np.linalg.norm(Ps, 2))
    if norm_P == 0.0:
        raise ArgumentError("P is zero")
    p_min = float(np.linalg.eigvalsh(Ps)[0]) / norm_P
    p_bound = ROUNDING_BOUND_FACTOR * n * eps
    ok = p_min > max(margin, p_bound)
    dec: dict[int, float] = {}
    bounds: dict[int, float] = {}
    contraction: dict[int, float] = {}
    for d, A in fam.items():
        As = A / D[:, None] * D[None, :]
        M = sym(lam * Ps - As.T @ Ps @ As)
        dec[d] = float(np.linalg.eigvalsh(M)[0]) / norm_P
        bounds[d] = ROUNDING_BOUND_FACTOR * n * eps * (lam + float(np.linalg.norm(As, 2)) ** 2)
        ok = ok and dec[d] > max(margin, bounds[d])
        contraction[d] = p_norm(As, Ps) if p_min > 0 else float("nan")
    return check_result(
        lam=float(lam),
        p_min_eig_rel=p_min,
        decrease_min_eig_rel=dec,
        rounding_bound_rel=bounds,
        contraction=contraction,
        passed=bool(ok),
        method=(
            "eigvalsh of P and of lam*P - Acl'*P*Acl after exact power-of-two Jacobi scaling of the "
            "state, relative to ||P||_2; pass iff each exceeds max(margin, rounding bound)"
        ),
        tolerances={"margin_rel": float(margin), "rounding_bound_factor": ROUNDING_BOUND_FACTOR},
    )


def mean_square_stability(Acls: Mapping[int, np.ndarray], probs: Mapping[int, float]) -> CheckResult:
    """Mean-square stability of ``x+ = Acl(d_k) x`` with ``d_k`` i.i.d., ``P(d_k = d) = p_d``.

    ``E[x x']`` evolves by the linear map ``L(X) = sum_d p_d Acl(d) X Acl(d)'``,
    whose matrix is ``sum_d p_d Acl(d) (x) Acl(d)``; the system is
    mean-square stable iff its spectral radius is below 1.  For
    ``n <= MSS_DENSE_MAX_DIM`` the Kronecker sum is formed and ``eigvals``
    used; above, ARPACK (``scipy.sparse.linalg.eigs``, largest magnitude) runs
    on the operator ``L`` applied to ``n x n`` matrices, ``O(|D| n^3)`` per
    application and ``O(n^2)`` memory.  ``L`` maps the PSD cone into itself,
    so its spectral radius is itself an eigenvalue (Krein-Rutman) and the
    largest-magnitude eigenvalue is the right one to ask for.

    Parameters
    ----------
    Acls : Mapping[int, ndarray]
    probs : Mapping[int, float]
        Probability of each delay; the keys must equal those of ``Acls``.

    Returns
    -------
    CheckResult
        ``probabilities`` (as given: they sum to 1 within
        :data:`PROBABILITY_SUM_TOLERANCE` and ``rho`` is linear in their scale, so
        they are not renormalised), ``spectral_radius``
        (``rho(sum_d p_d Acl(d) (x) Acl(d))``); passed iff it is below 1.
    """
    fam = square_family(Acls)
    if set(probs) != set(fam):
        raise ArgumentError(f"probabilities given for delays {sorted(probs)}, matrices for {sorted(fam)}")
    p = {int(d): float(probs[d]) for d in sorted(probs)}
    if any(not np.isfinite(v) or v < 0 for v in p.values()):
        raise ArgumentError(f"probabilities must be finite and non-negative, got {p}")
    total = sum(p.values())
    if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise ArgumentError(f"probabilities sum to {total!r}, not 1")
    n = next(iter(fam.values())).shape[0]
    if n <= MSS_DENSE_MAX_DIM:
        K = sum(p[d] * np.kron(A, A) for d, A in fam.items())
        rho = spectral_radius(K)
        method = "dense eigvals of sum_d p_d kron(Acl(d), Acl(d))"
        tol: dict[str, float] = {}
    else:
        mats = [(p[d], A) for d, A in fam.items() if p[d] > 0]

        def apply(v: np.ndarray) -> np.ndarray:
            X = np.asarray(v).reshape(n, n)
            Y = sum(w * (A @ X @ A.T) for w, A in mats)
            return np.asarray(Y).ravel()

        op = spla.LinearOperator((n * n, n * n), matvec=apply, dtype=np.float64)
        v0 = np.eye(n).ravel()  # interior of the PSD cone: no component is missed
        vals = None
        for ncv in MSS_ARPACK_NCV:
            try:
                vals = spla.eigs(
                    op,
                    k=1,
                    which="LM",
                    v0=v0,
                    ncv=min(ncv, n * n - 1),
                    tol=MSS_ARPACK_TOL,
                    maxiter=100 * n * n,
                    return_eigenvectors=False,
                )
                break
            except spla.ArpackNoConvergence:
                continue
        if vals is None:
            raise MaglevError(
                f"mean-square check: ARPACK did not converge on the {n * n}-dimensional second-moment operator"
            )
        rho = float(np.max(np.abs(vals)))
        method = "ARPACK eigs (largest magnitude) on the operator X -> sum_d p_d Acl(d) X Acl(d)'"
        tol = {"arpack_rel_tol": MSS_ARPACK_TOL}
    tol["probability_sum"] = PROBABILITY_SUM_TOLERANCE
    return check_result(probabilities=p, spectral_radius=rho, passed=rho < 1.0, method=method, tolerances=tol)


#: Longest switching products whose P-norms :func:`switching_stability` tries (3^4 = 81 products of
#: 21 x 21 matrices on the rig: milliseconds, against half a second for an LMI).
PRODUCT_LENGTHS = 4


@dataclass(frozen=True)
class SwitchingStability:
    """Stability of one plant's closed loops under arbitrary delay switching (:func:`switching_stability`)."""

    radii: dict[int, float]
    pairs: dict[tuple[int, int], float]
    #: The float check of ``P`` itself (:func:`lyapunov_check_float`); None when ``rate`` < 1, where the
    #: P-norm contraction per step decides instead.
    lyapunov: CheckResult | None
    own_P: Array | None
    #: Shortest product length whose P-norms all contract (1: P decreases on every member;
    #: None: no length up to PRODUCT_LENGTHS[-1] does).
    product_length: int | None = None
    #: Contraction per step asked for (1: stability).
    rate: float = 1.0
    #: Whether the own-P search went as far as the LMI (the Lyapunov equations gave no P).
    own_lmi_tried: bool = False
    #: Product length -> :func:`product_norm_bound` of that length, for the lengths it was computed at.
    product_norms: dict[int, float] = field(default_factory=dict, compare=False)

    @property
    def passed(self) -> bool:
        return (max(self.radii.values()) < self.rate and all(v < self.rate ** 2 for v in self.pairs.values())
                and (self.product_length is not None or self.own_P is not None))

    @property
    def worst(self) -> float:
        """Largest spectral radius of a closed loop or a delay-pair product."""
        return max([*self.radii.values(), *self.pairs.values()])


#: An own-P search for :func:`switching_stability`: ``(Acl, P) -> (own P or None, whether an LMI ran)``.
OwnSearch = Callable[[Mapping[int, Array], Array], tuple[Array | None, bool]]


def switching_stability(Acl: Mapping[int, Array], P: Array, rate: float = 1.0,
                        own_search: OwnSearch | None = None) -> SwitchingStability:
    """rho(A_cl(d)) per delay, rho(A_cl(i) A_cl(j)) per pair, and a Lyapunov function decreasing on all.

    The candidate is ``P`` (the design's ``X^-1``).  Where it does not
    decrease on every closed loop, the ``P``-norms of every product of 2 to
    :data:`PRODUCT_LENGTHS` closed loops (:func:`product_norm_bound`: an upper
    bound of the joint spectral radius, so a proof); where they do not all
    contract, the plant's own P from ``own_search`` (verify's: discrete
    Lyapunov equations or an independent LMI), accepted only if it passes the
    same float check (``own_search=None``: only ``P`` and its products).
    ``rate`` < 1 asks for more than stability: the radii and the products'
    P-norm contraction per step below ``rate`` (the own-P search keeps 1).
    """
    delays = sorted(Acl)
    radii = {d: spectral_radius(Acl[d]) for d in delays}
    pairs = {(i, j): spectral_radius(Acl[i] @ Acl[j]) for i in delays for j in delays if i < j}
    own, lmi_tried = None, False
    norms: dict[int, float] = {}
    if rate < 1.0:
        # P itself need only contract by rate per step: its P-norms decide (its float check would be unused)
        check_P(P, next(iter(Acl.values())).shape[0])
        lyap = None
        norms[1] = product_norm_bound(Acl, P, 1)
        length = 1 if norms[1] < rate * (1.0 - PRODUCT_NORM_MARGIN) else None
    else:
        lyap = lyapunov_check_float(Acl, P, 1.0)
        length = 1 if lyap.passed else None
    if length is None and max(radii.values()) < rate:
        for k in range(2, PRODUCT_LENGTHS + 1):
            try:
                norms[k] = product_norm_bound(Acl, P, k)
                if norms[k] < rate * (1.0 - PRODUCT_NORM_MARGIN):
                    length = k
                    break
            except np.linalg.LinAlgError:
                break
    if length is None and own_search is not None and max(radii.values()) < 1.0 \
            and all(v < 1.0 for v in pairs.values()):
        # The design's common P need not be this plant's certificate: switching stability of the
        # plant holds if any P decreases on all its closed loops (float-checked here).
        own, lmi_tried = own_search(Acl, P)
        if own is not None and not lyapunov_check_float(Acl, own, 1.0).passed:
            own = None
    return SwitchingStability(radii=radii, pairs=pairs, lyapunov=lyap, own_P=own, product_length=length,
                              rate=rate, own_lmi_tried=lmi_tried, product_norms=norms)
