"""Implicit differentiation through an equilibrium, and the one sparse linear solve under it.

At an equilibrium r(z, p) = 0 the implicit function theorem gives
dz/dp = -(dr/dz)^-1 dr/dp. The Jacobian dr/dz of a chain is banded (and of a
packing sparse), so a sparse LU factorisation is O(N); it is computed once and
reused for every parameter direction. Sensitivities, continuation predictors
and the fits' derivatives all go through here.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .errors import ConvergenceError


class Linearisation:
    """The factorised Jacobian J = dr/dz (a sparse CasADi DM) of one state.

    ``solve(rhs)`` gives J^-1 rhs; ``tangent(dr_dp)`` gives dz/dp = -J^-1 dr/dp.
    Raises ConvergenceError where J is singular (e.g. a contact on the verge of opening).
    """

    def __init__(self, J: ca.DM):
        self.J = J
        self._lin = ca.Linsol("implicit", "csparse", J.sparsity())
        try:
            self._lin.sfact(J)
            self._lin.nfact(J)
        except RuntimeError as exc:
            raise ConvergenceError(f"singular equilibrium Jacobian: {str(exc).splitlines()[-1]}",
                                   reason="singular Jacobian") from None

    def solve(self, rhs) -> np.ndarray:
        """J^-1 rhs, with the shape of ``rhs`` (a vector or an n x k matrix)."""
        rhs = np.asarray(rhs, dtype=float)
        out = np.array(self._lin.solve(self.J, ca.DM(rhs.reshape(rhs.shape[0], -1))))
        if not np.all(np.isfinite(out)):
            raise ConvergenceError("singular equilibrium Jacobian: the linear solve gave NaN or inf",
                                   reason="singular Jacobian")
        return out.reshape(rhs.shape)

    def tangent(self, dr_dp) -> np.ndarray:
        """dz/dp = -J^-1 dr/dp for one direction (a vector) or several (columns)."""
        return -self.solve(dr_dp)


def tangent(J: ca.DM, dr_dp) -> np.ndarray:
    """dz/dp at one state, for a single use of its Jacobian."""
    return Linearisation(J).tangent(dr_dp)

