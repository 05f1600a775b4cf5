"""Discrete mixed-sensitivity H-infinity synthesis (maglevctl.local.hinf).

Where the expected values come from
-----------------------------------
* Closed-loop stability, sensitivities and steady-state errors are recomputed
  here with python-control's own interconnection (``control.feedback``) and
  with a plain time-domain recursion, not with the module's loop algebra.
* Weighted norms are re-measured with SLICOT ``AB13DD`` (``control.norm``),
  an algorithm unrelated to both the synthesis (SB10AD/SB10DD) and the
  module's frequency sweep.
* The published example is Skogestad & Postlethwaite, *Multivariable Feedback
  Control*, Example 2.11 (1st ed. 1996 and 2nd ed. 2005, section 2.8,
  "mixed-sensitivity H-infinity design", S/KS problem), whose optimal
  gamma is printed as 1.37; python-control cites the same value in
  ``control/tests/robust_test.py::TestMixsyn::testSiso``.
* The paper's rig numbers are docs/method.md §2.3; its weights docs/method.md §3.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from functools import lru_cache

import control
import numpy as np
import pytest

from maglevctl.local import hinf
from maglevctl.local.hinf import (
    DEFAULT_BACKOFF,
    HINF_NORM_RTOL,
    MixsynDesign,
    hinf_norm_discrete,
    mixsyn_discrete,
    weighted_closed_loop,
)
from maglevctl.plant.model import discretise, single_maglev
from maglevctl.domain.errors import DesignError, InfeasibleError

T0 = 0.005  # [s], docs/method.md §1
MASS_LOCAL = 0.423 / 3  # [kg], docs/method.md §2.3 note: the paper's controllers match it
#: (R [ohm], L [H], K1 [N/A], K2 [N/m], K3 [V/m], Q [V s/m]) of docs/method.md §2.3
PAPER_MAGLEVS = {
    1: (4.6, 52e-3, -0.56, 98.0, 680.0, 0.5),
    2: (5.0, 73e-3, -0.70, 98.0, 700.0, 0.5),
    3: (4.2, 32e-3, -0.82, 98.0, 705.0, 0.5),
}
W2_PAPER, W3_PAPER = 0.2, 0.6
#: The paper's integral weight, as printed (docs/method.md §3), Tustin at T0.
W1_INTEGRAL = control.tf([1.001, -0.9982], [1.0, -0.9997], T0)

# --- tolerances -----------------------------------------------------------------

#: Float round-off between a reported gamma and an independent re-measurement
#: (AB13DD tolerance 1e-10, sweep HINF_NORM_RTOL, realisation round-off).
GAMMA_CHECK_RTOL = 1e-5
#: SB10DD bisection vs SB10AD gamma-iteration.  Both target 1e-6 relative;
#: on the paper's maglevs they agree to ~1e-6, on the Skogestad example SB10DD
#: stops ~6e-5 high (its Z-Riccati is ill-conditioned near the optimum:
#: rcond ~ 1e-18 with the weight pole at z = 1 - 1e-5).  1e-4 covers both.
METHODS_AGREE_RTOL = 1e-4
#: The book prints gamma to two decimals.
BOOK_GAMMA_ATOL = 0.005
#: python-control's continuous mixsyn and our bilinear route solve the same
#: problem with the same routine after an exact change of variable; they
#: agree to SB10AD's gamma tolerance (sqrt(eps) vs our 1e-6).
CONTINUOUS_AGREE_RTOL = 1e-5
#: Closed-loop poles from two realisations of the same loop (order <= 8,
#: entries O(1)): agreement of two eigen-decompositions.
POLE_ATOL = 1e-8
#: Relative agreement of two evaluations of the same frequency response.
FREQRESP_RTOL = 1e-9
#: A simulated signal is "settled" when it matches the DC formula this well.
STEADY_STATE_ATOL = 1e-6


# --- fixtures -------------------------------------------------------------------


@lru_cache(maxsize=None)
def paper_plant(i: int) -> control.StateSpace:
    """ZOH model at T0 of the paper's maglev ``i`` with m = 0.423/3 kg."""
    return discretise(single_maglev(*PAPER_MAGLEVS[i], MASS_LOCAL), T0)


def paper_design(i: int, integral: bool, method: str = "bilinear") -> MixsynDesign:
    """The paper's design for maglev ``i`` (cached: designs are immutable)."""
    return _paper_design(i, integral, method)


@lru_cache(maxsize=None)
def _paper_design(i: int, integral: bool, method: str) -> MixsynDesign:
    W1 = W1_INTEGRAL if integral else 1.0
    return mixsyn_discrete(paper_plant(i), W1, W2_PAPER, W3_PAPER, method=method)


def plant_from_formula(R, L, K1, K2, K3, Q, m) -> control.StateSpace:
    """The single-maglev model typed from docs/method.md §2.1, for cross-checking model.py."""
    A = np.array([[-R / L, 0, -Q / L], [0, 0, 1], [K1 / m, K2 / m, 0]])
    B = np.array([[1 / L], [0], [0]])
    C = np.array([[0, K3, 0]])
    return control.c2d(control.ss(A, B, C, 0), T0, "zoh")


def feedback_poles(G: control.StateSpace, K: control.StateSpace) -> np.ndarray:
    """Poles of the loop e = r - y, v = K e, built by python-control."""
    return control.poles(control.feedback(G * K, 1, sign=-1))


def ab13dd_norm(sys: control.StateSpace) -> float:
    """SLICOT AB13DD H-infinity norm of a minimal realisation.

    The weighted loop is non-minimal (the controller cancels the plant's
    stable poles; the weight pole appears twice) and AB13DD is then off by
    up to ~1e-4 relative on the integral design (3.02369 vs 3.02396 for
    maglev 1, SB10DD route; the point evaluation below confirms 3.02396).
    """
    return float(control.norm(control.minreal(sys, verbose=False), "inf", tol=1e-10))


def weighted_gain_by_feedback(G, K, W1, theta: float, W2=W2_PAPER, W3=W3_PAPER) -> float:
    """|[W1 S; W2 K S; W3 T](e^{j theta})|_2 from control.feedback, for SISO K."""
    zt = np.exp(1j * theta)
    S = complex(np.squeeze(control.feedback(control.ss([], [], [], [[1.0]], T0), G * K)(zt)))
    Kz = complex(np.squeeze(K(zt)))
    w = [complex(np.squeeze(control.ss(W)(zt))) if not isinstance(W, float) else W
         for W in (W1, W2, W3)]
    return float(np.linalg.norm([w[0] * S, w[1] * Kz * S, w[2] * (1 - S)]))


def dc(sys) -> float:
    """Value at z = 1, from python-control's evaluation."""
    return float(np.real(control.evalfr(sys, 1.0)))


# --- the paper's local designs ---------------------------------------------------


def test_model_matches_design_formula():
    """model.single_maglev agrees with the docs/method.md §2.1 formula typed here."""
    for i, params in PAPER_MAGLEVS.items():
        G = paper_plant(i)
        Gf = plant_from_formula(*params, MASS_LOCAL)
        theta = np.array([0.0, 0.1, 1.0, 3.0])
        np.testing.assert_allclose(G(np.exp(1j * theta)).ravel(), Gf(np.exp(1j * theta)).ravel(),
                                   rtol=FREQRESP_RTOL)


@pytest.mark.parametrize("method", ["bilinear", "discrete"])
@pytest.mark.parametrize("integral", [False, True], ids=["constW1", "integralW1"])
@pytest.mark.parametrize("i", [1, 2, 3])
def test_paper_design_certificates(i, integral, method):
    G = paper_plant(i)
    d = paper_design(i, integral, method)
    W1 = W1_INTEGRAL if integral else 1.0

    # order = plant order + weight orders (3 + 0 or 3 + 1)
    n_expected = G.nstates + (1 if integral else 0)
    assert d.local.order == n_expected
    assert d.local.A.shape == (n_expected, n_expected)
    assert d.local.B.shape == (n_expected, 1) and d.local.C.shape == (1, n_expected)
    assert d.local.T0 == T0 and d.local.method == method and d.local.backoff == DEFAULT_BACKOFF

    # stability, re-derived by python-control's feedback
    poles = feedback_poles(G, d.controller)
    assert np.max(np.abs(poles)) < 1
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(d.closed_loop_poles),
                               atol=POLE_ATOL)
    assert d.closed_loop_spectral_radius == pytest.approx(np.max(np.abs(poles)), abs=POLE_ATOL)

    # gamma bookkeeping
    assert d.local.gamma_opt <= d.local.gamma <= d.local.gamma_opt * (1 + d.local.backoff) * (1 + GAMMA_CHECK_RTOL)
    # the achieved norm equals AB13DD's on a minimal realisation (global) ...
    cl = weighted_closed_loop(G, d.controller, W1, W2_PAPER, W3_PAPER)
    assert d.local.gamma_achieved == pytest.approx(ab13dd_norm(cl), rel=GAMMA_CHECK_RTOL)
    # ... and python-control's feedback algebra evaluated at the swept peak
    _, theta = hinf_norm_discrete(cl)
    assert d.local.gamma_achieved == pytest.approx(
        weighted_gain_by_feedback(G, d.controller, W1, theta), rel=FREQRESP_RTOL)
    # ... and lies in [gamma_opt, gamma]: no controller does better than the
    # optimum, and the central controller meets its design level.
    assert d.local.gamma_opt * (1 - GAMMA_CHECK_RTOL) <= d.local.gamma_achieved
    assert d.local.gamma_achieved <= d.local.gamma * (1 + GAMMA_CHECK_RTOL)


@pytest.mark.parametrize("i", [1, 2, 3])
def test_integral_design_has_controller_pole_near_one(i):
    d = paper_design(i, True)
    # the weight's pole z = 0.9997 reappears in the controller
    assert np.min(np.abs(d.local.poles - 1.0)) < 1e-3
    assert np.min(np.abs(d.local.poles - 0.9997)) < 1e-6
    assert np.min(np.abs(paper_design(i, False).local.poles - 1.0)) > 1e-2


@pytest.mark.parametrize("i", [1, 2, 3])
@pytest.mark.parametrize("integral", [False, True], ids=["constW1", "integralW1"])
def test_sign_trap_negative_gain_and_wrong_sign_unstable(i, integral):
    """K1 < 0: with e = r - y the stabilising controller has negative gain."""
    G = paper_plant(i)
    d = paper_design(i, integral)
    assert d.local.gain < 0
    assert d.local.dc_gain < 0
    assert dc(d.controller) == pytest.approx(d.local.dc_gain, rel=FREQRESP_RTOL)
    wrong = feedback_poles(G, -1 * d.controller)
    assert np.max(np.abs(wrong)) > 1


@pytest.mark.parametrize("method", ["bilinear", "discrete"])
@pytest.mark.parametrize("i", [1, 2, 3])
def test_methods_agree_on_gamma_opt(i, method):
    for integral in (False, True):
        g_bil = paper_design(i, integral, "bilinear").local.gamma_opt
        g_dis = paper_design(i, integral, "discrete").local.gamma_opt
        assert g_dis == pytest.approx(g_bil, rel=METHODS_AGREE_RTOL)


def _simulate_step(G: control.StateSpace, K: control.StateSpace, n: int) -> np.ndarray:
    """Error e[k] for r = 1, by the plain recursion of the sampled loop.

    G is strictly proper (ZOH), so y[k] = C x[k] does not depend on v[k] and
    the loop has no algebraic equation to solve.
    """
    AG, BG, CG = (np.asarray(M, float) for M in (G.A, G.B, G.C))
    AK, BK, CK, DK = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    assert np.allclose(np.asarray(G.D), 0.0)
    x = np.zeros(AG.shape[0])
    xk = np.zeros(AK.shape[0])
    e = np.empty(n)
    for k in range(n):
        e[k] = 1.0 - (CG @ x)[0]
        v = (CK @ xk)[0] + DK[0, 0] * e[k]
        x = AG @ x + BG[:, 0] * v
        xk = AK @ xk + BK[:, 0] * e[k]
    return e


def test_step_tracking_single_maglev():
    """Steady-state step error: simulation against the DC formula 1/(1 + G(1)K(1)).

    Finding (reported): with the integral weight *as printed* (docs/method.md §3),
    W1(1) = (1.001 - 0.9982)/(1 - 0.9997) = 9.33 only, so the H-infinity bound
    |S(1)| <= gamma/|W1(1)| leaves ~31 % error; the offset is reduced (from
    ~219 %) but not removed.  A weight whose pole is moved to z = 1 - 1e-6
    (DC gain 2800) removes it to ~0.1 %, as the bound predicts.
    """
    G = paper_plant(1)
    W1_tight = control.tf([1.001, -0.9982], [1.0, -(1.0 - 1e-6)], T0)
    n = int(60.0 / T0)  # 60 s; slowest closed-loop pole ~0.9979 -> tau ~ 2.4 s
    errors = {}
    cases = (("const", 1.0, 1.0), ("printed", W1_INTEGRAL, dc(W1_INTEGRAL)),
             ("tight", W1_tight, dc(W1_tight)))
    for name, W1, W1_at_dc in cases:
        d = mixsyn_discrete(G, W1, W2_PAPER, W3_PAPER)
        assert d.closed_loop_spectral_radius ** n < STEADY_STATE_ATOL
        e = _simulate_step(G, d.controller, n)
        e_dc = 1.0 / (1.0 + dc(G) * dc(d.controller))
        assert e[-1] == pytest.approx(e_dc, abs=STEADY_STATE_ATOL)
        # the H-infinity bound at theta = 0: |W1(1) S(1)| <= gamma
        assert abs(e_dc) <= d.local.gamma_achieved / abs(W1_at_dc)
        errors[name] = e[-1]
    assert abs(errors["const"]) > 1.0  # large offset without integral weight
    assert abs(errors["printed"]) < abs(errors["const"]) / 5
    assert abs(errors["tight"]) < 2e-3  # ~zero: bound gamma/2800 ~ 1.1e-3


def test_degenerate_central_controller_pole_runs_to_minus_one():
    """As backoff -> 0 a controller pole of the bilinear design tends to z = -1."""
    G = paper_plant(1)
    dist = []
    for b in (1e-2, 1e-3, 1e-4):
        d = mixsyn_discrete(G, 1.0, W2_PAPER, W3_PAPER, backoff=b)
        dist.append(np.min(np.abs(d.local.poles + 1.0)))
        assert d.local.gamma == pytest.approx(d.local.gamma_opt * (1 + b), rel=1e-12)
    assert dist[0] > dist[1] > dist[2]
    assert dist[2] < 1e-2


#: Relative step either side of a reported gain margin for the brute-force check.
GAIN_MARGIN_PROBE = 1e-3


@pytest.mark.parametrize("integral", [False, True], ids=["constW1", "integralW1"])
def test_margins_by_brute_force(integral):
    """Gain margins: k*K stabilises just inside (low, high), not just outside.
    Phase margin: angle of L at the |L| = 1 crossing of a dense sweep."""
    G = paper_plant(1)
    d = paper_design(1, integral)
    assert 0 < d.gain_margin_low < 1 < d.gain_margin_high < math.inf

    def rho(k: float) -> float:
        return float(np.max(np.abs(feedback_poles(G, k * d.controller))))

    lo, hi = d.gain_margin_low, d.gain_margin_high
    assert rho(lo * (1 + GAIN_MARGIN_PROBE)) < 1 < rho(lo * (1 - GAIN_MARGIN_PROBE))
    assert rho(hi * (1 - GAIN_MARGIN_PROBE)) < 1 < rho(hi * (1 + GAIN_MARGIN_PROBE))

    # the single "gain_margin" is the tighter one, as python-control reports it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm_control = control.stability_margins(G * d.controller)[0]
    assert d.gain_margin == pytest.approx(gm_control, rel=1e-9)
    assert d.gain_margin in (lo, hi)

    # L(e^{j theta}) from the polynomial ratio (np.polyval), not from the
    # state-space evaluation used inside the module
    Ltf = control.tf(G * d.controller)
    theta = np.linspace(1e-5, math.pi, 200001)
    zt = np.exp(1j * theta)
    Lj = np.polyval(Ltf.num[0][0], zt) / np.polyval(Ltf.den[0][0], zt)
    k = np.flatnonzero(np.diff(np.sign(np.abs(Lj) - 1.0)))
    pm_brute = [(180.0 + np.degrees(np.angle(Lj[j])) + 180.0) % 360.0 - 180.0 for j in k]
    j = int(np.argmin(np.abs(pm_brute)))
    assert d.phase_margin_deg == pytest.approx(pm_brute[j], abs=0.05)
    assert d.crossover_frequency_rad_s == pytest.approx(theta[k[j]] / T0, rel=1e-3)


def test_zpk_consistent_with_state_space():
    d = paper_design(1, True)
    z, p, k = d.local.zpk
    zt = np.exp(1j * 0.3)
    H_zpk = k * np.prod(zt - z) / np.prod(zt - p)
    H_ss = d.controller(zt)
    assert complex(H_zpk) == pytest.approx(complex(np.squeeze(H_ss)), rel=1e-8)
    # bilinear designs show the zero near z = -1 (docs/method.md §3)
    assert np.min(np.abs(z + 1.0)) < 1e-2


def test_design_is_frozen_and_read_only():
    d = paper_design(1, False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.local.gamma = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        d.local.A[0, 0] = 1.0


def test_order_with_dynamic_W2_and_W3():
    """Controller order = plant order + all weight orders (3 + 1 + 1 + 1)."""
    G = paper_plant(2)
    W2 = control.tf([0.4, -0.2], [1.0, 0.0], T0)  # first-order, biproper
    W3 = control.tf([0.6, 0.0], [1.0, -0.5], T0)
    d = mixsyn_discrete(G, W1_INTEGRAL, W2, W3)
    assert d.local.order == 6
    assert np.max(np.abs(feedback_poles(G, d.controller))) < 1
    cl = weighted_closed_loop(G, d.controller, W1_INTEGRAL, W2, W3)
    assert d.local.gamma_achieved == pytest.approx(ab13dd_norm(cl), rel=GAMMA_CHECK_RTOL)


# --- the published continuous example through the discrete path ---------------------


def _skogestad_example():
    """S&P Example 2.11: G = 200/((10s+1)(0.05s+1)^2), wP = (s/M + wB)/(s + wB A)."""
    s = control.tf("s")
    g = 200 / ((10 * s + 1) * (0.05 * s + 1) ** 2)
    M, wB, A = 1.5, 10.0, 1e-4
    w1 = (s / M + wB) / (s + wB * A)
    return g, w1


@pytest.mark.parametrize("T", [0.01, 0.05])
@pytest.mark.parametrize("method", ["bilinear", "discrete"])
def test_skogestad_postlethwaite_example_2_11(T, method):
    """Published gamma = 1.37 (S/KS design, W2 = wu = 1, no W3).

    The continuous problem is discretised by Tustin (``sample_system(...,
    'bilinear')``, no prewarping): the exact bilinear map preserves the
    H-infinity norm, so the discrete optimum equals the continuous one for
    every T.  (With prewarping, or ZOH, it would only be close.)
    """
    g, w1 = _skogestad_example()
    gd = control.ss(control.sample_system(g, T, "bilinear"))
    w1d = control.sample_system(w1, T, "bilinear")
    d = mixsyn_discrete(gd, w1d, 1.0, None, method=method)
    assert d.local.gamma_opt == pytest.approx(1.37, abs=BOOK_GAMMA_ATOL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control's connect() FutureWarning
        _, _, info = control.mixsyn(g, w1, control.tf(1, 1))
    rtol = CONTINUOUS_AGREE_RTOL if method == "bilinear" else METHODS_AGREE_RTOL
    assert d.local.gamma_opt == pytest.approx(info[0], rel=rtol)
    assert d.local.order == 4
    assert np.max(np.abs(feedback_poles(gd, d.controller))) < 1


# --- the frequency sweep ----------------------------------------------------------


@pytest.mark.parametrize("a", [0.9, -0.9, 0.3, 0.0])
def test_hinf_norm_first_order_closed_form(a):
    """b/(z - a): peak |b|/(1 - |a|) at theta = 0 (a > 0) or pi (a < 0)."""
    b = 0.7
    peak, theta = hinf_norm_discrete(control.tf([b], [1.0, -a], 0.1))
    assert peak == pytest.approx(abs(b) / (1 - abs(a)), rel=HINF_NORM_RTOL)
    if a > 0:
        assert theta == pytest.approx(0.0, abs=1e-6)
    elif a < 0:
        assert theta == pytest.approx(math.pi, abs=1e-6)


def test_hinf_norm_resonance_closed_form():
    """Lightly damped pair: peak of 1/|(z - p)(z - conj p)| found by refinement."""
    r, phi = 0.995, 0.7
    p = r * np.exp(1j * phi)
    den = np.real(np.poly([p, np.conj(p)]))
    sys = control.tf([1.0], den, 1.0)
    peak, theta = hinf_norm_discrete(sys)
    # brute force on a very fine grid around the resonance
    th = np.linspace(phi - 0.05, phi + 0.05, 200_001)  # spacing 5e-7 << width 5e-3
    zt = np.exp(1j * th)
    ref = np.max(1.0 / np.abs((zt - p) * (zt - np.conj(p))))
    assert peak == pytest.approx(ref, rel=HINF_NORM_RTOL)
    assert theta == pytest.approx(th[np.argmax(1.0 / np.abs((zt - p) * (zt - np.conj(p))))],
                                  abs=1e-4)


def test_hinf_norm_mimo_and_random_against_ab13dd():
    rng = np.random.default_rng(20240611)
    for _ in range(5):
        n, p, m = 4, 2, 3
        A = rng.standard_normal((n, n))
        A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
        sys = control.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)),
                         rng.standard_normal((p, m)), 0.01)
        peak, _ = hinf_norm_discrete(sys)
        assert peak == pytest.approx(control.norm(sys, "inf", tol=1e-10), rel=HINF_NORM_RTOL)
    # static MIMO: largest singular value
    D = np.array([[3.0, 0.0], [0.0, -5.0]])
    assert hinf_norm_discrete(control.ss([], [], [], D, 1.0))[0] == pytest.approx(5.0)


def test_hinf_norm_unstable_is_infinite():
    peak, _ = hinf_norm_discrete(control.tf([1.0], [1.0, -1.2], 1.0))
    assert peak == math.inf


def test_weighted_closed_loop_matches_feedback_algebra():
    """Rows W1 S, W2 K S, W3 T against python-control's feedback of G K."""
    G = paper_plant(3)
    d = paper_design(3, True)
    K = d.controller
    cl = weighted_closed_loop(G, K, W1_INTEGRAL, W2_PAPER, W3_PAPER)
    S = control.feedback(control.ss([], [], [], [[1.0]], T0), G * K)
    T = control.feedback(G * K, 1)
    for theta in (1e-4, 0.01, 0.3, 2.0, math.pi):
        zt = np.exp(1j * theta)
        got = np.squeeze(cl(zt))
        want = np.array([W1_INTEGRAL(zt) * S(zt), W2_PAPER * K(zt) * S(zt), W3_PAPER * T(zt)],
                        dtype=complex).ravel()
        # absolute tolerance scaled by the row norm: T is ~6e-6 at theta = pi,
        # where 1 - S loses digits to cancellation.
        np.testing.assert_allclose(got, want, rtol=0,
                                   atol=FREQRESP_RTOL * np.max(np.abs(want)))


def test_bilinear_map_round_trip_and_invariance():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((4, 4))
    A *= 0.8 / np.max(np.abs(np.linalg.eigvals(A)))
    B, C, D = rng.standard_normal((4, 1)), rng.standard_normal((1, 4)), rng.standard_normal((1, 1))
    Ac, Bc, Cc, Dc = hinf.bilinear_d2c(A, B, C, D)
    for theta in (0.0, 0.4, 2.5):
        zt = np.exp(1j * theta)
        s = 1j * math.tan(theta / 2)  # z = (1 + s)/(1 - s)
        Hd = C @ np.linalg.solve(zt * np.eye(4) - A, B) + D
        Hc = Cc @ np.linalg.solve(s * np.eye(4) - Ac, Bc) + Dc
        np.testing.assert_allclose(Hc, Hd, rtol=FREQRESP_RTOL)
    back = hinf.bilinear_c2d(Ac, Bc, Cc, Dc)
    for X, Y in zip(back, (A, B, C, D)):
        np.testing.assert_allclose(X, Y, atol=1e-12)


# --- bad input -------------------------------------------------------------------


@pytest.mark.parametrize("slot", ["W1", "W2", "W3"])
def test_unstable_weight_is_named(slot):
    bad = control.tf([1.0], [1.0, -1.2], T0)
    weights = {"W1": 1.0, "W2": W2_PAPER, "W3": W3_PAPER, slot: bad}
    with pytest.raises(DesignError, match=rf"weight {slot} is unstable \(pole at z=1\.2"):
        mixsyn_discrete(paper_plant(1), weights["W1"], weights["W2"], weights["W3"])


def test_weight_pole_on_unit_circle_is_unstable():
    pure_integrator = control.tf([1.0, 0.0], [1.0, -1.0], T0)
    with pytest.raises(DesignError, match=r"weight W1 is unstable \(pole at z=1[,)]"):
        mixsyn_discrete(paper_plant(1), pure_integrator, W2_PAPER, W3_PAPER)


@pytest.mark.parametrize("slot", ["W1", "W2", "W3"])
def test_improper_weight_is_named(slot):
    bad = control.tf([1.0, 0.0, 0.0], [1.0, -0.5], T0)
    weights = {"W1": 1.0, "W2": W2_PAPER, "W3": W3_PAPER, slot: bad}
    with pytest.raises(DesignError, match=rf"weight {slot} is improper"):
        mixsyn_discrete(paper_plant(1), weights["W1"], weights["W2"], weights["W3"])


def test_weight_with_wrong_sample_time_or_continuous():
    with pytest.raises(DesignError, match=r"weight W1 has dt=0\.01 s but the plant has dt=0\.005"):
        mixsyn_discrete(paper_plant(1), control.tf([1.0], [1.0, -0.5], 0.01), 0.2, 0.6)
    with pytest.raises(DesignError, match=r"weight W3 must be discrete-time"):
        mixsyn_discrete(paper_plant(1), 1.0, 0.2, control.tf([1.0], [1.0, 1.0]))


def test_continuous_plant_rejected():
    with pytest.raises(DesignError, match=r"plant G must be discrete-time"):
        mixsyn_discrete(single_maglev(*PAPER_MAGLEVS[1], MASS_LOCAL), 1.0, 0.2, 0.6)


def test_plant_not_stabilisable_or_not_detectable():
    A = np.diag([1.5, 0.5])
    G = control.ss(A, [[0.0], [1.0]], [[1.0, 1.0]], 0, T0)
    with pytest.raises(DesignError, match=r"not stabilisable: mode at z=1\.5"):
        mixsyn_discrete(G, 1.0, 0.2, 0.6)
    G = control.ss(A, [[1.0], [1.0]], [[0.0, 1.0]], 0, T0)
    with pytest.raises(DesignError, match=r"not detectable: mode at z=1\.5"):
        mixsyn_discrete(G, 1.0, 0.2, 0.6)


def test_bad_backoff_and_method():
    with pytest.raises(DesignError, match="backoff"):
        mixsyn_discrete(paper_plant(1), 1.0, 0.2, 0.6, backoff=-0.1)
    with pytest.raises(DesignError, match="method"):
        mixsyn_discrete(paper_plant(1), 1.0, 0.2, 0.6, method="tustin")  # type: ignore[arg-type]


def test_infeasible_weights_raise_infeasible_error():
    """S + T = 1 forces max(|W1 S|, |W3 T|) >= |W| / 2 = 5e6 > GAMMA_MAX."""
    big = 1e7
    assert big / 2 > hinf.GAMMA_MAX
    with pytest.raises(InfeasibleError, match=r"no stabilising controller with gamma below 1e\+06"):
        mixsyn_discrete(paper_plant(1), big, W2_PAPER, big)


#: Two SLICOT routes to the same central controller agree to this relative
#: accuracy in frequency response (gamma is found by bisection to GAMMA_REL_TOL
#: in mixsyn_discrete, exactly by SB10AD's own iteration in the second route).
INDEPENDENT_ROUTE_RTOL = 1e-4


@pytest.mark.parametrize("i", [1, 2, 3])
def test_controller_matches_direct_slicot_route(i):
    """tests/_rig.independent_local calls SB10AD on the Tustin image itself: same controller."""
    from tests._rig import independent_local

    Ak, Bk, Ck, Dk = independent_local(i - 1)
    other = control.ss(Ak, Bk, Ck, Dk, T0)
    ours = paper_design(i, False).controller
    w = np.array([0.1, 1.0, 10.0, 100.0, 300.0])
    a = np.array([complex(np.squeeze(ours(np.exp(1j * x * T0)))) for x in w])
    b = np.array([complex(np.squeeze(other(np.exp(1j * x * T0)))) for x in w])
    np.testing.assert_allclose(a, b, rtol=INDEPENDENT_ROUTE_RTOL)
