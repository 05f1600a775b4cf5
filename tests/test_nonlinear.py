"""The nonlinear platform: operating point and linearisation against core.model."""

from __future__ import annotations

import numpy as np
import pytest

from maglevctl.plant.model import GRAVITY, platform_matrices, sensor_map
from maglevctl.plant.nonlinear import derivative, generalised_inertia, linearise, nonlinear_platform, operating_point
from maglevctl.domain.errors import SpecError

#: Central differences with FD_RELATIVE_STEP = 1e-5 of a smooth rational
#: force law: truncation ~ step^2 ~ 1e-10 relative, rounding ~ eps/step ~ 2e-11.
LINEARISATION_REL_TOL = 1e-8


@pytest.mark.parametrize("which", ["triple_spec", "single_spec"])
def test_finite_difference_linearisation_equals_core_linear_model(which, request):
    spec = request.getfixturevalue(which)
    A, B = linearise(nonlinear_platform(spec))
    m = platform_matrices(spec)  # independent derivation from the geometry (docs/method.md §2.2)
    scale_A = np.max(np.abs(m.A))
    np.testing.assert_allclose(A, m.A, rtol=0, atol=LINEARISATION_REL_TOL * scale_A)
    np.testing.assert_allclose(B, m.B, rtol=0, atol=LINEARISATION_REL_TOL * np.max(np.abs(m.B)))


def test_operating_point_balances_the_weight_and_matches_K1_K2(triple_spec):
    plant = nonlinear_platform(triple_spec)
    op = plant.op
    J = sensor_map(np.array([a.position for a in triple_spec.actuators]))
    # Equilibrium: J' P0 = (M g, 0, 0), and P0 = k I0^2 / g0^2.
    np.testing.assert_allclose(J.T @ op.P0[:, 0], [triple_spec.platform.mass * GRAVITY, 0, 0], atol=1e-12)
    np.testing.assert_allclose(op.k * op.I0**2 / op.g0**2, op.P0, rtol=1e-14)
    # Partial derivatives of the downward force -k I^2/g^2 (analytic, equations (1), (2)).
    K1 = np.array([a.K1 for a in triple_spec.actuators])
    K2 = np.array([a.K2 for a in triple_spec.actuators])
    np.testing.assert_allclose((-2 * op.k * op.I0 / op.g0**2)[:, 0], K1, rtol=1e-14)
    np.testing.assert_allclose((2 * op.k * op.I0**2 / op.g0**3)[:, 0], K2, rtol=1e-14)
    # The operating point is an equilibrium of the full model.
    x0 = np.zeros((plant.n_x, 1))
    f = derivative(plant, x0, np.zeros((3, 1)), np.zeros((3, 1)), generalised_inertia(plant, loaded=False))
    assert np.max(np.abs(f)) < 1e-12


def test_force_law_needs_the_rig_signs():
    J = np.ones((1, 1))
    with pytest.raises(SpecError, match="K1 < 0"):
        operating_point(J, np.array([[0.5]]), np.array([[98.0]]), np.array([[4.6]]), np.array([0.14]))
    with pytest.raises(SpecError, match="K2 > 0"):
        operating_point(J, np.array([[-0.5]]), np.array([[-1.0]]), np.array([[4.6]]), np.array([0.14]))
