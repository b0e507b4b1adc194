"""The sparse linear algebra of the packing solver, behind one small interface.

Everything the solver needs from linear algebra is here: ``factorize(A)``
returns an object whose ``solve(b)`` solves A x = b (many right-hand sides
may follow one factorisation), and ``lowest_eigenvalue(K, shift)`` gives the
most negative eigenvalue of a symmetric stiffness. The default backend is
scipy's SuperLU and ARPACK. A distributed backend (PETSc through petsc4py:
a ``KSP`` with a direct ``MUMPS`` factorisation or GMRES + GAMG, and SLEPc for
the eigenvalue) would replace these two functions and nothing else
(docs/engine.md).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla


class SingularMatrix(ArithmeticError):
    """The factorisation found the matrix singular to working precision."""


class Factor:
    """A sparse LU factorisation (SuperLU, fill-reducing ordering of A + A^T)."""

    def __init__(self, A: sp.spmatrix):
        try:
            self._lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A")
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SingularMatrix(str(exc)) from None

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = self._lu.solve(np.asarray(b, dtype=float))
        if not np.all(np.isfinite(x)):
            raise SingularMatrix("the sparse solve returned non-finite values")
        return x


def factorize(A: sp.spmatrix) -> Factor:
    """Factorise the square sparse matrix A for repeated solves."""
    return Factor(A)


def lowest_eigenvalue(K: sp.spmatrix, shift: float) -> tuple[float, np.ndarray]:
    """The most negative eigenvalue of the symmetric K and its eigenvector.

    ``shift`` > 0 must exceed the magnitude of any negative eigenvalue (a
    bound from the geometric terms): shift-invert about -shift then finds
    the eigenvalue nearest -shift, the most negative one, ahead of the
    cluster of zero modes at 0.
    """
    n = K.shape[0]
    if n <= 200:  # small: dense is exact and cheap
        w, v = sla.eigh(K.toarray(), subset_by_index=[0, 0])
        return float(w[0]), v[:, 0]
    w, v = spla.eigsh(sp.csc_matrix(K), k=1, sigma=-shift, which="LM", tol=1e-8, maxiter=2000)
    return float(w[0]), v[:, 0]
