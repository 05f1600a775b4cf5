"""Closed-loop simulation of the platform, its network and its disturbances.

One :class:`Experiment` describes a closed loop: the plant (nonlinear, or the
spec's linear model), the local controllers at T0, optionally the remote
observer-based controller at T = N T0, the load, noise and delays.
:func:`run_batch` simulates a batch of runs of it at once (arrays carry a
trailing run axis) and returns a :class:`BatchResult`.

Timing (docs/method.md §5)
--------------------
At every fast instant ``t_j = j T0`` the sensors are sampled,
``y_j = K3 dz(t_j) + noise_j``.  When ``j = k N`` (FREEZE) the remote side
receives ``y_j`` and the previous period's delay ``d_{k-1}`` and computes
``r_k`` with exactly the semantics of
:class:`maglevctl.domain.controllers.RemoteControllerState`; the slaves apply
``r_k`` at ``t_j + d_k T0`` (SYNC/UNSYNC), holding ``r_{k-1}`` until then.
Each local controller steps once per T0 with ``e = r - y``
(:class:`maglevctl.domain.controllers.LocalControllerState`), its output is
saturated at the actuator's voltage limit and held for T0.

Plant integration
-----------------
The nonlinear plant (:mod:`maglevctl.plant.nonlinear`) is integrated between
T0 instants by fixed-step classical RK4 with ``substeps`` steps per T0,
chosen so that ``|lambda|_max h <= RK4_LAMBDA_H`` for the fastest eigenvalue
of the nominal linear model (7 substeps on the paper's rig), which keeps
RK4's local error per step below ``RK4_LAMBDA_H^5 / 120 ~ 1e-7`` of the state
and makes the result deterministic.  The linear plant is stepped by its
exact zero-order-hold discretisation.  The load is placed at the first T0
instant at or after ``disturbances.load.time``.

Randomness and reproducibility
------------------------------
Run ``i`` of seed ``S`` draws everything from its own generator
``Generator(PCG64(SeedSequence(S, spawn_key=(i,))))`` -- the i-th child of
``SeedSequence(S).spawn(...)`` -- in a fixed order: parameter factors, delay
sequence, measurement noise.  Every batched operation is elementwise or a
sum in a fixed order (no BLAS on the run axis), so a run's numbers are bit for
bit the same whatever batch, process or machine computes it.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import block_diag

from maglevctl.domain.threads import small_dense_blas
from maglevctl.domain.design import KalmanGains, LocalController, RemoteController
from maglevctl.plant.nonlinear import (
    FALL_GAP_FRACTION,
    NonlinearPlatform,
    gap_deviation,
    generalised_inertia,
    nonlinear_platform,
    rk4_step,
)
from maglevctl.domain.errors import InputFileError
from maglevctl.domain.spec.model import PlantSpec
from maglevctl.lifted.prediction import LinearPlant, linear_plant
from maglevctl.plant.uncertainty import (
    FACTOR_CLIP_SIGMAS,
    UNCERTAIN_ACTUATOR_PARAMETERS,
    optional_parameters,
    vector_size,
)
from maglevctl.simulate.streams import run_generator, run_streams
from maglevctl.domain.controllers import (
    anti_windup_gain,
    bumpless_gains,
    integrator_conditioning_gain,
    most_probable_delay,
    reinitialisation_gain,
)
from maglevctl.network.grid import design_grid
from maglevctl.plant.model import platform_matrices
from maglevctl.simulate.kernel import fast_steps

Array = NDArray[np.float64]

#: RK4 step size target: |lambda|_max h <= 0.1 keeps the local error per
#: substep below 0.1^5 / 120 ~ 1e-7 (relative), far below sensor noise.
RK4_LAMBDA_H = 0.1

#: At least this many RK4 substeps per T0 whatever the eigenvalues.
MIN_SUBSTEPS = 4

#: The final position error is the mean of z over this last window [s]:
#: long enough to average sensor-noise-driven motion (many closed-loop time
#: constants of ~25-70 ms), short enough to be "final".
FINAL_WINDOW_S = 0.5


#: A thread of the compiled kernel gets at least this many runs: below, the
#: thread's start-up and the copies of its columns cost more than it saves.
MIN_RUNS_PER_THREAD = 32

#: The interpreter's thread switch interval while batches run in threads [s]: a thread returning from
#: the compiled kernel waits for the GIL at most this long while the other thread runs Python (the
#: default 5 ms is about one kernel call; 0.2 ms measured 5-10 % more Monte Carlo throughput).
KERNEL_SWITCH_INTERVAL_S = 2e-4

PlantModel = str  # "nonlinear" | "linear"


class DelaySampler(Protocol):
    """A source of delay sequences: ``draw(rng, n_periods)`` gives delays [T0], one per remote period."""

    def draw(self, rng: np.random.Generator, n_periods: int) -> NDArray[np.int64]: ...


@dataclass(frozen=True)
class Experiment:
    """A closed loop to simulate.

    Attributes
    ----------
    spec : PlantSpec
        Plant, sampling, network, noise, load and uncertainty.
    local : tuple of LocalController
        Local controllers, one per actuator, at T0.
    remote, kalman : RemoteController, KalmanGains or None
        Remote level; ``None`` for local-only.
    duration : float
        Simulated time [s].
    plant_model : {"nonlinear", "linear"}
        Nonlinear force law integrated by RK4, or the spec's linear model (ZOH).
    noise : bool
        Add sensor noise of variance ``spec.kalman.W`` [V^2].
    delay_trace : tuple of int, optional
        Delays (units of T0) per remote period, repeated cyclically if short;
        default: i.i.d. draws from the spec's distribution.
    delay_sampler : DelaySampler, optional
        Draws each run's delay sequence from its generator instead of the
        i.i.d. draws (e.g. :class:`maglevctl.network.events.BusSimulator`, an
        event simulation of the fieldbus); ``delay_trace`` still wins.
    uncertainty : bool
        Draw R, L, K1, K2, Q, mass (and K3 when it has a spread) per run from the spec's relative spreads.
    x0 : tuple of float, optional
        Initial deviation state (contract order); default the operating point.
    substeps : int
        RK4 substeps per T0 (see :func:`rk4_substeps`).
    fall_gap_fraction : float
        A gap deviation beyond this fraction of the operating gap is a fall.
    label : str
    """

    spec: PlantSpec
    local: tuple[LocalController, ...]
    remote: RemoteController | None
    kalman: KalmanGains | None
    duration: float
    plant_model: PlantModel = "nonlinear"
    noise: bool = True
    delay_trace: tuple[int, ...] | None = None
    delay_sampler: DelaySampler | None = None
    uncertainty: bool = False
    x0: tuple[float, ...] | None = None
    substeps: int = MIN_SUBSTEPS
    fall_gap_fraction: float = FALL_GAP_FRACTION
    label: str = "run"
    #: Buffered policy: probability that a packet arrives after d_max (a dropout), i.i.d. per period;
    #: None: the design's network.late_probability.
    late_probability: float | None = None
    #: The runtime safety layer of spec.runtime (docs/method.md §10): anti-windup (as
    #: ``runtime.anti_windup`` unless :attr:`anti_windup` overrides it), the slaves' reference clip, and
    #: the slaves' missed-update counter with hold / ramp / blend (late packets of the gridded policy and
    #: :attr:`link_loss` periods are misses).  False: the loop as designed (the amplifier limit acts at
    #: the plant input only), as before the runtime layer existed.
    runtime: bool = False
    anti_windup: bool | None = None
    #: The remote level is silent (no measurements in, no packets out) for the remote periods starting in
    #: [start, start + length) [s]; needs ``runtime``.
    link_loss: tuple[float, float] | None = None
    #: Switch the local controllers to ``switch_local`` at the first T0 instant at or after this time [s];
    #: with ``runtime`` the switch is bumpless (domain/controllers.bumpless_gains), otherwise the incoming
    #: controllers start from a zero state.
    switch_time: float | None = None
    switch_local: tuple[LocalController, ...] | None = None
    #: The load is lifted off again this long after it was placed [s] (None: it stays).
    load_duration: float | None = None

    @property
    def use_anti_windup(self) -> bool:
        """Anti-windup in this run: runtime layer on and (the override, or the spec) asks for it."""
        if not self.runtime:
            return False
        return self.spec.runtime.anti_windup == "observer" if self.anti_windup is None else self.anti_windup

    @property
    def switch_step(self) -> int | None:
        """The fast step of the controller switch (None: no switch)."""
        if self.switch_time is None or self.switch_local is None:
            return None
        return int(math.ceil(self.switch_time / self.spec.sampling.T0 - 1e-9))

    @cached_property
    def switch_bank(self) -> _LocalBank | None:
        """The incoming controllers' bank (None: no switch)."""
        return None if self.switch_local is None else _local_bank(self.switch_local)

    @property
    def n_steps(self) -> int:
        """Fast steps simulated (duration rounded to T0)."""
        return int(round(self.duration / self.spec.sampling.T0))

    @property
    def n_periods(self) -> int:
        """Remote periods started within the simulation."""
        return -(-self.n_steps // self.spec.sampling.N)

    @cached_property
    def local_bank(self) -> _LocalBank:
        """The local controllers as one block-diagonal bank (built once, shared by the batches)."""
        return _local_bank(self.local)


@dataclass(frozen=True)
class BatchResult:
    """Results of a batch of runs (run axis first).

    Attributes
    ----------
    runs : ndarray of int, shape (K,)
        Run indices.
    fall_time : ndarray, shape (K,)
        Time of fall [s]; NaN if the platform stayed up.
    peak_error : ndarray, shape (K,)
        max |z| of the centre of mass before any fall [m].
    final_error : ndarray, shape (K,)
        Mean z over the last :data:`FINAL_WINDOW_S` [m]; NaN if it fell.
    traces : dict of ndarray, optional
        ``states`` (K, n_steps+1, n_x) deviations; ``outputs`` (K, n_steps, n)
        measured y [V]; ``controls`` (K, n_steps, n) applied v [V];
        ``references`` (K, n_steps, n) applied r [V]; ``delays`` (K, n_periods)
        [T0]; all NaN after a fall.
    """

    runs: NDArray[np.int64]
    fall_time: Array
    peak_error: Array
    final_error: Array
    traces: dict[str, Array] = field(default_factory=dict)

    @property
    def stays_up(self) -> NDArray[np.bool_]:
        return np.isnan(self.fall_time)


def rk4_substeps(spec: PlantSpec) -> int:
    """RK4 substeps per T0 for the spec's nominal plant (see :data:`RK4_LAMBDA_H`)."""
    lam = float(np.max(np.abs(np.linalg.eigvals(platform_matrices(spec).A))))
    return max(MIN_SUBSTEPS, math.ceil(lam * spec.sampling.T0 / RK4_LAMBDA_H))


# --------------------------------------------------------------------------
# Batch-independent linear algebra: y = M x with x of shape (n_in, K).


def _matvec(M: Array, x: Array) -> Array:
    """``M @ x`` column by column in a fixed order; M (n_out, n_in) or (n_out, n_in, K)."""
    n_out, n_in = M.shape[0], M.shape[1]
    if n_in == 0:
        return np.zeros((n_out, x.shape[1]))
    if M.ndim == 2:
        out = M[:, 0, None] * x[0]
        for j in range(1, n_in):
            out = out + M[:, j, None] * x[j]
    else:
        out = M[:, 0, :] * x[0]
        for j in range(1, n_in):
            out = out + M[:, j, :] * x[j]
    return out


@dataclass(frozen=True)
class _LocalBank:
    A: Array
    B: Array
    C: Array
    D: Array
    #: Anti-windup gains (n_c, n), block-diagonal like B (domain/controllers.anti_windup_gain).
    aw: Array
    #: Bumpless-transfer gains on v_prev and e (n_c, n), block-diagonal (domain/controllers.bumpless_gains).
    g_v: Array
    g_e: Array


def _local_bank(local: Sequence[LocalController]) -> _LocalBank:
    n = len(local)
    orders = [c.order for c in local]
    n_c = sum(orders)
    A = block_diag(*[c.A for c in local]) if n_c else np.zeros((0, 0))
    B = np.zeros((n_c, n))
    C = np.zeros((n, n_c))
    D = np.array([float(c.D.reshape(-1)[0]) for c in local])
    o = 0
    for i, c in enumerate(local):
        B[o:o + c.order, i] = c.B.reshape(-1)
        C[i, o:o + c.order] = c.C.reshape(-1)
        o += c.order

    aw, g_v, g_e = np.zeros((n_c, n)), np.zeros((n_c, n)), np.zeros((n_c, n))
    o = 0
    for i, c in enumerate(local):
        aw[o:o + c.order, i] = anti_windup_gain(c)
        g_v[o:o + c.order, i], g_e[o:o + c.order, i] = bumpless_gains(c)
        o += c.order
    return _LocalBank(np.asarray(A, dtype=float).reshape(n_c, n_c), B, C, D, aw, g_v, g_e)


def _switch_state(exp: Experiment, e: Array, v_prev: Array) -> Array:
    """The incoming controllers' state at the switch (n_c', K): bumpless under the runtime layer
    (``x = g_v v_prev + g_e e`` per actuator, domain/controllers.LocalControllerState.switch_to), else zero."""
    new = exp.switch_bank
    assert new is not None
    if not exp.runtime:
        return np.zeros((new.A.shape[0], e.shape[1]))
    return _matvec(new.g_v, v_prev) + _matvec(new.g_e, e)


def unsimulated_spreads(spec: PlantSpec) -> list[str]:
    """The spec's spreads the Monte Carlo cannot draw: the actuators' positions and the period ``T0``.

    The batch shares one sensor map ``J`` (the geometry) and one fast step ``T0`` (the RK4 step and the
    controllers' period are the same clock) across its runs, so a run cannot move either; rather than leave
    them at nominal silently, a Monte Carlo over the spreads of such a spec is refused
    (:func:`check_monte_carlo_spreads`).  verify's robust checks (``robust_sampled`` and the proof) do move them.
    """
    return [f"uncertainty.{name}" for name in ("position", "T0") if getattr(spec.uncertainty, name) > 0]


def check_monte_carlo_spreads(spec: PlantSpec) -> None:
    """Refuse a Monte Carlo over the spreads when the spec has some it cannot draw (InputFileError)."""
    missing = unsimulated_spreads(spec)
    if missing:
        raise InputFileError(
            f"the Monte Carlo cannot draw {' and '.join(missing)} (every run of a batch shares the geometry and "
            "the time step): give them 0 for the Monte Carlo, or check them with verify (robust_sampled and "
            "the robust proof move them)")


def _draws(exp: Experiment, runs: Sequence[int], seed: int
           ) -> tuple[dict[str, Array], NDArray[np.int64], Array, NDArray[np.bool_]]:
    """Per-run parameter factors (n, K), delay indices (K, n_periods), noise (n_steps, n, K) and, under
    the buffered policy, late packets (K, n_periods), drawn last so the other streams do not change."""
    spec = exp.spec
    if exp.uncertainty:
        check_monte_carlo_spreads(spec)
    n = spec.n_actuators
    K = len(runs)
    unc = spec.uncertainty
    if exp.remote is not None:
        delays, probs = exp.remote.delays, np.array(exp.remote.probabilities)
    else:
        grid = design_grid(spec)
        delays, probs = grid.delays, np.array(grid.probabilities)
    probs = probs / probs.sum()
    cdf = delay_cdf(probs)
    # Without the remote level the delays are drawn for the stream's sake only (the noise follows them):
    # i.i.d. draws take one 64-bit output each, so the generator is advanced past them instead.
    skip_delays = exp.remote is None and exp.delay_sampler is None
    factors = {name: np.ones((n, K)) for name in UNCERTAIN_ACTUATOR_PARAMETERS}
    factors["mass"] = np.ones(K)
    d_idx = np.zeros((K, exp.n_periods), dtype=np.int64)
    late = np.zeros((K, exp.n_periods), dtype=bool)
    buffered = exp.remote is not None and exp.remote.policy == "buffered"
    p_late = 0.0 if not buffered else float(
        exp.remote.late_probability if exp.late_probability is None else exp.late_probability)
    if exp.runtime and exp.remote is not None and not buffered:
        # gridded policy under the runtime layer: a packet later than the period is a miss (held r)
        p_late = float(spec.network.late_probability if exp.late_probability is None else exp.late_probability)
    noise = np.zeros((exp.n_steps, n, K))
    sigma_y = math.sqrt(spec.kalman.W)
    # Each run's numbers are drawn in the fixed order into per-run rows (``out=`` fills exactly what
    # ``standard_normal(size)`` returns); clipping, scaling and the transposition to the run-last layout
    # are done once for the batch, elementwise, so the values are those of a per-run computation.
    xi = np.empty((K, vector_size(spec)))
    z = np.empty((K, exp.n_steps, n)) if exp.noise else None
    for col, rng in enumerate(run_streams(seed, runs)):
        rng.standard_normal(out=xi[col])
        if skip_delays:
            rng.bit_generator.advance(exp.n_periods)
        elif exp.delay_sampler is None:
            d_idx[col] = draw_delay_indices(rng, cdf, exp.n_periods)
        else:
            d_idx[col] = _delay_indices(exp.delay_sampler.draw(rng, exp.n_periods), delays)
        if z is not None:
            rng.standard_normal(out=z[col])
        if p_late > 0:  # after every other stream, so a gridded run keeps its numbers
            late[col] = rng.random(exp.n_periods) < p_late
    if exp.uncertainty:
        xi = np.clip(xi, -FACTOR_CLIP_SIGMAS, FACTOR_CLIP_SIGMAS)
        for p, name in enumerate(UNCERTAIN_ACTUATOR_PARAMETERS):
            factors[name] = np.ascontiguousarray((1.0 + getattr(unc, name) * xi[:, p * n:(p + 1) * n]).T)
        base = len(UNCERTAIN_ACTUATOR_PARAMETERS) * n
        factors["mass"] = 1.0 + unc.mass * xi[:, base]
        for k, name in enumerate(optional_parameters(spec)):  # drawn after the mass (plant/uncertainty.py)
            cols = xi[:, base + 1 + k * n:base + 1 + (k + 1) * n]
            factors[name] = np.ascontiguousarray((1.0 + getattr(unc, name) * cols).T)
    if z is not None:
        np.multiply(sigma_y, z.transpose(1, 2, 0), out=noise)
    if exp.delay_trace is not None:
        lookup = {d: i for i, d in enumerate(delays)}
        seq = [lookup[d] for d in exp.delay_trace]
        d_idx[:] = np.array([seq[k % len(seq)] for k in range(exp.n_periods)], dtype=np.int64)[None, :]
    return factors, d_idx, noise, late


def delay_cdf(probs: Array) -> Array:
    """The cumulative distribution ``Generator.choice`` builds from ``p`` (normalised by its last entry)."""
    cdf = np.cumsum(probs)
    cdf /= cdf[-1]
    return cdf


def draw_delay_indices(rng: np.random.Generator, cdf: Array, n: int) -> NDArray[np.int64]:
    """``rng.choice(len(cdf), size=n, p=probs)`` with the cdf computed once.

    The same uniforms and the same inversion as numpy's ``Generator.choice``
    (one ``random`` draw per sample, ``searchsorted(..., side="right")``), so
    the same indices and the same generator state afterwards
    (``tests/test_kernel.py`` checks it against ``choice``); ``choice`` spends
    ~10 us per call validating ``p``, as much as the rest of a run's draws.
    """
    return np.asarray(cdf.searchsorted(rng.random(n), side="right"), dtype=np.int64)


def _delay_indices(drawn: NDArray[np.int64], delays: Sequence[int]) -> NDArray[np.int64]:
    """Indices into ``delays`` of sampled delays [T0]; a delay the design has no model for is an error."""
    lookup = {int(d): i for i, d in enumerate(delays)}
    bad = sorted(set(int(d) for d in drawn) - set(lookup))
    if bad:
        raise InputFileError(f"the delay model gave delay {bad[0]} (units of T0), not in the design's delay set "
                             f"{list(delays)}")
    return np.array([lookup[int(d)] for d in drawn], dtype=np.int64)


def check_delay_trace(trace: Sequence[int], remote: RemoteController) -> tuple[int, ...]:
    """Validate a delay trace against the remote design's delay set.

    Raises
    ------
    InputFileError
        If the trace is empty or holds a delay the design has no model for.
    """
    out = tuple(int(d) for d in trace)
    if not out:
        raise InputFileError("delay trace is empty")
    bad = sorted(set(out) - set(remote.delays))
    if bad:
        raise InputFileError(f"delay trace holds delay {bad[0]} (units of T0), not in the design's delay set "
                             f"{list(remote.delays)}")
    return out


def _thread_blocks(K: int, threads: int | None) -> list[slice]:
    """Consecutive run blocks, one per thread, each of at least :data:`MIN_RUNS_PER_THREAD` runs."""
    t = (os.cpu_count() or 1) if threads is None else threads
    t = max(1, min(t, K // MIN_RUNS_PER_THREAD))
    edges = [K * i // t for i in range(t + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(t)]


def run_batch(exp: Experiment, runs: Sequence[int], seed: int, keep_traces: bool = False,
              engine: str = "numba", threads: int | None = None) -> BatchResult:
    """Simulate runs ``runs`` of ``exp`` with seed ``seed``, vectorised over runs.

    Parameters
    ----------
    exp : Experiment
    runs : sequence of int
        Run indices (each selects its own random stream).
    seed : int
        Monte Carlo seed.
    keep_traces : bool
        Return the full time histories (memory ~ K n_steps n_x doubles).
    engine : {"numba", "numpy"}
        ``"numba"``: the fast steps of each remote period run in the compiled
        kernel :func:`maglevctl.simulate.kernel.fast_steps` (one call per
        period; local-only, one call in all); ``"numpy"``: the original
        array-at-a-time loop, kept as the reference the kernel is tested
        against.  Both give the same numbers to rounding.
    threads : int, optional
        Threads for a local-only batch in the compiled kernel (default: the
        machine's cores; a thread gets at least :data:`MIN_RUNS_PER_THREAD`
        runs).  The hierarchical loop steps one remote period per call and
        stays on one thread.

    Returns
    -------
    BatchResult
    """
    spec = exp.spec
    runs_arr = np.asarray(list(runs), dtype=np.int64)
    K = len(runs_arr)
    n = spec.n_actuators
    T0, N = spec.sampling.T0, spec.sampling.N
    n_steps = exp.n_steps
    factors, d_idx, noise, late = _draws(exp, runs_arr, seed)
    plant = nonlinear_platform(spec, factors if exp.uncertainty else None, runs=K,
                               fall_gap_fraction=exp.fall_gap_fraction)
    linear = linear_plant(spec) if exp.plant_model == "linear" else None
    nx = plant.n_x
    bank = exp.local_bank
    lim = plant.voltage_limit
    load = spec.disturbances.load
    load_step = n_steps + 1 if load is None else int(math.ceil(load.time / T0 - 1e-9))
    load_end = n_steps + 2 if load is None or exp.load_duration is None else \
        int(math.ceil((load.time + exp.load_duration) / T0 - 1e-9))
    w_load = plant.load_force[:, None] * np.ones((1, K))
    w_zero = np.zeros_like(w_load)
    MM_free = generalised_inertia(plant, loaded=False)
    MM_load = generalised_inertia(plant, loaded=True)
    h = T0 / exp.substeps

    x = np.zeros((nx, K)) if exp.x0 is None else np.asarray(exp.x0, dtype=float)[:, None] * np.ones((1, K))
    xc = np.zeros((bank.A.shape[0], K))
    alive = np.ones(K, dtype=bool)
    fall_time = np.full(K, np.nan)

    remote = exp.remote
    if remote is not None:
        assert exp.kalman is not None

        ds = list(remote.delays)
        A_st = np.stack([remote.A_star[d] for d in ds])
        B_st = np.stack([remote.B_star[d] for d in ds])
        L_st = np.stack([exp.kalman.L[d] for d in ds])
        Ck = exp.kalman.C
        F = remote.F
        n_psi = A_st.shape[1]
        n_r = F.shape[0]
        psi_hat = np.zeros((n_psi, K))
        r_prev = np.zeros((n_r, K))
        C_int = remote.C_int  # None: every output is integrated (s - y exactly, no product)
        s = np.zeros((remote.integrator_map.shape[0], K))
        first = ds.index(most_probable_delay(remote))
        delays_T0 = np.array(ds, dtype=np.int64)[d_idx]  # (K, n_periods)
        buffered = remote.policy == "buffered"
        if buffered:
            # The slaves' buffer (remote/policies.py): r_k is applied at the d_max-th tick, or, if its
            # packet is late, never; the observer predicts with the dropout mode (keyed N) after a late
            # period.  Mode index 0 on time, 1 late.
            modes = [remote.d_max, remote.N]
            A_st = np.stack([remote.mode_pair(d)[0] for d in modes])
            B_st = np.stack([remote.mode_pair(d)[1] for d in modes])
            L_st = np.stack([exp.kalman.L[d] for d in modes])
            first = 0
            d_idx = late.astype(np.int64)
            delays_T0 = np.where(late, N, remote.d_max).astype(np.int64)
    r_applied = np.zeros((n, K))
    r_before = np.zeros((n, K))
    r_held = np.zeros((n, K))
    r_k = np.zeros((n, K))

    def predict(k: int, y: Array) -> tuple[Array, Array]:
        """The Kalman predictor at FREEZE of period k, with the delay of period k - 1 known: (that delay's
        mode index per run, the new psi_hat); the plain and the runtime remote step share it."""
        prev = np.full(K, first) if k == 0 else d_idx[:, k - 1]
        A = np.moveaxis(A_st[prev], 0, -1)
        B = np.moveaxis(B_st[prev], 0, -1)
        L = np.moveaxis(L_st[prev], 0, -1)
        psi_pred = _matvec(A, psi_hat) + _matvec(B, r_prev)
        return prev, psi_pred + _matvec(L, y - _matvec(Ck, psi_pred))

    def remote_update(k: int, y: Array) -> tuple[Array, Array]:
        """The remote step at FREEZE of period k (fast step kN): (r_k, what the slaves hold before it)."""
        nonlocal psi_hat, s, r_prev, r_held
        _, psi_hat = predict(k, y)
        state = np.concatenate([psi_hat, s]) if remote.integral else psi_hat
        # what the slaves hold at the period's start: r_{k-1}, unless its packet was late (buffered)
        before = r_prev if not (buffered and k > 0) else np.where(late[:, k - 1][None, :], r_held, r_prev)
        r_held = before
        r_new = -_matvec(F, state)
        if remote.integral:
            s = s - (y if C_int is None else _matvec(C_int, y))
        r_prev = r_new
        return r_new, before

    rt = exp.runtime and remote is not None
    use_aw = exp.use_anti_windup
    if rt:
        # The runtime layer (domain/controllers.py: RemoteControllerState with r_limit / anti_windup /
        # reinitialise, SlaveLink), vectorised over runs; every slave sees the same misses.
        if buffered:
            raise ValueError("the runtime layer's missed-update policy is simulated for the gridded policy only")
        r_lim = spec.runtime_reference_limit
        hold, ramp = spec.runtime.hold_periods, spec.runtime.ramp_periods
        reinit = np.stack([reinitialisation_gain(exp.kalman, d) for d in ds])
        if remote.integral and use_aw:
            G_s = integrator_conditioning_gain(remote)
        T = spec.remote_period
        if exp.link_loss is not None:
            t_lo, t_len = exp.link_loss
            lost = [t_lo - 1e-9 <= k * T < t_lo + t_len - 1e-9 for k in range(exp.n_periods)]
        else:
            lost = [False] * exp.n_periods
        misses = np.zeros(K, dtype=np.int64)
        blend = np.zeros(K, dtype=np.int64)
        missed = np.zeros(K, dtype=bool)
        r_cur = np.zeros((n, K))
        r_hold = np.zeros((n, K))
        r_base = np.zeros((n, K))

    def link_miss(mask: NDArray[np.bool_]) -> None:
        """SlaveLink.update(None) for the runs in ``mask``."""
        nonlocal r_cur, r_hold
        first_miss = mask & (misses == 0)
        r_hold = np.where(first_miss[None, :], r_cur, r_hold)
        misses[mask] += 1
        blend[mask] = 0
        m = misses.astype(float)
        ramped = r_hold * (1.0 - (m - hold) / ramp)
        new = np.where((misses <= hold)[None, :], r_hold, np.where((misses < hold + ramp)[None, :], ramped, 0.0))
        r_cur = np.where(mask[None, :], new, r_cur)

    def link_receive(packet: Array, mask: NDArray[np.bool_]) -> None:
        """SlaveLink.update(packet) for the runs in ``mask``."""
        nonlocal r_cur, r_base
        r_new = np.minimum(np.maximum(packet, -r_lim), r_lim)
        back = mask & (misses > 0)
        misses[back] = 0
        r_base = np.where(back[None, :], r_cur, r_base)
        blend[back] = 1
        bl = mask & (blend > 0)
        w = blend.astype(float) / ramp
        mixed = (1.0 - w) * r_base + w * r_new
        r_cur = np.where(bl[None, :], mixed, np.where(mask[None, :], r_new, r_cur))
        blend[:] = np.where(bl, np.where(blend >= ramp, 0, blend + 1), blend)

    def remote_update_rt(k: int, y: Array) -> tuple[Array, Array]:
        """remote_update under the runtime layer: (the slaves' reference after this period's packet, before it)."""
        nonlocal psi_hat, s, r_prev, missed
        if k > 0 and missed.any():
            link_miss(missed)
        before = r_cur
        if lost[k]:
            missed = np.ones(K, dtype=bool)
            return before, before
        prev, psi_hat = predict(k, y)
        if k > 0 and missed.any():
            # reconnection: the predictor restarts from the fresh measurement (RemoteControllerState.reinitialise)
            fresh = _matvec(np.moveaxis(reinit[prev], 0, -1), y)
            fresh[-n:] = r_cur
            psi_hat = np.where(missed[None, :], fresh, psi_hat)
        state = np.concatenate([psi_hat, s]) if remote.integral else psi_hat
        r_new = -_matvec(F, state)
        r_sat = np.minimum(np.maximum(r_new, -r_lim), r_lim)
        if remote.integral:
            s = s - (y if C_int is None else _matvec(C_int, y))
            if use_aw:
                clipped = np.any(r_sat != r_new, axis=0)
                s = np.where(clipped[None, :], s + _matvec(G_s, r_new - r_sat), s)
        delivered = ~late[:, k]
        link_receive(r_sat, delivered)
        r_prev = r_cur
        missed = ~delivered
        return r_cur, before

    update = remote_update_rt if rt else remote_update
    js = exp.switch_step
    js = js if js is not None and 0 < js < n_steps else None
    v_last = np.zeros((n, K))

    if keep_traces:
        tr_states = np.empty((n_steps + 1, nx, K))
        tr_states[0] = x
        tr_y = np.empty((n_steps, n, K))
        tr_v = np.empty((n_steps, n, K))
        tr_r = np.empty((n_steps, n, K))
    zc = plant.n  # index of the centre-of-mass gap z
    z_abs_max = np.abs(x[zc]).copy()
    final_from = max(0, n_steps - int(round(FINAL_WINDOW_S / T0)))
    z_sum = np.zeros(K)
    if engine == "numba":
        c = np.ascontiguousarray  # the kernel's run loops expect C order
        empty = np.zeros((0, 0, 0))
        lin = linear if linear is not None else LinearPlant(*(np.zeros((1, 1)),) * 4)
        op = plant.op
        # per-run arrays (..., K): parameters (read) and the loop's state (stepped in place)
        params = [c(a) for a in (op.g0, op.I0, op.k, op.P0, plant.R, 1.0 / plant.L, plant.Q, plant.K3, lim,
                                 plant.fall_gap, 1.0 / MM_free, 1.0 / MM_load, w_load)]
        x = c(x)
        noise = c(noise)
        state = [x, xc, alive, fall_time, z_abs_max, z_sum, v_last]
        tr = [tr_states, tr_y, tr_v, tr_r] if keep_traces else [empty] * 4
        cur = [bank]  # the local bank in use (the switch replaces it)

        def kernel(j0: int, j1: int, r_seq: Array, noise_: Array, state_: list[Array], params_: list[Array],
                   tr_: list[Array]) -> None:
            g0, I0, kf, P0, R, inv_L, Q, K3, lim_, fall_gap, inv_MM_free, inv_MM_load, w = params_
            b = cur[0]
            fast_steps(j0, j1, r_seq, noise_, *state_, linear is not None, plant.J, g0, I0, kf, P0, R, inv_L, Q, K3,
                       lim_, fall_gap, inv_MM_free, inv_MM_load, w, lin.Ad, lin.Bd, lin.Ed, lin.C,
                       b.A, b.B, b.C, b.D, b.aw, use_aw, h, exp.substeps, load_step, load_end, final_from, T0, keep_traces,
                       *tr_)

        def advance(j0: int, j1: int, r_seq: Array) -> None:
            """Fast steps j0..j1-1 (one thread), switching the local controllers at step js."""
            if js is None or not j0 <= js < j1:
                kernel(j0, j1, r_seq, noise, state, params, tr)
                return
            if js > j0:
                kernel(j0, js, c(r_seq[:js - j0]), noise, state, params, tr)
            dz_s = gap_deviation(plant, state[0]) if linear is None else _matvec(linear.C, state[0]) / plant.K3
            state[1] = c(_switch_state(exp, r_seq[js - j0] - (plant.K3 * dz_s + noise[js]), state[6]))
            cur[0] = exp.switch_bank
            kernel(js, j1, c(r_seq[js - j0:]), noise, state, params, tr)

        if remote is None and js is not None:
            advance(0, n_steps, np.zeros((n_steps, n, K)))
        elif remote is None:
            # One call for the whole run; the runs split over threads (the kernel releases the GIL and
            # every run is independent, so the numbers do not depend on the split).
            r_zero = np.zeros((n_steps, n, K))
            blocks = _thread_blocks(K, threads)
            if len(blocks) == 1:
                kernel(0, n_steps, r_zero, noise, state, params, tr)
            else:
                def cut(arrays: list[Array], sl: slice) -> list[Array]:
                    return [a if a.size == 0 else c(a[..., sl]) for a in arrays]

                jobs = [(sl, cut(state, sl), cut(tr, sl)) for sl in blocks]
                with ThreadPoolExecutor(len(blocks)) as pool:
                    list(pool.map(lambda job: kernel(0, n_steps, r_zero[..., job[0]], c(noise[..., job[0]]), job[1],
                                                     cut(params, job[0]), job[2]), jobs))
                for sl, st, tr_part in jobs:
                    for dst, src in zip(state + tr, st + tr_part):
                        if dst.size:
                            dst[..., sl] = src
        else:
            with np.errstate(all="ignore"):
                for k in range(exp.n_periods):
                    j0, j1 = k * N, min((k + 1) * N, n_steps)
                    dz = gap_deviation(plant, x) if linear is None else _matvec(linear.C, x) / plant.K3
                    r_k, r_before = update(k, plant.K3 * dz + noise[j0])
                    late_m = (np.arange(j1 - j0)[:, None] >= delays_T0[None, :, k])[:, None, :]
                    advance(j0, j1, c(np.where(late_m, r_k[None], r_before[None])))
    elif engine != "numpy":
        raise ValueError(f"unknown engine {engine!r} (numba or numpy)")
    else:
        with np.errstate(all="ignore"):
            for j in range(n_steps):
                k, m = divmod(j, N)
                dz = gap_deviation(plant, x) if linear is None else _matvec(linear.C, x) / plant.K3
                y = plant.K3 * dz + noise[j]
                if remote is not None:
                    if m == 0:
                        r_k, r_before = update(k, y)
                    r_applied = np.where((m >= delays_T0[:, k])[None, :], r_k, r_before)
                e = r_applied - y
                if j == js:
                    xc = _switch_state(exp, e, v_last)
                    bank = exp.switch_bank
                v = _matvec(bank.C, xc) + bank.D[:, None] * e
                xc = _matvec(bank.A, xc) + _matvec(bank.B, e)
                v_raw = v
                v = np.minimum(np.maximum(v, -lim), lim)
                if use_aw:  # the kernel's order: actuator by actuator, saturated runs only
                    for i in range(n):
                        dv = v[i] - v_raw[i]
                        xc = np.where((dv != 0)[None, :], xc + bank.aw[:, i, None] * dv, xc)
                v_last = v
                loaded = load_step <= j < load_end
                if linear is None:
                    x_new = rk4_step(plant, x, v, w_load if loaded else w_zero, MM_load if loaded else MM_free,
                                     h, exp.substeps)
                else:
                    x_new = _matvec(linear.Ad, x) + _matvec(linear.Bd, v)
                    if loaded:
                        x_new = x_new + _matvec(linear.Ed, w_load)
                dz_new = gap_deviation(plant, x_new) if linear is None else _matvec(linear.C, x_new) / plant.K3
                out = np.any(~(np.abs(dz_new) <= plant.fall_gap), axis=0)  # also catches NaN / inf
                falls = alive & out
                fall_time[falls] = (j + 1) * T0
                alive = alive & ~out
                x = np.where(alive[None, :], x_new, x)
                z_abs_max = np.where(alive, np.maximum(z_abs_max, np.abs(x[zc])), z_abs_max)
                if j + 1 > final_from:
                    z_sum = z_sum + x[zc]
                if keep_traces:
                    tr_states[j + 1] = x
                    tr_y[j] = y
                    tr_v[j] = v
                    tr_r[j] = r_applied
    final = np.where(np.isnan(fall_time), z_sum / max(1, n_steps - final_from), np.nan)
    traces: dict[str, Array] = {}
    if keep_traces:
        traces = {
            "states": np.moveaxis(tr_states, -1, 0).copy(),
            "outputs": np.moveaxis(tr_y, -1, 0).copy(),
            "controls": np.moveaxis(tr_v, -1, 0).copy(),
            "references": np.moveaxis(tr_r, -1, 0).copy(),
            "delays": (delays_T0.astype(float) if remote is not None else np.zeros((K, exp.n_periods))),
        }
        t = np.arange(n_steps + 1) * T0
        for col in range(K):
            if not np.isnan(fall_time[col]):
                after = t > fall_time[col] + 0.5 * T0
                traces["states"][col, after] = np.nan
                for key in ("outputs", "controls", "references"):
                    traces[key][col, after[:-1]] = np.nan
    return BatchResult(runs=runs_arr, fall_time=fall_time, peak_error=z_abs_max, final_error=final, traces=traces)


def time_axis(exp: Experiment) -> Array:
    """Sample instants ``j T0``, j = 0..n_steps [s]."""
    return np.arange(exp.n_steps + 1) * exp.spec.sampling.T0


# --------------------------------------------------------------------------
# Monte Carlo.


@dataclass(frozen=True)
class Distribution:
    """Summary statistics of a sample (NaNs excluded)."""

    count: int
    mean: float
    std: float
    p05: float
    p50: float
    p95: float
    max: float


def distribution(values: Array) -> Distribution:
    """Statistics of the finite entries of ``values``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        nan = float("nan")
        return Distribution(0, nan, nan, nan, nan, nan, nan)
    p = np.percentile(v, [5, 50, 95])
    return Distribution(int(v.size), float(v.mean()), float(v.std()), float(p[0]), float(p[1]), float(p[2]),
                        float(v.max()))


@dataclass(frozen=True)
class MonteCarloResult:
    """Per-run outcomes of a Monte Carlo study, in run order."""

    seed: int
    runs: int
    fall_time: Array
    peak_error: Array
    final_error: Array
    traces: dict[str, Array] = field(default_factory=dict)

    @property
    def stays_up_share(self) -> float:
        return float(np.mean(np.isnan(self.fall_time)))

    @property
    def peak(self) -> Distribution:
        return distribution(self.peak_error)

    @property
    def final(self) -> Distribution:
        return distribution(self.final_error)

    @property
    def falls(self) -> Distribution:
        return distribution(self.fall_time)


#: Runs per batch: large enough that numpy's per-call overhead is amortised
#: over the run axis, small enough for per-batch memory (noise and traces).
DEFAULT_CHUNK = 128


def chunks(runs: int, chunk: int = DEFAULT_CHUNK) -> list[range]:
    """Split run indices 0..runs-1 into consecutive ranges of at most ``chunk``."""
    return [range(a, min(a + chunk, runs)) for a in range(0, runs, chunk)]


def merge(seed: int, runs: int, parts: Sequence[BatchResult]) -> MonteCarloResult:
    """Assemble batch results (any order) into run order."""
    order = np.concatenate([p.runs for p in parts])
    idx = np.argsort(order, kind="stable")
    if not np.array_equal(order[idx], np.arange(runs)):
        raise ValueError("batches do not cover the runs exactly once")
    cat = {name: np.concatenate([getattr(p, name) for p in parts])[idx]
           for name in ("fall_time", "peak_error", "final_error")}
    traces: dict[str, Array] = {}
    if parts and parts[0].traces:
        traces = {key: np.concatenate([p.traces[key] for p in parts])[idx] for key in parts[0].traces}
    return MonteCarloResult(seed=seed, runs=runs, traces=traces, **cat)


@small_dense_blas
def monte_carlo(
    exp: Experiment,
    runs: int,
    seed: int,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[int], None] | None = None,
    keep_traces: bool = False,
    engine: str = "numba",
    threads: int | None = None,
) -> MonteCarloResult:
    """Simulate ``runs`` runs in this process, batch by batch.

    ``progress`` is called with the number of runs finished after each batch;
    ``engine`` as in :func:`run_batch`.  With the compiled engine the batches
    run in ``threads`` threads (default: the machine's cores): the kernel
    releases the GIL and numpy's random fills do too, so two batches proceed
    at once; each batch is computed exactly as alone and merged by run index,
    so the result does not depend on the thread count.
    """
    parts_of = chunks(runs, chunk)
    t = (os.cpu_count() or 1) if threads is None else threads
    if engine == "numba" and t > 1 and len(parts_of) > 1:
        def one(r: range) -> BatchResult:
            return run_batch(exp, r, seed, keep_traces=keep_traces, engine=engine, threads=1)

        parts = []
        # A thread leaving the compiled kernel needs the GIL back; while the other thread draws its next
        # batch in Python it would wait for up to the interpreter's switch interval (5 ms, about a
        # kernel call's length), so the interval is shortened while the batches run.
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, KERNEL_SWITCH_INTERVAL_S))
        try:
            with ThreadPoolExecutor(min(t, len(parts_of))) as pool:
                for part in pool.map(one, parts_of):
                    parts.append(part)
                    if progress is not None:
                        progress(len(part.runs))
        finally:
            sys.setswitchinterval(switch)
        return merge(seed, runs, parts)
    parts = []
    for r in parts_of:
        parts.append(run_batch(exp, r, seed, keep_traces=keep_traces, engine=engine, threads=threads))
        if progress is not None:
            progress(len(r))
    return merge(seed, runs, parts)
