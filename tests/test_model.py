"""The physical models of docs/method.md §2 against independent derivations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maglevctl.plant.model import geometric_platform, platform_matrices, sensor_map, single_maglev
from maglevctl.io.specs import validate_spec

#: Eigenvalues of 9x9 models with entries up to ~1e3: relative agreement of
#: two independent eigen-computations.
POLE_RTOL = 1e-8


def _spec_dict(positions, *, R=4.6, L=0.052, K1=-0.56, K2=98.0, K3=680.0, Q=0.5, mass=0.406,
               Jxx=0.00293, Jyy=0.00293):
    return {
        "name": "t",
        "platform": {"kind": "rigid", "mass": mass, "inertia": {"Jxx": Jxx, "Jyy": Jyy}},
        "actuators": [
            {"name": f"m{i}", "position": list(p), "R": R, "L": L, "K1": K1, "K2": K2, "K3": K3, "Q": Q}
            for i, p in enumerate(positions)
        ],
        "sampling": {"T0": 0.005, "N": 4},
        "network": {"delays": [1, 2, 3]},
        "kalman": {"V": 0.0062, "W": 0.01},
        "local_design": {"W1": 1.0, "W2": 0.2, "W3": 0.6},
    }


coordinate = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coordinate, coordinate), min_size=3, max_size=8))
def test_virtual_work_force_map_is_sensor_map_transpose(points):
    """Generalised force from each actuator equals the work it does on a virtual displacement.

    A vertical force f at (x, y) does work f * dz_i on a virtual displacement
    dq, with dz_i = dz + y dalpha - x dbeta (the rigid-body kinematics of a
    point of the platform).  The model's force map (A's current columns times
    the inertia) must give the same generalised force, i.e. be the transpose
    of its sensor map.
    """
    J = sensor_map(np.array(points))
    if np.linalg.matrix_rank(J, tol=1e-6) < 3:
        return  # collinear: the spec rejects it (tested elsewhere)
    if np.linalg.pinv(J.T)[:, 0].min() <= 0:
        return  # centre of mass outside the support polygon: the spec rejects it (test_hardening_input)
    spec = validate_spec(_spec_dict(points))
    m = geometric_platform(spec)
    n = len(points)
    vel = [n + 1, n + 3, n + 5]
    pos = [n, n + 2, n + 4]
    MM = np.diag([0.406, 0.00293, 0.00293])
    force_map = MM @ m.A[np.ix_(vel, range(n))] / -0.56  # generalised force per unit actuator force
    sens_map = m.C[:, pos] / 680.0
    rng = np.random.default_rng(len(points))
    for _ in range(3):
        f = rng.normal(size=n)
        dq = rng.normal(size=3)
        work_points = sum(f[i] * (dq[0] + points[i][1] * dq[1] - points[i][0] * dq[2]) for i in range(n))
        assert force_map @ f @ dq == pytest.approx(work_points, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(force_map, sens_map.T, rtol=1e-12, atol=1e-15)


def test_paper_rig_alpha_coefficients_sum_to_zero(triple_spec):
    J = sensor_map(np.array([a.position for a in triple_spec.actuators]))
    # An equilateral triangle centred on the centre of mass (docs/method.md §2.2).
    assert abs(J[:, 1].sum()) < 1e-15
    assert abs(J[:, 2].sum()) < 1e-15


def test_paper_rig_has_three_unstable_poles(triple_spec):
    poles = np.linalg.eigvals(platform_matrices(triple_spec).A)
    unstable = np.sort(poles[poles.real > 0].real)
    assert len(unstable) == 3
    # docs/method.md §2.2 / reference README: heave, roll, pitch at 26.38, 26.45, 27.13 1/s.
    np.testing.assert_allclose(unstable, [26.38, 26.45, 27.13], atol=0.01)


def test_printed_model_reproduces_reference_eigenvalues(printed_spec):
    """reference/README.md lists the printed model (14)'s eigenvalues (pole at 0)."""
    poles = np.sort_complex(np.linalg.eigvals(platform_matrices(printed_spec).A))
    expected = np.sort_complex(np.array([0, -130.93, -88.92, -68.87, 21.40, 12.06, -20.93, -12.02, -0.004]))
    np.testing.assert_allclose(poles, expected, atol=0.006)


def _single_maglev_char_poly(R, L, K1, K2, Q, m):
    """det(sI - A) of docs/method.md §2.1, expanded by hand.

    (s + R/L)(s^2 - K2/m) + Q K1 s / (L m)
      = s^3 + (R/L) s^2 + (Q K1/(L m) - K2/m) s - R K2/(L m).
    """
    return [1.0, R / L, Q * K1 / (L * m) - K2 / m, -R * K2 / (L * m)]


@pytest.mark.parametrize("n", [3, 4, 6, 9])
def test_symmetric_rig_decouples_into_heave_roll_pitch(n):
    """Identical maglevs on a regular n-gon of radius r: three decoupled single-maglev modes.

    With I_i = y_i * iota (roll), x_i * iota (pitch) or iota (heave), the
    platform equations reduce to the single-maglev ones with effective masses
    M/n (heave), Jxx / sum(y_i^2) (roll), Jyy / sum(x_i^2) (pitch), and for a
    regular polygon sum(y_i^2) = sum(x_i^2) = n r^2 / 2.  The remaining n - 3
    current modes (sum_i w_i J_i = 0) are pure coil poles at -R/L.
    """
    r, R, L, K1, K2, K3, Q, M, Jxx, Jyy = 0.117, 4.6, 0.052, -0.56, 98.0, 680.0, 0.5, 0.406, 0.00293, 0.004
    angles = np.pi / 2 + 2 * np.pi * np.arange(n) / n
    points = [(r * np.cos(a), r * np.sin(a)) for a in angles]
    spec = validate_spec(_spec_dict(points, Jxx=Jxx, Jyy=Jyy))
    poles = np.linalg.eigvals(platform_matrices(spec).A)
    masses = [M / n, Jxx / (n * r**2 / 2), Jyy / (n * r**2 / 2)]
    expected = np.concatenate([np.roots(_single_maglev_char_poly(R, L, K1, K2, Q, m)) for m in masses]
                              + [np.full(n - 3, -R / L)])
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(expected), rtol=POLE_RTOL)


def test_single_maglev_poles_match_characteristic_polynomial():
    sys = single_maglev(4.6, 0.052, -0.56, 98.0, 680.0, 0.5, 0.141)
    expected = np.roots(_single_maglev_char_poly(4.6, 0.052, -0.56, 98.0, 0.5, 0.141))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(sys.A)), np.sort_complex(expected), rtol=POLE_RTOL)


def test_platform_model_has_contract_names(triple_spec):
    from maglevctl.plant.model import platform_model

    sys = platform_model(triple_spec)
    assert sys.state_labels == ["I_maglev1", "I_maglev2", "I_maglev3", "z", "zdot", "alpha", "alphadot",
                                "beta", "betadot"]
    assert sys.input_labels == ["v_maglev1", "v_maglev2", "v_maglev3"]
    assert sys.output_labels == ["y_maglev1", "y_maglev2", "y_maglev3"]


def test_zoh_discretisation_matches_matrix_exponential(triple_spec):
    from scipy.linalg import expm

    from maglevctl.plant.model import discretise, platform_model

    sys = platform_model(triple_spec)
    T0 = triple_spec.sampling.T0
    d = discretise(sys, T0)
    np.testing.assert_allclose(d.A, expm(sys.A * T0), rtol=1e-12, atol=1e-14)
    # Bd = int_0^T0 e^{As} ds B by a fine trapezoidal quadrature.
    s = np.linspace(0, T0, 2001)
    vals = np.array([expm(sys.A * si) @ sys.B for si in s])
    np.testing.assert_allclose(d.B, np.trapezoid(vals, s, axis=0), rtol=1e-6, atol=1e-12)
    assert d.dt == T0
