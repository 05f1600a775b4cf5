"""``maglevctl new-plant`` and :mod:`maglevctl.plant.generator`.

Expected inertias come from formulas derived here independently of the
generator: the textbook polar moment of a regular polygon in terms of its
side, and a brute-force midpoint-grid integral over the polygon.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from maglevctl.cli import new_plant as cli_new_plant
from maglevctl.cli.main import app
from maglevctl.plant import generator
from maglevctl.plant.generator import PolygonOptions, polygon_inertia, polygon_plant
from maglevctl.domain.errors import SpecError
from maglevctl.io.specs import load_spec, load_spec_file
from tests.conftest import PLANTS

#: Closed forms agree to rounding.
EXACT_RTOL = 1e-12
#: The generator writes 15 significant digits (generator.WRITTEN_DIGITS).
WRITTEN_RTOL = 1e-14
#: A 1200 x 1200 midpoint grid over the polygon's bounding box integrates
#: y^2 to about 1e-3 relative (the boundary cells dominate the error).
GRID_RTOL = 3e-3
GRID_CELLS = 1200


def _write(tmp_path, *args: str, name: str = "plant.yaml"):
    out = tmp_path / name
    result = CliRunner().invoke(app, ["new-plant", *args, "-o", str(out)])
    return result, out


def _polygon_vertices(n: int, R: float) -> np.ndarray:
    k = np.arange(n)
    a = np.pi / 2 + 2 * np.pi * k / n
    return np.column_stack([R * np.cos(a), R * np.sin(a)])


def _plate_inplane_moment_by_side(n: int, R: float, M: float) -> float:
    """Regular n-gon plate of side s: polar moment (M s^2 / 24)(1 + 3 cot^2(pi/n)) (Roark / standard tables); half of it in-plane."""
    s = 2 * R * math.sin(math.pi / n)
    return 0.5 * M * s**2 * (1 + 3 / math.tan(math.pi / n) ** 2) / 24


def _plate_inplane_moment_by_grid(n: int, R: float, M: float) -> float:
    """Brute force: integrate y^2 over the polygon by a midpoint grid (point-in-convex-polygon test)."""
    v = _polygon_vertices(n, R)
    h = 2 * R / GRID_CELLS
    c = -R + h * (np.arange(GRID_CELLS) + 0.5)
    X, Y = np.meshgrid(c, c)
    inside = np.ones_like(X, dtype=bool)
    for i in range(n):
        (x0, y0), (x1, y1) = v[i], v[(i + 1) % n]
        inside &= (x1 - x0) * (Y - y0) - (y1 - y0) * (X - x0) >= 0  # left of each CCW edge
    area = inside.sum() * h * h
    return M / area * float((Y[inside] ** 2).sum() * h * h)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 8, 12])
def test_inertia_matches_plate_plus_point_masses(n):
    R, M, f = 0.117, 0.5, 0.7
    m_plate, m_points = (1 - f) * M, f * M
    point_masses = sum((m_points / n) * y**2 for _, y in _polygon_vertices(n, R))  # sum m y_i^2
    assert point_masses == pytest.approx(m_points * n * R**2 / (2 * n), rel=EXACT_RTOL)
    expected = _plate_inplane_moment_by_side(n, R, m_plate) + point_masses
    J = polygon_inertia(n, R, M, f)
    assert J.Jxx == pytest.approx(expected, rel=EXACT_RTOL)
    assert J.Jyy == J.Jxx
    assert J.Jzz == pytest.approx(J.Jxx + J.Jyy, rel=EXACT_RTOL)  # perpendicular axis theorem
    grid = _plate_inplane_moment_by_grid(n, R, m_plate) + point_masses
    assert J.Jxx == pytest.approx(grid, rel=GRID_RTOL)


def test_plate_tends_to_disc():
    # n -> infinity: a uniform disc, M R^2 / 4 about a diameter; the
    # polygon falls short by 2 sin^2(pi/n) / 3 relative, below (pi/n)^2.
    n = generator.MAX_ACTUATORS
    J = polygon_inertia(n, 1.0, 1.0, armature_fraction=0.0)
    assert J.Jxx < 0.25
    assert J.Jxx == pytest.approx(0.25, rel=(math.pi / n) ** 2)


@pytest.mark.parametrize(("n", "N"), [(3, 2), (3, 8), (4, 4), (5, 3), (6, 4), (7, 6), (8, 4), (9, 5), (10, 7), (12, 8)])
def test_generated_specs_validate(tmp_path, n, N):
    result, out = _write(tmp_path, "--actuators", str(n), "--N", str(N))
    assert result.exit_code == 0, result.output
    spec = load_spec(out)
    assert spec.n_actuators == n and spec.sampling.N == N
    assert spec.network.delays == list(range(1, N))
    assert spec.network.delay_probabilities == pytest.approx([1 / (N - 1)] * (N - 1))
    assert spec.platform.mass == pytest.approx(0.406 * n / 3, rel=WRITTEN_RTOL)
    assert spec.local_design.model_mass == pytest.approx(spec.platform.mass / n, rel=WRITTEN_RTOL)
    positions = np.array([a.position for a in spec.actuators])
    assert np.allclose(positions.sum(axis=0), 0.0, atol=1e-15)  # centre of mass at the origin
    assert np.allclose(np.hypot(*positions.T), 0.117, rtol=WRITTEN_RTOL)
    J = polygon_inertia(n, 0.117, spec.platform.mass)
    assert spec.platform.inertia.Jxx == pytest.approx(J.Jxx, rel=WRITTEN_RTOL)


def test_check_accepts_generated_spec(tmp_path):
    _, out = _write(tmp_path, "--actuators", "5")
    result = CliRunner().invoke(app, ["check", str(out)])
    assert result.exit_code == 0, result.output
    assert "plant polygon5: 5 actuator(s), 11 states" in result.stdout
    # The n - 3 = 2 current combinations in the null space of J' exert no net force or torque:
    # unobservable from the gaps, and they decay at -R/L of the (identical) coils.
    spec = load_spec_file(out).spec
    rl = -spec.actuators[0].R / spec.actuators[0].L
    line = next(x for x in result.stdout.splitlines() if x.startswith("observable:"))
    assert line.startswith("observable:   no, but detectable")
    assert line.count(f"{rl:.4g}") == 2


def test_three_maglevs_reproduce_the_paper_geometry_and_maglev1(tmp_path):
    _, out = _write(tmp_path, "--actuators", "3")
    spec = load_spec(out)
    paper = load_spec(PLANTS / "triple_maglev.yaml")
    for ours, theirs in zip(spec.actuators, paper.actuators):
        assert ours.position == pytest.approx(theirs.position, abs=1e-15)
    a, p = spec.actuators[1], paper.actuators[0]  # every generated maglev is the paper's maglev 1
    assert (a.R, a.L, a.K1, a.K2, a.K3, a.Q) == (p.R, p.L, p.K1, p.K2, p.K3, p.Q)
    assert spec.platform.mass == paper.platform.mass
    assert (spec.kalman.V, spec.kalman.W) == (paper.kalman.V, paper.kalman.W)


def test_output_is_byte_identical_and_has_a_header(tmp_path):
    args = ("--actuators", "6", "--N", "5", "--jitter", "0.05", "--seed", "7")
    r1, a = _write(tmp_path, *args, name="a.yaml")
    r2, b = _write(tmp_path, *args, name="b.yaml")
    assert r1.exit_code == r2.exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    text = a.read_text()
    assert text.startswith("# Generated by maglevctl ")
    assert "maglevctl new-plant --actuators 6 --shape polygon --radius 0.117" in text
    assert "--jitter 0.05 --seed 7" in text


def test_jitter_is_seeded_and_bounded():
    base = polygon_plant(PolygonOptions(n=8))
    j7 = polygon_plant(PolygonOptions(n=8, jitter=0.1, seed=7))
    assert j7 == polygon_plant(PolygonOptions(n=8, jitter=0.1, seed=7))
    assert j7 != polygon_plant(PolygonOptions(n=8, jitter=0.1, seed=8))
    for a0, a in zip(base["actuators"], j7["actuators"]):
        assert a["position"] == a0["position"]  # geometry is not jittered
        for key in generator.JITTERED:
            assert abs(a[key] / a0[key] - 1) <= 0.1 + WRITTEN_RTOL
        assert a["R"] != a0["R"]


def test_explicit_delays_probabilities_mass_name(tmp_path):
    result, out = _write(tmp_path, "--actuators", "4", "--N", "6", "--delays", "2,5",
                         "--probabilities", "0.25,0.75", "--mass", "0.6", "--name", "quad", "--radius", "0.2")
    assert result.exit_code == 0, result.output
    spec = load_spec(out)
    assert spec.name == "quad" and spec.network.delays == [2, 5]
    assert spec.network.delay_probabilities == (0.25, 0.75)
    assert spec.platform.mass == 0.6 and spec.local_design.model_mass == 0.15
    assert spec.actuators[0].position == (0.0, 0.2)


def test_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "plant.yaml"
    out.write_text("mine\n")
    result = CliRunner().invoke(app, ["new-plant", "--actuators", "4", "-o", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == (f"Error: {out}: exists and was not written by maglevctl; refusing to overwrite "
                                     "it (use --force)")
    assert out.read_text() == "mine\n"
    result = CliRunner().invoke(app, ["new-plant", "--actuators", "4", "-o", str(out), "--force"])
    assert result.exit_code == 0
    assert load_spec_file(out).spec.n_actuators == 4


@pytest.mark.parametrize(("args", "message"), [
    (["--actuators", "2"], "Error: --actuators: must be in 3..64 (got 2)"),
    (["--actuators", "65"], "Error: --actuators: must be in 3..64 (got 65)"),
    (["--actuators", "4", "--shape", "star"], "Error: --shape: unknown shape 'star' (known: polygon)"),
    (["--actuators", "4", "--radius", "0"], "Error: --radius: must be a positive length in metres (got 0)"),
    (["--actuators", "4", "--mass", "-1"], "Error: --mass: must be a positive mass in kg (got -1)"),
    (["--actuators", "4", "--jitter", "1"], "Error: --jitter: must be a fraction in [0, 1) (got 1)"),
    (["--actuators", "4", "--N", "1"], "Error: --N: must be in 2..1000 (got 1)"),
    (["--actuators", "4", "--delays", "1,x"], "Error: --delays: expected comma-separated integers (got '1,x')"),
    (["--actuators", "4", "--N", "4", "--delays", "1,4"], "Error: network.delays[1]: delay 4 outside 1..N-1 = 1..3"),
    (["--actuators", "4", "--probabilities", "0.5,0.5"],
     "Error: network.probabilities: 2 given for 3 delays"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, message):
    out = tmp_path / "plant.yaml"
    result = CliRunner().invoke(app, ["new-plant", *args, "-o", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == message
    assert not out.exists()


def test_library_raises_spec_error_naming_the_option():
    with pytest.raises(SpecError) as info:
        polygon_plant(PolygonOptions(n=4, armature_fraction=1.5))
    assert info.value.path == "--armature-fraction"


def test_help_defaults_agree_with_the_generator():
    assert cli_new_plant._DEFAULT_RADIUS_M == generator.PAPER_RADIUS_M
    assert cli_new_plant._DEFAULT_ARMATURE_FRACTION == generator.DEFAULT_ARMATURE_FRACTION
    result = CliRunner().invoke(app, ["new-plant", "--help"])
    assert result.exit_code == 0 and "--actuators" in result.stdout
