"""The one implicit-differentiation helper: dz/dp = -J^-1 dr/dp, checked on a small linear system."""
import casadi as ca
import numpy as np
import pytest

from thermoopt import ConvergenceError, implicit


def test_tangent_solves_the_linearised_equations():
    J = ca.DM([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    rhs = np.array([[1.0, 0.0], [2.0, 1.0], [0.5, -1.0]])
    lin = implicit.Linearisation(ca.sparsify(J))
    dz = lin.tangent(rhs)
    np.testing.assert_allclose(np.array(J) @ dz, -rhs, atol=1e-14)
    np.testing.assert_allclose(implicit.tangent(J, rhs[:, 0]), dz[:, 0], atol=1e-14)


def test_singular_jacobian_is_a_convergence_error():
    J = ca.sparsify(ca.DM([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(ConvergenceError, match="singular"):
        implicit.Linearisation(J).solve(np.array([1.0, 0.0]))
