"""Plant specs for regular-polygon platforms of any size.

A platform of ``n`` identical maglevs (or maglevs with seeded relative
parameter jitter) at the vertices of a regular ``n``-gon of circumradius
``R``, with the paper's per-maglev parameters by default (docs/method.md §2.3,
maglev 1).  Maglev 1 sits at ``(0, R)`` like the paper's rig and the others
follow counter-clockwise at ``360/n`` degree steps, so ``n = 3`` reproduces
the paper's geometry.

Inertia model
-------------
The platform is a uniform regular-polygon plate of mass ``M_plate`` with
circumradius ``R`` plus ``n`` point masses ``m_act`` at its vertices (the
maglev armatures), with ``M = M_plate + n m_act`` and
``n m_act = armature_fraction * M``.  About the centre of mass:

* plate: the ``n``-gon is ``n`` isosceles triangles with apex at the
  centre; a triangle with vertices ``0, a, b`` has polar moment
  ``(m/6)(|a|^2 + |b|^2 + a.b)`` about its vertex ``0``, so
  ``J_zz,plate = (M_plate R^2 / 6)(2 + cos(2 pi/n))
  = (M_plate R^2 / 6)(1 + 2 cos^2(pi/n))``.  For ``n >= 3`` the in-plane
  second moment is isotropic, hence
  ``Jxx,plate = Jyy,plate = J_zz,plate / 2``;
* point masses: ``sum m_act y_i^2 = m_act n R^2 / 2`` for ``n >= 3``
  (``sum cos^2`` of ``n`` equally spaced angles is ``n/2``);
* ``Jzz = Jxx + Jyy`` (perpendicular-axis theorem for a flat body).

As ``n -> infinity`` the plate term tends to the disc's ``M R^2 / 4``.

Everything here is pure: a spec mapping and its YAML text come out; the
command ``maglevctl new-plant`` validates and writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from maglevctl.domain.errors import SpecError
from maglevctl.domain.spec.model import MAX_RATE_RATIO
from maglevctl.domain.text import shown

#: Smallest and largest number of actuators the generator accepts: three
#: points are the fewest that actuate (z, alpha, beta); 64 bounds the lifted
#: state dimension (7 n + 6 = 454) far beyond what the LMI design can solve.
MIN_ACTUATORS = 3
MAX_ACTUATORS = 64

#: Shapes the generator knows.
SHAPES = ("polygon",)

#: The paper's arm (centre of mass to each maglev) [m].
PAPER_RADIUS_M = 0.117
#: The paper's platform mass for three maglevs [kg] (appendix, "including load").
PAPER_MASS_KG = 0.406
PAPER_N_ACTUATORS = 3

#: Fraction of the total mass carried by the point-mass armatures at the
#: vertices by default.  The paper's Jxx = 0.00293 kg m^2 at R = 0.117 m is
#: above even the all-point-mass value (0.00278 kg m^2), i.e. its mass sits
#: mostly at (or beyond) the arms; 0.8 keeps a plate of a fifth of the mass
#: and gives Jxx = 0.00245 kg m^2 for n = 3.
DEFAULT_ARMATURE_FRACTION = 0.8

#: The paper's maglev 1 (docs/method.md §2.3), SI units.
PAPER_MAGLEV: dict[str, float] = {"R": 4.6, "L": 0.052, "K1": -0.56, "K2": 98.0, "K3": 680.0, "Q": 0.5}
#: Parameters that ``jitter`` perturbs (all of the maglev's physics).
JITTERED = ("R", "L", "K1", "K2", "K3", "Q")
#: Actuator saturation [V].
VOLTAGE_LIMIT_V = 10.0

#: Paper's local sampling period [s], weights and Kalman noise intensities.
PAPER_T0_S = 0.005
PAPER_WEIGHTS = {"W1": 1.0, "W2": 0.2, "W3": 0.6}
PAPER_GAMMA_BACKOFF = 0.01
PAPER_KALMAN = {"V": 0.0062, "W": 0.01}
#: The paper's load: an 8.5 g coin at the centre, placed at t = 1 s.
PAPER_COIN = {"mass": 0.0085, "position": [0.0, 0.0], "time": 1.0}
#: Monte Carlo spreads of the reference spec (one standard deviation, fraction).
PAPER_UNCERTAINTY = {"R": 0.05, "L": 0.05, "K1": 0.05, "K2": 0.05, "Q": 0.1, "mass": 0.02}
#: Remote-design options of the reference spec.  Generated plants get the
#: deployable design, like the rig's (docs/remote-design.md): the default gate
#: of verify requires its attenuation, amplitude and robustness certificates.
PAPER_REMOTE = {"theta_search_min": 0.0, "theta_search_max": 200.0, "tolerance": 0.1, "backoff": 0.9, "integral": False,
                "deployable": True}

#: Vertex coordinates closer to zero than this fraction of R are written as
#: exactly 0.0 (cos 90 deg is 6e-17 in floating point, not 0).
SNAP_TO_ZERO = 1e-12

#: Derived numbers are written with this many significant digits: the
#: shortest decimal that round-trips is then also the obvious one (0.406,
#: not 0.40599999999999997); the change is below 1e-15 relative.
WRITTEN_DIGITS = 15


def _tidy(value: float) -> float:
    return float(f"{value:.{WRITTEN_DIGITS}g}")


def default_mass(n: int) -> float:
    """Total platform mass [kg] for ``n`` maglevs: the paper's load per maglev, 0.406 kg * n / 3."""
    return _tidy(PAPER_MASS_KG * n / PAPER_N_ACTUATORS)


@dataclass(frozen=True)
class PolygonInertia:
    """Moments of a plate-plus-armatures regular-polygon platform [kg m^2]."""

    Jxx: float
    Jyy: float
    Jzz: float


def polygon_inertia(n: int, radius: float, mass: float, armature_fraction: float = DEFAULT_ARMATURE_FRACTION) -> PolygonInertia:
    """Principal moments of the platform model of this module's docstring.

    Parameters
    ----------
    n
        Number of vertices (maglevs), ``n >= 3``.
    radius
        Circumradius of the polygon (centre to each maglev) [m].
    mass
        Total platform mass, plate plus armatures [kg].
    armature_fraction
        Fraction of ``mass`` in the ``n`` point masses at the vertices, in [0, 1].

    Returns
    -------
    PolygonInertia
        ``Jxx = Jyy`` and ``Jzz = Jxx + Jyy`` about the centre of mass [kg m^2].
    """
    m_points = armature_fraction * mass
    m_plate = mass - m_points
    plate_polar = m_plate * radius**2 * (1.0 + 2.0 * math.cos(math.pi / n) ** 2) / 6.0
    points_inplane = m_points * radius**2 / 2.0  # = (m_points / n) * n R^2 / 2
    J = plate_polar / 2.0 + points_inplane
    return PolygonInertia(Jxx=J, Jyy=J, Jzz=2.0 * J)


def polygon_positions(n: int, radius: float) -> list[tuple[float, float]]:
    """Vertex positions (x, y) [m]: maglev 1 at (0, R), then counter-clockwise by 2 pi / n."""
    out = []
    for k in range(n):
        angle = math.pi / 2.0 + 2.0 * math.pi * k / n
        x, y = radius * math.cos(angle), radius * math.sin(angle)
        out.append(tuple(0.0 if abs(c) < SNAP_TO_ZERO * radius else _tidy(c) for c in (x, y)))
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class PolygonOptions:
    """Arguments of :func:`polygon_plant` (validated there).

    Attributes
    ----------
    n : number of maglevs.
    radius : circumradius [m].
    mass : total platform mass [kg]; ``None``: :func:`default_mass`.
    N : rate ratio (remote period N T0).
    delays : delay set in units of T0; ``None``: 1..N-1.
    probabilities : per delay; ``None``: uniform.
    jitter : relative half-width of the uniform parameter jitter (fraction, < 1).
    seed : seed of the jitter's generator.
    name : plant name; ``None``: ``polygon<n>``.
    armature_fraction : share of the mass at the vertices (fraction).
    shape : only ``"polygon"``.
    """

    n: int
    radius: float = PAPER_RADIUS_M
    mass: float | None = None
    N: int = 4
    delays: tuple[int, ...] | None = None
    probabilities: tuple[float, ...] | None = None
    jitter: float = 0.0
    seed: int = 0
    name: str | None = None
    armature_fraction: float = DEFAULT_ARMATURE_FRACTION
    shape: str = "polygon"


def _check_options(o: PolygonOptions) -> None:
    if o.shape not in SHAPES:
        raise SpecError(f"unknown shape {o.shape!r} (known: {', '.join(SHAPES)})", path="--shape")
    if not MIN_ACTUATORS <= o.n <= MAX_ACTUATORS:
        raise SpecError(f"must be in {MIN_ACTUATORS}..{MAX_ACTUATORS} (got {o.n})", path="--actuators")
    if not (math.isfinite(o.radius) and o.radius > 0):
        raise SpecError(f"must be a positive length in metres (got {o.radius:g})", path="--radius")
    if o.mass is not None and not (math.isfinite(o.mass) and o.mass > 0):
        raise SpecError(f"must be a positive mass in kg (got {o.mass:g})", path="--mass")

    if not 2 <= o.N <= MAX_RATE_RATIO:
        raise SpecError(f"must be in 2..{MAX_RATE_RATIO} (got {o.N})", path="--N")
    if not (math.isfinite(o.jitter) and 0.0 <= o.jitter < 1.0):
        raise SpecError(f"must be a fraction in [0, 1) (got {o.jitter:g})", path="--jitter")
    if o.name is not None and (not o.name.strip() or not o.name.isprintable()):
        raise SpecError(f"must be printable text (got '{shown(o.name)}')", path="--name")
    if not 0.0 <= o.armature_fraction <= 1.0:
        raise SpecError(f"must be a fraction in [0, 1] (got {o.armature_fraction:g})", path="--armature-fraction")
    if o.seed < 0:
        raise SpecError(f"must be >= 0 (got {o.seed})", path="--seed")


def polygon_plant(options: PolygonOptions) -> dict[str, object]:
    """The plant-spec mapping of a regular-polygon platform.

    Parameters
    ----------
    options
        See :class:`PolygonOptions`.

    Returns
    -------
    dict
        A mapping for :func:`maglevctl.io.specs.validate_spec` (plain Python
        floats, ints, strings and lists, in a fixed key order).  The local
        design's ``model_mass`` is the per-maglev share ``mass / n`` [kg].

    Raises
    ------
    SpecError
        An argument is out of range (its ``path`` names the option).
    """
    o = options
    _check_options(o)
    mass = default_mass(o.n) if o.mass is None else float(o.mass)
    delays = list(range(1, o.N)) if o.delays is None else [int(d) for d in o.delays]
    rng = np.random.default_rng(o.seed)
    actuators = []
    for k, (x, y) in enumerate(polygon_positions(o.n, o.radius)):
        params = dict(PAPER_MAGLEV)
        if o.jitter > 0.0:
            # One draw per parameter, in a fixed order: the same seed gives
            # the same plant.
            factors = 1.0 + o.jitter * rng.uniform(-1.0, 1.0, size=len(JITTERED))
            params = {key: _tidy(params[key] * f) for key, f in zip(JITTERED, factors)}
        actuators.append({"name": f"maglev{k + 1}", "position": [float(x), float(y)], **params,
                          "voltage_limit": VOLTAGE_LIMIT_V})
    J = polygon_inertia(o.n, o.radius, mass, o.armature_fraction)
    network: dict[str, object] = {"delays": delays}
    if o.probabilities is not None:
        network["probabilities"] = [float(p) for p in o.probabilities]
    return {
        "name": o.name if o.name is not None else f"polygon{o.n}",
        "description": f"Regular {o.n}-gon platform (circumradius {o.radius:g} m) under {o.n} maglevs",
        "platform": {"kind": "rigid", "mass": mass, "inertia": {"Jxx": _tidy(J.Jxx), "Jyy": _tidy(J.Jyy), "Jzz": _tidy(J.Jzz)}},
        "actuators": actuators,
        "sampling": {"T0": PAPER_T0_S, "N": int(o.N)},
        "network": network,
        "kalman": dict(PAPER_KALMAN),
        "local_design": {**PAPER_WEIGHTS, "gamma_backoff": PAPER_GAMMA_BACKOFF, "model_mass": _tidy(mass / o.n)},
        "remote_design": dict(PAPER_REMOTE),
        "disturbances": {"load": {k: (list(v) if isinstance(v, list) else v) for k, v in PAPER_COIN.items()}},
        "uncertainty": dict(PAPER_UNCERTAINTY),
    }


def render_plant_yaml(data: dict[str, object], header: str) -> str:
    """YAML text of a spec mapping, deterministic, under a ``#`` comment header.

    Parameters
    ----------
    data
        A spec mapping (e.g. from :func:`polygon_plant`); key order is kept.
    header
        Free text, one comment line per text line.
    """
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    # Floats are written by repr (shortest round-trip), so the text is
    # byte-identical for the same mapping and re-reads to the same numbers.
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100, allow_unicode=False)
    return comment + body
