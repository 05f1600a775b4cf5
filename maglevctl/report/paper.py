"""The paper's printed controllers, remote gain and delay table, evaluated on our models.

The computations behind the reproduction rows for (31), (32), (33), Table I,
the remote-only statement and Fig. 8 (docs/method.md §8): each takes the
printed values (``plants/reference/paper_values.yaml``) and a spec, and
returns plain numbers; :mod:`maglevctl.report.reproduction` formats them.
Everything here is a few small eigenvalue problems or two SISO syntheses:
cheap enough for every report build.

Conventions (stated, because the paper does not state them):

* A printed local controller ``G_R`` is applied as ``v = s G_R e`` with
  ``e = r - y``; :func:`stabilising_sign` finds the sign ``s`` that makes it
  stabilising on the actuator's model (our designs use ``s = +1``).
* A printed controller is realised in controller canonical form
  (:func:`scipy.signal.tf2ss`); the paper's controller-state coordinates are
  MATLAB's and are not printed, so only the plant and held-reference columns
  of (33) are realisation-independent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any

import control
import numpy as np
import scipy.signal
from scipy.linalg import block_diag

from maglevctl.domain.design import Design
from maglevctl.domain.linalg import spectral_radius
from maglevctl.domain.spec import PlantSpec
from maglevctl.domain.spec.model import DiscreteTF
from maglevctl.local.closed_loop import local_closed_loop
from maglevctl.local.design import actuator_discrete_model, spec_weight
from maglevctl.local.hinf import mixsyn_discrete
from maglevctl.local.margins import margin_table
from maglevctl.plant.model import discretise, platform_matrices
from maglevctl.lifted.lifting import lift_dual_rate
from maglevctl.network.delays import delay_model
from maglevctl.report.figures import figure, to_svg
from maglevctl.simulate.scenarios import CONSTANT_W1, PAPER_INTEGRAL_W1, local_with_weight

Controller = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

#: How the printed (33) lists the plant states, for each reading of it, as indices into our
#: state order (I1..I3, z, z', alpha, alpha', beta, beta').  Its columns 7-9 are diagonal
#: (one coil current per maglev), so the rigid-body states come first; which of each pair is
#: the position is not printed.  "velocity first" puts the position on the columns with the
#: large entries (2, 4, 6), as our own gain has them.
PLANT_READINGS: dict[str, tuple[int, ...]] = {
    "velocity first (z', z, alpha', alpha, beta', beta, I1..I3)": (4, 3, 6, 5, 8, 7, 0, 1, 2),
    "position first (z, z', alpha, alpha', beta, beta', I1..I3)": (3, 4, 5, 6, 7, 8, 0, 1, 2),
}
#: The reading the page reports per delay (the others enter the "any reading" summary).
MAIN_READING = next(iter(PLANT_READINGS))


def roots(values: Sequence[Any]) -> np.ndarray:
    """Printed roots: a real number, or ``[re, im]`` for a complex one."""
    return np.array([complex(v[0], v[1]) if isinstance(v, list) else complex(v) for v in values])


def printed_tf(printed: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in descending powers of z of a printed ``gain (z - zeros) / (z - poles)``."""
    num = float(printed["gain"]) * np.real(np.poly(roots(printed["zeros"])))
    den = np.real(np.poly(roots(printed["poles"])))
    return num, den


def canonical(num: np.ndarray, den: np.ndarray, sign: float = 1.0) -> Controller:
    """Controller canonical form of ``sign * num / den`` (scipy.signal.tf2ss)."""
    A, B, C, D = scipy.signal.tf2ss(sign * np.asarray(num, dtype=float), np.asarray(den, dtype=float))
    return A, B, C, D


def _loop_rho(G: control.StateSpace, ctrl: Controller) -> float:
    return spectral_radius(local_closed_loop(G.A, G.B, G.C, [ctrl]).A0)


def zpk_of(ctrl: Controller, T0: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Gain (leading coefficient ratio), zeros and poles of a SISO controller."""
    tf = control.ss2tf(control.ss(*ctrl, T0))
    num = np.trim_zeros(np.asarray(tf.num[0][0], dtype=float), "f")
    den = np.asarray(tf.den[0][0], dtype=float)
    return float(num[0] / den[0]), np.roots(num), np.roots(den)


#: A printed zero "is" a plant pole within half a unit of its last printed digit (two decimals).
ZERO_MATCH = 0.005


@dataclass(frozen=True)
class SignCheck:
    """The printed controller on one actuator's model: closed-loop spectral radius for each sign."""

    actuator: str
    rho_plus: float    # v = +G_R e
    rho_minus: float   # v = -G_R e
    zeros_matched: int  # printed zeros (other than -1) within ZERO_MATCH of a pole of this actuator's model
    zeros_total: int

    @property
    def stabilising_sign(self) -> int | None:
        ok = [s for s, r in ((1, self.rho_plus), (-1, self.rho_minus)) if r < 1.0]
        return ok[0] if len(ok) == 1 else None


def sign_checks(spec: PlantSpec, printed: dict[str, Any]) -> list[SignCheck]:
    """The printed controller with both signs on every actuator's local design model (at T0)."""
    num, den = printed_tf(printed)
    zs = [z for z in roots(printed["zeros"]) if abs(z + 1) > 1e-9]
    out = []
    for i, act in enumerate(spec.actuators):
        G = actuator_discrete_model(spec, i)
        plant_poles = np.linalg.eigvals(G.A)
        matched = sum(1 for z in zs if min(abs(z - p) for p in plant_poles) <= ZERO_MATCH)
        out.append(SignCheck(act.name, _loop_rho(G, canonical(num, den, 1.0)), _loop_rho(G, canonical(num, den, -1.0)),
                             matched, len(zs)))
    return out


def stabilising_sign(checks: Sequence[SignCheck]) -> int | None:
    """The sign that stabilises every actuator's model with the printed controller, if exactly one does."""
    signs = {c.stabilising_sign for c in checks}
    return signs.pop() if len(signs) == 1 and None not in signs else None


@dataclass(frozen=True)
class SlowMode:
    """The dominant (largest-modulus) closed-loop pole of a single-maglev loop and its time constant."""

    pole: complex
    tau_s: float

    @property
    def settle_2pc_s(self) -> float:
        """Time for the mode to decay to 2 % (4 time constants, ln 50 = 3.9)."""
        return math.log(50.0) * self.tau_s


def slow_mode(G: control.StateSpace, ctrl: Controller) -> SlowMode:
    """The closed-loop eigenvalue of largest modulus p, and its time constant -T0 / ln |p|."""
    eig = np.linalg.eigvals(local_closed_loop(G.A, G.B, G.C, [ctrl]).A0)
    p = complex(eig[int(np.argmax(np.abs(eig)))])
    return SlowMode(p, -G.dt / math.log(abs(p)) if 0 < abs(p) < 1 else float("inf"))


def _our_controllers(design: Design) -> list[Controller]:
    return [(c.A, c.B, c.C, c.D) for c in design.local]


def _to_canonical(ctrl: Controller) -> np.ndarray:
    """T with x_canonical = T x for a controller and its own controller canonical form (same TF)."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in ctrl)
    n = A.shape[0]
    num, den = scipy.signal.ss2tf(A, B, C, D)
    Ac, Bc, _, _ = scipy.signal.tf2ss(num[0], den)
    W = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    Wc = np.hstack([np.linalg.matrix_power(Ac, k) @ Bc for k in range(n)])
    return Wc @ np.linalg.inv(W)


@dataclass(frozen=True)
class RemoteGainCheck:
    """The printed (33) on our lifted model with the printed (31) on every maglev."""

    delays: tuple[int, ...]
    gain_sign: int                       # our F = gain_sign * printed (the heave column's sign agrees with ours)
    rho_local: float                     # local-only loop with the printed controllers
    rho: dict[int, float]                # per delay, MAIN_READING, the stabilising sign
    rho_any_best: float                  # min over readings, signs and realisations of max_d rho
    n_readings: int
    rho_plant_refs: dict[int, float]     # controller-state columns set to 0 (realisation-independent part)
    blocks_printed: tuple[float, float, float]  # 2-norms of its plant, controller, reference columns
    blocks_ours: tuple[float, float, float]     # the same for our F, controllers in canonical form


def printed_gain_matrix(printed: dict[str, Any], perm: Sequence[int], sign: float) -> np.ndarray:
    """The printed (33) in our Psi order (plant columns permuted by ``perm``), times ``sign``:
    our ``r = -F Psi`` with ``F = sign * printed``."""
    P = np.asarray(printed["F"], dtype=float)
    F = np.array(P)
    for j, k in enumerate(perm):
        F[:, k] = P[:, j]
    return sign * F


def _max_rho(A0: np.ndarray, B0: np.ndarray, N: int, delays: Sequence[int], F: np.ndarray) -> dict[int, float]:
    out = {}
    for d in delays:
        As, Bs = lift_dual_rate(A0, B0, N, d)
        out[int(d)] = spectral_radius(As - Bs @ F)
    return out


def remote_gain_check(spec: PlantSpec, design: Design, printed_31: dict[str, Any], printed_33: dict[str, Any],
                      sign: int) -> RemoteGainCheck:
    """Apply the printed (33) to the lifted model of ``spec`` with the printed (31) on every maglev.

    ``sign`` is the stabilising sign of the printed local controller (:func:`stabilising_sign`).  The
    printed gain's own sign convention is not printed either: it is read so that its heave column
    (realisation-independent) has the sign of our gain's, and the other sign enters the summary.
    """
    T0, N = spec.sampling.T0, spec.sampling.N
    delays = tuple(int(d) for d in design.remote.delays)
    m = platform_matrices(spec)
    sysd = discretise(control.ss(m.A, m.B, m.C, 0), T0)
    num, den = printed_tf(printed_31)
    n = spec.n_actuators
    loops = {}
    for realisation in ("controller canonical", "observer canonical"):
        A, B, C, D = canonical(num, den, sign)
        if realisation == "observer canonical":
            A, B, C = A.T, C.T, B.T
        loops[realisation] = local_closed_loop(sysd.A, sysd.B, sysd.C, [(A, B, C, D)] * n)
    main = loops["controller canonical"]
    F_ours = np.array(design.remote.F, dtype=float)
    perm = PLANT_READINGS[MAIN_READING]
    heave = float(np.asarray(printed_33["F"], dtype=float)[:, perm.index(3)] @ F_ours[:, 3])
    gain_sign = 1 if heave >= 0 else -1
    F_main = printed_gain_matrix(printed_33, perm, gain_sign)
    rho = _max_rho(main.A0, main.B0, N, delays, F_main)
    best = math.inf
    count = 0
    for loop, perm, s in product(loops.values(), PLANT_READINGS.values(), (1, -1)):
        best = min(best, max(_max_rho(loop.A0, loop.B0, N, delays, printed_gain_matrix(printed_33, perm, s)).values()))
        count += 1
    n_x = sysd.A.shape[0]
    n_c = main.A0.shape[0] - n_x
    F_pr = np.array(F_main)
    F_pr[:, n_x:n_x + n_c] = 0.0
    rho_pr = _max_rho(main.A0, main.B0, N, delays, F_pr)
    # Our gain with each controller's states in its own controller canonical form.
    Tinv = [np.linalg.inv(_to_canonical(c)) for c in _our_controllers(design)]
    F_can = np.array(F_ours[:, :n_x + n_c])
    F_can[:, n_x:] = F_ours[:, n_x:n_x + n_c] @ block_diag(*Tinv)

    def blocks(F: np.ndarray) -> tuple[float, float, float]:
        return (float(np.linalg.norm(F[:, :n_x], 2)), float(np.linalg.norm(F[:, n_x:n_x + n_c], 2)),
                float(np.linalg.norm(F[:, n_x + n_c:n_x + n_c + n], 2)))

    F_ours_can = np.hstack([F_can, F_ours[:, n_x + n_c:n_x + n_c + n]])
    return RemoteGainCheck(delays, gain_sign, spectral_radius(main.A0), rho, best, count, rho_pr, blocks(F_main),
                           blocks(F_ours_can))


@dataclass(frozen=True)
class DelayTableCheck:
    """Table I against a bus model's own closed-form delay distribution."""

    model: dict[int, float]        # the bus model's P(d)
    bus_only: tuple[int, ...]      # the delays the bus cycle alone gives (a master writing at once)
    tv: float                      # total variation distance 1/2 sum |p - q|
    tv_bus_only: float             # the same for the bus alone (all mass on its delays, equally)
    chi2: float                    # Pearson's statistic of the printed counts against the model
    dof: int
    baud: int
    n_slaves: int
    cycle_s: float                 # the bus cycle T_BC
    master_cycle: float
    master_spread: float
    D_min: float                   # the shortest FREEZE -> UNSYNC time [s]


def _tv(p: dict[int, float], q: dict[int, float]) -> float:
    keys = set(p) | set(q)
    return 0.5 * math.fsum(abs(p.get(k, 0.0) - q.get(k, 0.0)) for k in keys)


def delay_table_check(profibus_spec: PlantSpec, counts: dict[int, int]) -> DelayTableCheck:
    """Compare printed delay counts with the closed-form distribution of the spec's Profibus model."""
    model = delay_model(profibus_spec.network.profibus, profibus_spec.sampling.T0)
    q = model.distribution
    total = sum(counts.values())
    p = {int(k): v / total for k, v in counts.items()}
    bus_only = model.bus_only_delays
    q_bus = {d: 1.0 / len(bus_only) for d in bus_only}
    chi2 = math.fsum((counts[k] - total * q[int(k)]) ** 2 / (total * q[int(k)]) if q.get(int(k), 0.0) > 0
                     else math.inf for k in counts)
    chi2 += math.fsum(total * v for k, v in q.items() if k not in counts)  # model mass on unseen delays
    prof = profibus_spec.network.profibus
    return DelayTableCheck(q, bus_only, _tv(p, q), _tv(p, q_bus), chi2, len(counts) - 1, prof.baud,
                           model.bus.n_slaves, model.bus.cycle_s, model.cycle, model.spread, model.D_min)


@dataclass(frozen=True)
class PeriodCheck:
    """A single maglev's H-infinity design at one period: nominal stability and the Fig. 8 sensitivity."""

    T: float
    rho: float                  # closed loop at that period
    ks_peak: float              # max over frequency of |K / (1 + K G)| (additive-uncertainty sensitivity)
    ks_peak_hz: float
    additive_margin: float      # 1 / ks_peak: the smallest additive plant error |dG| that can destabilise
    freq_hz: np.ndarray         # the frequency grid of |K / (1 + K G)| [Hz]
    ks: np.ndarray              # |K / (1 + K G)| on it
    controller: Controller      # the design at this period (A, B, C, D)


def ks_response(G: control.StateSpace, ctrl: Controller, n: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """|K / (1 + K G)| on a log grid up to the Nyquist frequency: (frequencies [Hz], magnitudes)."""
    K = control.ss(*ctrl, G.dt)
    w = np.logspace(-1, math.log10(math.pi / G.dt), n) * 1.0
    w[-1] = math.pi / G.dt * (1 - 1e-9)
    KS = control.feedback(K, G)
    mag = np.abs(np.asarray(KS(np.exp(1j * w * G.dt))).reshape(-1))
    return w / (2 * math.pi), mag


def period_check(spec: PlantSpec, index: int, T: float) -> PeriodCheck:
    """Design the spec's H-infinity controller for actuator ``index`` at period ``T`` and evaluate it there."""
    ld = spec.local_design
    G = actuator_discrete_model(spec, index, T)
    d = mixsyn_discrete(G, *(spec_weight(w, T) for w in (ld.W1, ld.W2, ld.W3)), backoff=ld.gamma_backoff)
    c = d.local
    ctrl = (c.A, c.B, c.C, c.D)
    f, mag = ks_response(G, ctrl)
    k = int(np.argmax(mag))
    return PeriodCheck(T, _loop_rho(G, ctrl), float(mag[k]), float(f[k]), float(1.0 / mag[k]), f, mag, ctrl)


def sensitivity_figure(checks: Sequence[PeriodCheck], name: str, label: str) -> str:
    """|K / (1 + K G)| of one maglev at each period (the paper's Fig. 8), as inline SVG."""
    fig, ax = figure(1, 1, size=(6.0, 3.0))
    for c in checks:
        ax.semilogx(c.freq_hz, 20 * np.log10(c.ks), label=f"T0 = {c.T * 1e3:g} ms (peak {c.ks_peak:.3g})")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|K/(1+KG)| [dB]")
    ax.set_title(f"{name}: additive-uncertainty sensitivity, controller designed at each period", fontsize=8.5)
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    return to_svg(fig, label)


def margin_tables(spec: PlantSpec, own: Sequence[Any], reference: Any = None) -> list[Any]:
    """The destabilising-margin tables of the local-only loop (maglevctl.local.margins) without and
    with the integral weight: the spec's own controllers, and the other weight's (given in the spec, or
    designed on a copy of it with W1 swapped, as the simulator's scenarios do)."""
    integral = isinstance(spec.local_design.W1, DiscreteTF)
    other = local_with_weight(spec, CONSTANT_W1 if integral else PAPER_INTEGRAL_W1)
    plain, integ = (other, own) if integral else (own, other)
    return [margin_table(spec, plain, "without integral weight (W1 = 1)", reference),
            margin_table(spec, integ, "with the integral weight", reference)]


def printed_on_printed_model(spec: PlantSpec, printed_31: dict[str, Any], reference: Any) -> float:
    """Spectral radius of the local-only loop of the printed (31) on every maglev (v = -G_R e) with the
    paper's printed model (14) (plants/reference/paper_printed_14_*.csv), at the spec's T0."""
    ref = Path(reference)
    A, B, C = (np.loadtxt(ref / f"paper_printed_14_{k}.csv", delimiter=",", ndmin=2) for k in "ABC")
    sysd = discretise(control.ss(A, B, C, 0), spec.sampling.T0)
    num, den = printed_tf(printed_31)
    return spectral_radius(local_closed_loop(sysd.A, sysd.B, sysd.C, [canonical(num, den, -1.0)] * C.shape[0]).A0)
