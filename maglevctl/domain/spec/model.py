"""The plant spec: a validated, immutable description of a maglev rig.

All quantities are SI: ohms, henries, newtons per ampere, newtons per metre,
volts per metre, volt-seconds per metre, kilograms, kilogram-square-metres,
seconds, metres.  Field names follow the physics of docs/method.md §2
(``R``, ``L``, ``K1``, ``K2``, ``K3``, ``Q``) and each field's description
states its unit, so ``maglevctl schema`` documents the format.

Models are frozen and forbid unknown keys: a typo in a spec is an error, not
a silently ignored setting.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from maglevctl.domain.solvers import resolve_solver
import numpy as np

#: Probabilities of the delay distribution must sum to one within this
#: tolerance: the paper's measured shares are printed to four digits.
PROBABILITY_SUM_TOLERANCE = 1e-6

#: Ratio of the third to the largest singular value of the actuator
#: geometry matrix below which the actuators count as collinear (z, alpha,
#: beta not all actuated): a rank decision on a 3-column matrix of metres.
COLLINEAR_TOLERANCE = 1e-9

PositiveFloat = Annotated[float, Field(gt=0)]
Matrix = list[list[float]]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Inertia(_Frozen):
    """Principal moments of inertia of the platform about its centre of mass [kg m^2]."""

    Jxx: PositiveFloat = Field(description="Moment about the x axis (roll, alpha) [kg m^2].")
    Jyy: PositiveFloat = Field(description="Moment about the y axis (pitch, beta) [kg m^2].")
    Jzz: PositiveFloat | None = Field(None, description="Moment about the vertical axis [kg m^2]; not used by the linear model.")


class LinearModel(_Frozen):
    """An explicit platform model in the contract's state order.

    x = (I_1..I_n, z, zdot, alpha, alphadot, beta, betadot), u = (v_1..v_n),
    y = (y_1..y_n).  Each matrix is given inline (a list of rows) or as the
    name of a comma-separated file relative to the spec's directory.
    """

    A: Matrix | str = Field(description="State matrix, (n+6) x (n+6), 1/s; rows inline or a CSV file name.")
    B: Matrix | str = Field(description="Input matrix, (n+6) x n; rows inline or a CSV file name.")
    C: Matrix | str = Field(description="Output matrix, n x (n+6), V per state unit; rows inline or a CSV file name.")
    source: str = Field("", description="Where the model comes from (free text, shown by `check`).")


class Platform(_Frozen):
    """The levitated body."""

    kind: Literal["rigid", "single"] = Field(
        "rigid",
        description="'rigid': a rigid platform (z, alpha, beta) under n >= 3 maglevs; 'single': one maglev alone.",
    )
    mass: PositiveFloat = Field(description="Levitated mass [kg] (platform including load, or the single maglev's).")
    inertia: Inertia | None = Field(None, description="Required for a rigid platform.")
    linear_model: LinearModel | None = Field(
        None, description="Explicit linear model; by default the model is derived from the geometry."
    )


class Actuator(_Frozen):
    """One maglev: coil, magnet and sensor (docs/method.md §2.1)."""

    name: str = Field(min_length=1, description="Unique name, used in artefacts and generated code.")
    position: tuple[float, float] = Field(
        (0.0, 0.0), description="Horizontal position (x, y) from the platform's centre of mass [m]."
    )
    R: PositiveFloat = Field(description="Coil resistance [ohm].")
    L: PositiveFloat = Field(description="Coil inductance [H].")
    K1: float = Field(description="Force per coil current at the operating point [N/A]; < 0 (more current pulls "
                                  "the platform up), as the nonlinear force law needs.")
    K2: float = Field(description="Force per gap displacement [N/m]; > 0 (destabilising stiffness: the pull weakens "
                                  "as the gap opens), as the nonlinear force law needs.")
    K3: float = Field(description="Sensor gain [V/m].")
    Q: float = Field(ge=0, description="Motional-EMF constant [V s/m].")
    voltage_limit: PositiveFloat = Field(10.0, description="Actuator saturation |v| <= limit [V].")

    @field_validator("name")
    @classmethod
    def _storable_name(cls, value: str) -> str:
        # Names become HDF5 group names (/local/<name>); code generators
        # sanitise everything else.
        if "/" in value or "\0" in value or value.strip() in ("", ".", ".."):
            raise ValueError("must not contain '/' or NUL, nor be blank, '.' or '..'")
        return value

    @field_validator("K3")
    @classmethod
    def _nonzero(cls, value: float) -> float:
        if value == 0:
            raise ValueError("must be non-zero")
        return value

    @field_validator("K1")
    @classmethod
    def _pulls_up(cls, value: float) -> float:
        # The force law of maglevctl.plant.nonlinear (simulate) needs it; checked here so that
        # check and every design stage refuse the spec too, not only simulate.
        if not value < 0:
            raise ValueError(f"must be < 0 (more current pulls the platform up; got {value:g})")
        return value

    @field_validator("K2")
    @classmethod
    def _weakens_with_gap(cls, value: float) -> float:
        if not value > 0:
            raise ValueError(f"must be > 0 (the pull weakens as the gap opens; got {value:g})")
        return value


#: The largest rate ratio N.  The lifting keeps N powers of the fast model
#: and every delay 1..N-1 has its own lifted pair, so the work grows as N^2;
#: the paper's rig has N = 4, and a remote level a thousand times slower
#: than the local one is no longer a networked dual-rate design.
MAX_RATE_RATIO = 1000


class Sampling(_Frozen):
    """Fast local period T0 and the rate ratio N (remote period T = N T0)."""

    T0: PositiveFloat = Field(description="Local (fast) sampling period [s].")
    N: int = Field(ge=2, le=MAX_RATE_RATIO, description="Rate ratio: the remote period is T = N * T0 (2..1000).")


#: The standard Profibus-DP baud rates [bit/s] (IEC 61158 / EN 50170).
PROFIBUS_BAUD_RATES: tuple[int, ...] = (
    9_600, 19_200, 45_450, 93_750, 187_500, 500_000, 1_500_000, 3_000_000, 6_000_000, 12_000_000,
)

#: Default bus parameters per baud rate, in bit times: (upper baud of the
#: column, T_QUI, T_SET, min T_SDR, max T_SDR, T_SL).  The published table of
#: default times (PROFIBUS manual, "Time ratios"; the same values are the
#: defaults of common configuration tools); the first column covers every
#: rate up to 187.5 kbit/s.
PROFIBUS_DEFAULTS_TABLE: tuple[tuple[int, int, int, int, int, int], ...] = (
    (187_500, 0, 1, 11, 60, 100),
    (500_000, 0, 1, 11, 100, 200),
    (1_500_000, 0, 1, 11, 150, 300),
    (3_000_000, 3, 4, 11, 250, 400),
    (6_000_000, 6, 8, 11, 450, 600),
    (12_000_000, 9, 16, 11, 800, 1000),
)

#: T_SYN, the synchronisation pause before every request [bit times].
PROFIBUS_T_SYN = 33
#: T_ID1, idle time after a response before the next request [bit times]:
#: 37 on masters built on the ASPC2 controller; other masters differ.
PROFIBUS_T_ID1 = 37
#: Typical slave response time T_SDR of current DP slave ASICs [bit times]
#: (the value behind the published 300 t_bit per message cycle).
PROFIBUS_TYPICAL_TSDR = 32


def profibus_defaults(baud: int) -> dict[str, int]:
    """The default bus parameters at ``baud`` [bit times].

    T_ID2 (idle after a telegram without reply: the token, a broadcast) must
    be at least max T_SDR, and is max T_SDR by default.
    """
    for upper, t_qui, t_set, min_tsdr, max_tsdr, t_sl in PROFIBUS_DEFAULTS_TABLE:
        if baud <= upper:
            return {"t_qui": t_qui, "t_set": t_set, "min_tsdr": min_tsdr, "max_tsdr": max_tsdr,
                    "slot_time": t_sl, "t_syn": PROFIBUS_T_SYN, "t_id1": PROFIBUS_T_ID1, "t_id2": max_tsdr,
                    "tsdr": PROFIBUS_TYPICAL_TSDR}
    raise ValueError(f"baud {baud} above 12 Mbit/s")


BitTimes = Annotated[int, Field(ge=0, le=65535)]


class ProfibusSlave(_Frozen):
    """One DP slave and its cyclic data."""

    name: str = Field(min_length=1, description="Slave name (e.g. the maglev it serves).")
    inputs: int = Field(ge=0, le=244, description="Input bytes the slave sends to the master per cycle.")
    outputs: int = Field(ge=0, le=244, description="Output bytes the master sends to the slave per cycle.")
    tsdr: BitTimes | None = Field(
        None, description="This slave's response time T_SDR [bit times]; default bus.tsdr."
    )


class ProfibusBusParameters(_Frozen):
    """Bus parameters in bit times; each omitted one takes the standard default of the baud rate."""

    t_syn: BitTimes | None = Field(None, description="Synchronisation pause T_SYN before a request [bit times]; 33.")
    min_tsdr: BitTimes | None = Field(None, description="min T_SDR: earliest slave response [bit times]; 11.")
    max_tsdr: BitTimes | None = Field(
        None, description="max T_SDR: latest slave response [bit times]; 60/100/150/250/450/800 at "
        "<=187.5k/500k/1.5M/3M/6M/12M bit/s.")
    slot_time: BitTimes | None = Field(
        None, description="Slot time T_SL: how long the master waits for an answer [bit times]; "
        "100/200/300/400/600/1000.")
    t_id1: BitTimes | None = Field(None, description="T_ID1: master idle after a response [bit times]; 37 (ASPC2).")
    t_id2: BitTimes | None = Field(
        None, description="T_ID2: master idle after a telegram without reply (token, broadcast) [bit times]; "
        "max T_SDR.")
    tsdr: BitTimes | None = Field(None, description="Typical slave response time T_SDR [bit times]; 32.")


class ProfibusMaster(_Frozen):
    """The master's application cycle: read the frozen inputs, compute, write the outputs."""

    cycle: float = Field(ge=0, description="Mean time from the frozen inputs' arrival to the outputs' write [s].")
    spread: float = Field(
        0.0, ge=0, description="Half-width of its uniform spread [s]: the cycle lies in cycle +- spread.")

    @model_validator(mode="after")
    def _nonnegative(self) -> ProfibusMaster:
        if self.spread > self.cycle:
            raise ValueError("spread: must not exceed cycle (the cycle cannot be negative)")
        return self


class Profibus(_Frozen):
    """A single-master Profibus-DP configuration with FREEZE/SYNC/UNSYNC (the timing model of docs/bus.md)."""

    baud: int = Field(description="Baud rate [bit/s]: 9600, 19200, 45450, 93750, 187500, 500000, 1500000, "
                                  "3000000, 6000000 or 12000000.")
    slaves: list[ProfibusSlave] = Field(min_length=1, description="DP slaves in polling order.")
    bus: ProfibusBusParameters = Field(ProfibusBusParameters(), description="Bus parameters (defaults per baud).")
    master: ProfibusMaster = Field(description="The master's application cycle.")
    slave_clock: Literal["freeze", "free"] = Field(
        "freeze",
        description="'freeze': the slaves restart their T0 clock at FREEZE (the delay counts from it); 'free': "
        "their T0 clocks run on, FREEZE latches the last sample and the delay counts from that sample's tick.",
    )
    clock_drift: float = Field(
        1e-4, ge=0, le=1e-2,
        description="With slave_clock 'free': relative rate of the slaves' clocks against the master's (fraction; "
        "1e-4 = 100 ppm), used by the event simulation.",
    )

    @field_validator("baud")
    @classmethod
    def _standard_baud(cls, value: int) -> int:
        if value not in PROFIBUS_BAUD_RATES:
            raise ValueError(f"{value} bit/s is not a Profibus-DP rate ({', '.join(map(str, PROFIBUS_BAUD_RATES))})")
        return value

    @model_validator(mode="after")
    def _check(self) -> Profibus:
        names = [s.name for s in self.slaves]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise _FieldError(f"slaves[{i}].name", f"duplicate slave name {name!r}")
        p = self.parameters
        if p["min_tsdr"] > p["max_tsdr"]:
            raise _FieldError("bus.min_tsdr", f"{p['min_tsdr']} exceeds max_tsdr {p['max_tsdr']}")
        if p["slot_time"] <= p["max_tsdr"]:
            raise _FieldError("bus.slot_time", f"{p['slot_time']} must exceed max_tsdr {p['max_tsdr']}")
        if p["t_id2"] < p["max_tsdr"]:
            raise _FieldError("bus.t_id2", f"{p['t_id2']} must be at least max_tsdr {p['max_tsdr']}")
        for i, s in enumerate(self.slaves):
            t = p["tsdr"] if s.tsdr is None else s.tsdr
            if not p["min_tsdr"] <= t <= p["max_tsdr"]:
                where = f"slaves[{i}].tsdr" if s.tsdr is not None else "bus.tsdr"
                raise _FieldError(where, f"{t} outside min_tsdr..max_tsdr = {p['min_tsdr']}..{p['max_tsdr']}")
        return self

    @property
    def parameters(self) -> dict[str, int]:
        """Every bus parameter in bit times: the given ones, else the baud rate's defaults."""
        out = profibus_defaults(self.baud)
        out.update({k: v for k, v in self.bus.model_dump().items() if v is not None})
        return out

    @property
    def defaulted(self) -> tuple[str, ...]:
        """Names of the bus parameters taken from the defaults."""
        return tuple(k for k, v in self.bus.model_dump().items() if v is None)


class Network(_Frozen):
    """Round-trip delays of the fieldbus, in units of T0, with their probabilities.

    Give the measured ``delays`` (and ``probabilities``), or a ``profibus``
    configuration whose timing model yields them, or both (the measured ones
    are designed with, and ``maglevctl bus`` compares the two).
    """

    delays: list[int] | None = Field(
        None, min_length=1, description="Measured delay set D, each in 1..N-1 (units of T0); optional with profibus."
    )
    probabilities: list[Annotated[float, Field(ge=0, le=1)]] | None = Field(
        None, description="Probability of each delay (same order); uniform if omitted."
    )
    policy: Literal["gridded", "buffered"] = Field(
        "gridded",
        description="When slaves apply a new reference: 'gridded' on arrival (any delay of the set; one gain for "
        "every delay), 'buffered' at the largest delay d_max (one lifted pair; a later packet is a dropout and the "
        "previous reference holds for the period).",
    )
    late_probability: float = Field(
        0.0, ge=0, lt=1,
        description="Probability that a packet arrives after the largest delay (a dropout under the buffered "
        "policy), e.g. from a bus log; verify checks the dropout mode at no less than 1 %.",
    )
    profibus: Profibus | None = Field(
        None, description="Profibus-DP configuration: the timing model gives the delays when none are measured."
    )

    @model_validator(mode="after")
    def _check(self) -> Network:
        if self.delays is None:
            if self.profibus is None:
                raise ValueError("give the measured delays, or a profibus configuration to model them")
            if self.probabilities is not None:
                raise ValueError("probabilities: given without delays")
            return self
        if len(set(self.delays)) != len(self.delays):
            raise ValueError("delays: duplicate delay")
        if self.probabilities is not None:
            if len(self.probabilities) != len(self.delays):
                raise ValueError(
                    f"probabilities: {len(self.probabilities)} given for {len(self.delays)} delays"
                )
            total = math.fsum(self.probabilities)
            if abs(total - 1.0) > PROBABILITY_SUM_TOLERANCE:
                raise ValueError(f"probabilities: must sum to 1 (sum is {total:.6g})")
        return self

    @property
    def delay_probabilities(self) -> tuple[float, ...]:
        """Probabilities in the order of ``delays`` (uniform if none were given); empty without measured delays."""
        if self.delays is None:
            return ()
        if self.probabilities is None:
            return tuple(1.0 / len(self.delays) for _ in self.delays)
        return tuple(self.probabilities)


class KalmanNoise(_Frozen):
    """Noise intensities of the remote Kalman filter (docs/method.md §4.3)."""

    V: PositiveFloat = Field(description="Process noise covariance V = V * I on the lifted state (process_noise: "
                             "'paper').")
    W: PositiveFloat = Field(description="Measurement noise covariance W = W * I on the sensor outputs [V^2].")
    process_noise: Literal["physical", "paper"] = Field(
        "physical",
        description="'physical': V from the named sources below (and the sensor noise W at the fast steps) mapped "
        "through the lifted model, with r_{k-1} known (not estimated); 'paper': V * I on every lifted state.",
    )
    amplifier_noise: float = Field(
        0.05, ge=0, description="Standard deviation of each amplifier's voltage noise, white at T0 [V]."
    )
    force_noise: float = Field(
        0.005, ge=0, description="Standard deviation of a vertical force on the platform at each maglev, white at T0 [N]."
    )


class DiscreteTF(_Frozen):
    """A discrete transfer function at T0, coefficients in descending powers of z."""

    num: list[float] = Field(min_length=1)
    den: list[float] = Field(min_length=1)

    @field_validator("den")
    @classmethod
    def _leading(cls, value: list[float]) -> list[float]:
        if value[0] == 0:
            raise ValueError("leading coefficient must be non-zero")
        return value

    @model_validator(mode="after")
    def _proper(self) -> DiscreteTF:
        num = _strip_leading_zeros(self.num)
        if len(num) > len(self.den):
            raise ValueError("improper weight: numerator degree exceeds denominator degree")

        poles = np.roots(self.den) if len(self.den) > 1 else np.array([])
        outside = poles[np.abs(poles) >= 1.0]
        if outside.size:
            raise ValueError(f"unstable weight: pole at z = {complex(outside[0]).real:.6g} on or outside the unit circle")
        return self


def _strip_leading_zeros(coeffs: list[float]) -> list[float]:
    for i, c in enumerate(coeffs):
        if c != 0:
            return coeffs[i:]
    return [0.0]


Weight = float | DiscreteTF

#: A root of a given controller: a real number, or [re, im] (its conjugate listed too).
Root = float | Annotated[list[float], Field(min_length=2, max_length=2)]


class GivenZPK(_Frozen):
    """``gain (z - zeros...) / (z - poles...)``, discrete at T0."""

    gain: float
    zeros: list[Root] = Field(default_factory=list)
    poles: list[Root] = Field(default_factory=list)

    @model_validator(mode="after")
    def _real(self) -> GivenZPK:
        if len(self.zeros) > len(self.poles):
            raise ValueError("improper controller: more zeros than poles")
        for what, rs in (("zeros", self.zeros), ("poles", self.poles)):
            cs = [complex(r[0], r[1]) if isinstance(r, list) else complex(r) for r in rs]
            for c in cs:
                if c.imag and not any(abs(d - c.conjugate()) <= 1e-12 * max(1.0, abs(c)) for d in cs):
                    raise ValueError(f"{what}: the complex root {c.real:g}{c.imag:+g}j needs its conjugate too")
        return self


class GivenTF(_Frozen):
    """``num(z) / den(z)`` in descending powers of z, discrete at T0 (a controller may have a pole at 1)."""

    num: list[float] = Field(min_length=1)
    den: list[float] = Field(min_length=1)

    @model_validator(mode="after")
    def _proper(self) -> GivenTF:
        if self.den[0] == 0:
            raise ValueError("den: leading coefficient must be non-zero")
        if len(_strip_leading_zeros(self.num)) > len(self.den):
            raise ValueError("improper controller: numerator degree exceeds denominator degree")
        return self


class GivenSS(_Frozen):
    """A state-space realisation ``X+ = A X + B e, v = C X + D e``, discrete at T0."""

    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix

    @model_validator(mode="after")
    def _shapes(self) -> GivenSS:
        n = len(self.A)
        if any(len(row) != n for row in self.A):
            raise ValueError("A must be square")
        if len(self.B) != n or any(len(row) != 1 for row in self.B):
            raise ValueError(f"B must be {n} x 1 (a SISO controller)")
        if len(self.C) != 1 or len(self.C[0]) != n:
            raise ValueError(f"C must be 1 x {n}")
        if len(self.D) != 1 or len(self.D[0]) != 1:
            raise ValueError("D must be 1 x 1")
        return self


class GivenController(_Frozen):
    """An existing local controller for one actuator, used as given instead of designed (docs/method.md §3).

    Exactly one of ``zpk``, ``tf`` or ``ss``, discrete at the spec's T0.
    ``error`` is the controller's input: ``r-y`` (our convention, v = K (r - y)),
    or ``y-r`` (v = K (y - r), e.g. a controller printed with the opposite sign).
    """

    actuator: str = Field(min_length=1, description="Name of the actuator this controller drives.")
    zpk: GivenZPK | None = None
    tf: GivenTF | None = Field(None, description="Numerator and denominator in descending powers of z.")
    ss: GivenSS | None = None
    error: Literal["r-y", "y-r"] = Field("r-y", description="The controller's input: r - y (default) or y - r.")
    source: str = Field("", description="Where the controller comes from (free text).")

    @model_validator(mode="after")
    def _one(self) -> GivenController:
        given = [k for k in ("zpk", "tf", "ss") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of zpk, tf or ss (got {', '.join(given) or 'none'})")
        return self


class LocalDesign(_Frozen):
    """Mixed-sensitivity H-infinity weights for every local controller (docs/method.md §3)."""

    W1: Weight = Field(description="Weight on S (a constant, or a discrete TF at T0).")
    W2: Weight = Field(description="Weight on K S.")
    W3: Weight = Field(description="Weight on T.")
    gamma_backoff: float = Field(
        0.01, gt=0, lt=1, description="Relative margin above gamma_opt for the central controller."
    )
    model_mass: PositiveFloat | None = Field(
        None, description="Levitated mass of the single-maglev design model [kg]; default platform mass / n."
    )
    controllers: list[GivenController] | None = Field(
        None, description="Existing controllers, one per actuator, used instead of designing them; the weights "
                          "then state what they were made with (design-local reports their weighted norm).")
    integral_controllers: list[GivenController] | None = Field(
        None, description="Existing integral-action controllers, one per actuator, for the integral scenarios "
                          "(experiment-2, the preliminary experiment's second controller).")


class RemoteDesign(_Frozen):
    """Options of the gridded-LMI remote design (docs/method.md §4.2)."""

    theta_search_min: float = Field(0.0, ge=0, description="Lower bound of the decay-rate search [1/s].")
    theta_search_max: PositiveFloat = Field(
        200.0, description="Upper bound of the decay-rate search [1/s]: no solve above it (the result, the largest "
        "certified rate, is reported by design-remote)."
    )
    tolerance: PositiveFloat = Field(0.1, description="Bisection tolerance on theta [1/s].")
    backoff: float = Field(
        0.9, gt=0, le=1, description="The written gain is designed at backoff times the largest certified rate (fraction)."
    )
    theta_design: PositiveFloat | None = Field(
        None,
        description="Design the written gain at this decay rate [1/s] instead of backoff times the largest "
        "certified rate (must not exceed it). The gain grows fast with the rate.",
    )
    integral: bool = Field(False, description="Append remote integral action on the position error.")
    symmetry: bool = Field(
        True,
        description="Split the LMI into the frequency blocks of a regular polygon of identical maglevs when the "
        "lifted model has that cyclic symmetry (checked numerically; otherwise the full problem is solved).",
    )
    solver: str = Field(
        "auto",
        description="SDP solver of the decay-rate LMI: auto (the default backend) or a registered backend "
        "(maglevctl.domain.solvers.REGISTRY: IPM, CVXOPT, CLARABEL, SCS).",
    )

    objective: Literal["worst-case", "mean-square"] = Field(
        "worst-case",
        description="What the written gain maximises: the decay rate under any delay sequence, or the mean-square "
        "decay rate under the network's i.i.d. delay probabilities.",
    )
    certificate: Literal["common", "delay-dependent"] = Field(
        "common",
        description="Lyapunov certificate of a worst-case gridded design: one common P, or one P per delay with a "
        "common slack (checked on every delay pair).",
    )

    @field_validator("solver")
    @classmethod
    def _registered_solver(cls, value: str) -> str:
        resolve_solver(value, "margin")  # raises ArgumentError (a ValueError) naming the choices
        return value

    @model_validator(mode="before")
    @classmethod
    def _renamed(cls, data: Any) -> Any:
        # theta_min/theta_max named the search interval and the result alike; refuse the old names
        # with the new one rather than "unknown key".
        if isinstance(data, dict):
            for old, new in (("theta_max", "theta_search_max"), ("theta_min", "theta_search_min")):
                if old in data:
                    raise ValueError(f"{old}: renamed to {new} (a bound of the decay-rate search, not its result); "
                                     f"rename the key")
        return data
    deployable: bool = Field(
        True,
        description="Design the written gain as the deployable one (docs/remote-design.md): the largest decay "
        "rate whose gain also meets the attenuation, amplitude and robustness requirements below. False: the "
        "decay-rate LMI alone at backoff * theta_max (or theta_design).",
    )
    attenuation_ratio: PositiveFloat = Field(
        1.0,
        description="Bound gamma on the lifted load-to-gap gain ||T_zw||_inf as a multiple of the local level's "
        "own static gap offset under the spec's load (1: an offset no worse than local-only) [dimensionless].",
    )
    attenuation_ratio_integral: PositiveFloat = Field(
        4.0,
        description="The same bound with remote integral action, which removes the static offset itself: gamma "
        "then bounds the transient peak of the load response (the integrator's peak gain lies above the local "
        "level's static offset, so 1 is infeasible on the rig) [dimensionless].",
    )
    reference_limit: PositiveFloat = Field(
        3.0, description="|r_i| <= this on the invariant ellipsoid of the load [V] (sensor volts; 3 V ~ 4 mm on the rig)."
    )
    voltage_noise_margin: float = Field(
        3.0, ge=0,
        description="Coil-voltage headroom kept for noise [V]: the ellipsoid bounds |v_i| by voltage_limit minus this.",
    )
    ellipsoid_alpha: float = Field(
        0.3, gt=0, lt=1, description="Invariant-ellipsoid parameter alpha in (0, 1) [dimensionless]."
    )
    robust_samples: int = Field(
        128, ge=0, le=4096,
        description="Seeded scenario plants (spec.uncertainty) the gain is checked on after each design round, "
        "besides the one-parameter corners; the worst failing one joins the design set.",
    )
    robust_seed: int = Field(0, ge=0, description="Seed of those scenario samples.")
    robust_decay_min: float = Field(
        5.0, ge=0,
        description="Decay rate every checked scenario plant must keep under delay switching, certified by the "
        "design's own Lyapunov function; a plant below it joins the design set [1/s].",
    )
    robust_rounds: int = Field(8, ge=0, le=10, description="Most constraint-generation rounds after the first (0: nominal only); the search stops as soon as every check plant passes.")
    deployable_tolerance: PositiveFloat = Field(
        2.0, description="Bisection tolerance of the deployable search on theta [1/s]."
    )

    @model_validator(mode="after")
    def _bounds(self) -> RemoteDesign:
        if self.theta_search_min >= self.theta_search_max:
            raise ValueError("theta_search_min: must be below theta_search_max")
        if self.theta_design is not None and not self.theta_search_min <= self.theta_design <= self.theta_search_max:
            raise ValueError("theta_design: must lie between theta_search_min and theta_search_max")
        return self


class Load(_Frozen):
    """A load placed on the platform (the paper's coin)."""

    mass: PositiveFloat = Field(description="Load mass [kg].")
    position: tuple[float, float] = Field((0.0, 0.0), description="Horizontal position from the centre of mass [m].")
    time: float = Field(1.0, ge=0, description="When it is placed [s].")


#: Parameter draws are ``1 + sigma xi`` with ``xi`` clipped to this many
#: standard deviations (maglevctl.plant.uncertainty.FACTOR_CLIP_SIGMAS, which
#: a test keeps equal): a spread must stay below its inverse, 1/3, or a drawn
#: R, L, K1, K2 or mass could reach zero or change sign.
UNCERTAINTY_CLIP_SIGMAS = 3.0

#: The largest relative spread: every clipped factor stays above zero.
MAX_SPREAD = 1.0 / UNCERTAINTY_CLIP_SIGMAS

Spread = Annotated[float, Field(ge=0)]


class Uncertainty(_Frozen):
    """Parameter spreads for the robust checks and the Monte Carlo (one standard deviation; relative, a
    fraction below 1/3: draws are clipped at 3 standard deviations and must not change a parameter's sign;
    ``position`` absolute [m], validated against the actuators' geometry in :class:`PlantSpec`)."""

    R: Spread = 0.0
    L: Spread = 0.0
    K1: Spread = 0.0
    K2: Spread = 0.0
    Q: Spread = 0.0
    mass: Spread = 0.0
    K3: Spread = Field(0.0, description="Relative spread of each sensor gain K3 (the gap sensor's "
                       "calibration); drawn after the mass, only when above 0.")
    position: float = Field(0.0, ge=0, description="Absolute standard deviation [m] of each coordinate of each "
                            "actuator's position (x_i + sigma xi, y_i + sigma xi, independent draws); drawn after "
                            "K3, only when above 0.  3 sigma must stay below a third of the smallest distance "
                            "between two actuators and keep the rigid platform's geometry non-degenerate.")
    T0: Spread = Field(0.0, description="Relative spread of the fast sampling period (the embedded clock's error: the "
                       "controllers run at T0 (1 + sigma xi) in real time with their coefficients fixed, the plant "
                       "is sampled at that period, the delays scale with it); drawn last, only when above 0.")

    @model_validator(mode="after")
    def _keeps_sign(self) -> Uncertainty:
        for name in ("R", "L", "K1", "K2", "Q", "mass", "K3", "T0"):
            value = getattr(self, name)
            if not value < MAX_SPREAD:
                raise _FieldError(name, f"must be < 1/{UNCERTAINTY_CLIP_SIGMAS:g} (got {value:g}): draws reach "
                                        f"{UNCERTAINTY_CLIP_SIGMAS:g} standard deviations, which would make the "
                                        "parameter zero or change its sign")
        return self


class Disturbances(_Frozen):
    load: Load | None = None


class Runtime(_Frozen):
    """How the deployed controllers behave at the limits of the bench (docs/method.md §10).

    None of it changes a design; it sets the runtime step functions (domain/controllers.py, the
    simulator's kernel, the generated C and LabVIEW files).
    """

    anti_windup: Literal["observer", "none"] = Field(
        "observer",
        description="Local and remote anti-windup: 'observer' feeds the saturation excess back into the local "
        "controller's state through the gain of the controller's own steady-state observer and conditions the "
        "remote integrator so that the unclipped reference equals the applied one; 'none' lets them wind up.",
    )
    reference_limit: PositiveFloat | None = Field(
        None,
        description="The slaves clip each applied reference to |r_i| <= this [V]; default remote_design.reference_limit.",
    )
    hold_periods: int = Field(
        5, ge=0, le=100000,
        description="Loss of the remote level: a slave holds its last reference for this many missed periods K.",
    )
    ramp_periods: int = Field(
        10, ge=1, le=100000,
        description="Then ramps it linearly to zero over this many periods M; on reconnection it blends the first "
        "new references in over the same M periods (no step).",
    )
    switch_tolerance: float = Field(
        0.05, gt=0,
        description="Bumpless transfer: the largest jump of the coil voltage command allowed at a controller switch [V].",
    )


class PlantSpec(_Frozen):
    """A complete maglev rig description."""

    name: str = Field(min_length=1, description="Plant name (used in generated code).")
    description: str = ""
    platform: Platform
    actuators: list[Actuator] = Field(min_length=1)
    sampling: Sampling
    network: Network
    kalman: KalmanNoise
    local_design: LocalDesign
    remote_design: RemoteDesign = RemoteDesign()
    disturbances: Disturbances = Disturbances()
    uncertainty: Uncertainty = Uncertainty()
    runtime: Runtime = Runtime()

    @model_validator(mode="after")
    def _consistency(self) -> PlantSpec:
        names = [a.name for a in self.actuators]
        seen: set[str] = set()
        for i, name in enumerate(names):
            if name in seen:
                raise _FieldError(f"actuators[{i}].name", f"duplicate actuator name {name!r}")
            seen.add(name)
        if self.platform.kind == "rigid":
            if len(self.actuators) < 3:
                raise _FieldError("actuators", f"a rigid platform needs at least 3 actuators (got {len(self.actuators)})")
            if self.platform.inertia is None:
                raise _FieldError("platform.inertia", "required for a rigid platform")
            if self.platform.linear_model is None and _collinear(self.actuators):
                raise _FieldError(
                    "actuators", "positions are collinear: z, alpha and beta are not all actuated"
                )
            share = _weight_shares(self.actuators)
            if share is not None and min(share) <= 0:
                i = min(range(len(share)), key=share.__getitem__)
                raise _FieldError(
                    f"actuators[{i}].position",
                    f"the centre of mass lies outside the actuators' support polygon ({self.actuators[i].name} "
                    f"would carry {share[i]:.3g} of the weight; the nonlinear force law needs every share > 0)")
            _check_position_spread(self.actuators, self.uncertainty.position,
                                   self.platform.linear_model is None)
        elif len(self.actuators) != 1:
            raise _FieldError("actuators", f"a single maglev has exactly 1 actuator (got {len(self.actuators)})")
        elif self.uncertainty.position > 0:
            raise _FieldError("uncertainty.position", "a single maglev has no geometry to move (its model does not "
                                                      "depend on the actuator's position): leave it 0")
        for key in ("controllers", "integral_controllers"):
            given = getattr(self.local_design, key)
            if given is None:
                continue
            have = [c.actuator for c in given]
            for i, a in enumerate(have):
                if a not in names:
                    raise _FieldError(f"local_design.{key}[{i}].actuator", f"no actuator named {a!r}")
                if have.index(a) != i:
                    raise _FieldError(f"local_design.{key}[{i}].actuator", f"a second controller for {a!r}")
            missing = [a for a in names if a not in have]
            if missing:
                raise _FieldError(f"local_design.{key}", f"no controller for {', '.join(missing)} (give one per actuator)")
        N = self.sampling.N
        for i, d in enumerate(self.network.delays or ()):
            if not 1 <= d <= N - 1:
                raise _FieldError(f"network.delays[{i}]", f"delay {d} outside 1..N-1 = 1..{N - 1}")
        rd = self.remote_design
        if rd.certificate == "delay-dependent" and (self.network.policy != "gridded" or rd.objective != "worst-case"):
            raise _FieldError("remote_design.certificate",
                              "the delay-dependent certificate is for the gridded worst-case design (network.policy "
                              f"is '{self.network.policy}', remote_design.objective '{rd.objective}')")
        return self

    @property
    def runtime_reference_limit(self) -> float:
        """The slaves' clip on |r_i| [V] (runtime.reference_limit, default remote_design.reference_limit)."""
        lim = self.runtime.reference_limit
        return self.remote_design.reference_limit if lim is None else lim

    @property
    def n_actuators(self) -> int:
        return len(self.actuators)

    @property
    def remote_period(self) -> float:
        """T = N T0 [s]."""
        return self.sampling.N * self.sampling.T0


class _FieldError(ValueError):
    """A cross-field error that knows its field path (turned into SpecError)."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}")


def _weight_shares(actuators: list[Actuator]) -> list[float] | None:
    """Share of the platform's weight each actuator carries at the operating point (sums to 1).

    The least-norm static forces P with J' P = (1, 0, 0), J_i = [1, y_i, -x_i]
    (maglevctl.plant.nonlinear.operating_point); None for collinear positions.
    """
    J = np.array([[1.0, a.position[1], -a.position[0]] for a in actuators])
    if not np.all(np.isfinite(J)) or _collinear(actuators):
        return None
    return [float(x) for x in np.linalg.pinv(J.T)[:, 0]]


def position_move_limit(actuators: list[Actuator], geometric: bool = True) -> tuple[float, str]:
    """The largest move ``delta`` [m] of every coordinate of every actuator's position that provably keeps
    the geometry sound, and which condition sets it (see :func:`_check_position_spread`)."""
    return min(_position_limits(actuators, geometric))


def _position_limits(actuators: list[Actuator], geometric: bool) -> list[tuple[float, str]]:
    """Each condition's largest move [m]: ``distance``, then (rigid, geometric model) ``collinear``, ``share``."""
    pos = np.array([a.position for a in actuators], dtype=float)
    gaps = [float(np.hypot(*(pos[i] - pos[j]))) for i in range(len(pos)) for j in range(i)]
    limits = [(min(gaps) / 3.0 if gaps else math.inf, "distance")]
    if geometric and len(pos) >= 3:
        rms = float(np.sqrt(np.mean(pos * pos)))
        c = 1.0 / rms if rms > 0 else 1.0
        J = np.column_stack([np.ones(len(pos)), c * pos[:, 1], -c * pos[:, 0]])
        s = float(np.linalg.svd(J, compute_uv=False)[-1])
        per = c * math.sqrt(2 * len(pos))  # ||E||_F per metre of move
        limits.append((s / per, "collinear"))
        share = float(np.min(np.linalg.pinv(J.T)[:, 0]))
        # share > sqrt(2) e / (s (s - e))  <=>  e < share s^2 / (sqrt(2) + share s)
        limits.append((max(share, 0.0) * s * s / (math.sqrt(2.0) + max(share, 0.0) * s) / per, "share"))
    return limits


def _check_position_spread(actuators: list[Actuator], sigma: float, geometric: bool) -> None:
    """Refuse a position spread whose 3-sigma moves could make two actuators coincide or the rigid
    platform's geometry degenerate (``uncertainty.position``).

    Every coordinate moves by at most ``delta = 3 sigma``.  The sensor map with its position columns scaled
    by ``c`` (``J D``, rows ``[1, c y_i, -c x_i]``, ``c`` the inverse RMS coordinate: better conditioned, same
    collinearity and the same weight shares ``pinv(J')[:, 0]``) moves by ``E`` with
    ``||E||_2 <= ||E||_F <= c delta sqrt(2 n)``.  Required: ``delta`` below a third of the smallest distance
    between two actuators; ``||E||`` below the smallest singular value ``s`` of ``J D`` (Weyl: the moved
    positions stay non-collinear); and every weight share above Wedin's bound
    ``sqrt(2) ||E|| / (s (s - ||E||))`` on its change (every maglev keeps carrying weight).
    """
    if sigma <= 0:
        return
    delta = UNCERTAINTY_CLIP_SIGMAS * sigma
    broken = [(limit, why) for limit, why in _position_limits(actuators, geometric) if not delta < limit]
    if not broken:
        return
    limit, why = broken[0]
    reason = {"distance": "must be below a third of the smallest distance between two actuators: the drawn "
                          "positions could coincide",
              "collinear": "could make the positions collinear (Weyl's bound on the scaled sensor map's "
                           "smallest singular value)",
              "share": "could move the centre of mass out of the actuators' support polygon (Wedin's bound on "
                       "the change of the weight shares)"}[why]
    raise _FieldError("uncertainty.position",
                      f"3 sigma = {delta:.3g} m per coordinate {reason}; the largest provably sound move is "
                      f"{min(_position_limits(actuators, geometric))[0]:.3g} m "
                      f"(sigma < {min(_position_limits(actuators, geometric))[0] / UNCERTAINTY_CLIP_SIGMAS:.3g} m)")


def _collinear(actuators: list[Actuator]) -> bool:
    J = np.array([[1.0, a.position[1], -a.position[0]] for a in actuators])
    s = np.linalg.svd(J, compute_uv=False)
    return bool(s[-1] <= COLLINEAR_TOLERANCE * s[0])
