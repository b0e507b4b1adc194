"""The sparse linear algebra of the packing solver, behind one small interface.

Everything the solver needs from linear algebra is here:

- ``solve(A, b, split=...)`` solves A x = b for the (positive, after the
  solver's sign change) Newton matrices: SuperLU for small systems, and for
  large ones Krylov iterations (CG where A is symmetric, else GMRES)
  preconditioned by smoothed-aggregation algebraic multigrid (pyamg). A
  coupled system is preconditioned block Gauss-Seidel: one AMG V-cycle on
  the mechanical block (near-null space: rigid translations), then one on
  the heat block with the mechanical part of the residual removed.
  Direct LU of a 3-D periodic packing fills in badly (10^4 spheres: minutes),
  AMG-Krylov grows about linearly.
- ``factorize(A)`` returns an object whose ``solve(b)`` reuses one LU.
- ``lowest_eigenvalue(K, shift)`` gives the most negative eigenvalue of a
  symmetric stiffness (shift-invert ARPACK).

A distributed backend (PETSc through petsc4py: a ``KSP`` of type CG/GMRES
with ``PCGAMG`` or a ``PCFIELDSPLIT`` of the two blocks, ``MUMPS`` for the
direct case, and SLEPc for the eigenvalue) would replace these three
functions and nothing else (docs/engine.md).
"""
from __future__ import annotations

import contextlib
import math

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla


try:  # the number of BLAS threads, held at one around vector work (``one_blas_thread``)
    from threadpoolctl import ThreadpoolController
    _THREADS = ThreadpoolController()
except ImportError:  # pragma: no cover - threadpoolctl is a dependency; kept optional for minimal installs
    _THREADS = None

try:  # nested dissection for the LU of large systems; without it SuperLU's minimum degree orders them
    import pymetis
except ImportError:  # pragma: no cover - pymetis is a dependency; kept optional for minimal installs
    pymetis = None

try:  # the multigrid preconditioner of large systems; without it every system goes to SuperLU
    import pyamg
except ImportError:  # pragma: no cover - pyamg is a dependency; kept optional for minimal installs
    pyamg = None

#: Systems up to this many unknowns are factorised directly (LU beats the AMG setup there).
DIRECT_MAX = 600
#: Relative residual of the Krylov solves: an inexact Newton step (the Newton iteration, not the
#: linear solve, decides the final accuracy; each step still gains about 7 digits).
KRYLOV_RTOL = 1e-7
#: Krylov iterations beyond which the reused preconditioner is rebuilt for the next Newton step.
REBUILD_AFTER = 25
#: A diagonal pivot is kept while it is at least this fraction of its column's largest entry (SuperLU's
#: symmetric mode; 0.01 costs no accuracy on the packings' matrices, 0.1 adds 10-20 % fill).
PIVOT_THRESHOLD = 0.01
#: Systems from this many unknowns are ordered by nested dissection (below it minimum degree is as good).
NESTED_DISSECTION_MIN = 2_000
#: Backward error (relative to |A| |x| + |b|) above which a symmetric-mode factor is redone with partial pivoting.
BACKWARD_ERROR = 1e-10
#: GMRES restart cycles (of 60) before the exact solve takes over. Where multigrid suits the matrix GMRES
#: converges in about 20 iterations; where it does not (the coupled Newton systems of a random packing,
#: whose stiffness has many soft modes) more cycles only delay the LU (1,000 spheres: 10 s of failing
#: GMRES with 8 cycles and a second, rebuilt preconditioner, against 1 s of LU).
GMRES_CYCLES = 3
#: Their restart length.
GMRES_RESTART = 60
#: GMRES preconditioned by the LU of an earlier Newton matrix of the same solve: restart length and cycles
#: before a fresh LU takes over. Near the answer consecutive Newton matrices differ little, and GMRES needs
#: 2-20 solves with the old factor where a fresh one costs 25-100 of them (10^4 spheres: 8-18 iterations,
#: 0.7-2.5 s, against 8-12 s per LU).
REUSE_RESTART = 30
REUSE_CYCLES = 2


def one_blas_thread():
    """A context in which BLAS runs on one thread.

    The iterative parts of the solver (the trust region and its Lanczos
    subproblem, Krylov solves, ARPACK) make many dot products and axpys on
    vectors of 10^4 to 10^5 entries, between other work; threaded OpenBLAS
    wakes its workers for each, and on a loaded machine that wake-up costs
    more than the product: a dot of 30,000 entries took 17 ms threaded and
    6 us on one thread (2 cores, load 5), which made the trust region's own
    bookkeeping half the minimisation time of 10,000 spheres. The sparse LU,
    whose dense supernode products do gain from threads, runs outside it.
    """
    if _THREADS is None:  # pragma: no cover
        return contextlib.nullcontext()
    return _THREADS.limit(limits=1, user_api="blas")


class SingularMatrix(ArithmeticError):
    """The factorisation found the matrix singular to working precision."""


class Factor:
    """A sparse LU factorisation (SuperLU) that keeps the symmetric structure of the Newton matrices.

    The packing's matrices are structurally symmetric and nearly so in value
    (the coupling of positions and temperatures is the only asymmetric part),
    so SuperLU runs in its symmetric mode: one fill-reducing ordering applied
    to rows and columns alike, and the diagonal taken as the pivot unless it
    is below ``PIVOT_THRESHOLD`` of its column. SuperLU's default (partial
    pivoting by columns) destroys that ordering: 1,000 spheres (3,964
    unknowns), 2.6 times the fill and 5 times the time (0.43 s against
    0.08 s). The ordering is METIS's nested dissection of the graph of
    A + A^T (pymetis) from ``NESTED_DISSECTION_MIN`` unknowns, else SuperLU's
    minimum degree: a 3-D contact network is a mesh, where nested dissection
    is the ordering of least fill (10,000 random spheres, 40,000 unknowns:
    51 million factor entries against 81 million, 20 s against 72 s). Each
    solve checks its own backward error; a factor whose weak pivots cost
    accuracy is redone with partial pivoting.
    """

    def __init__(self, A: sp.spmatrix):
        self._A = sp.csc_matrix(A)
        self._size = float(np.abs(self._A.data).max()) if self._A.nnz else 0.0
        self._perm = _nested_dissection(self._A)
        self._lu = self._factor(PIVOT_THRESHOLD)
        self._partial = False

    def _factor(self, threshold: float):
        symmetric = threshold < 1.0
        A, spec = self._A, "MMD_AT_PLUS_A"
        if symmetric and self._perm is not None:
            A, spec = self._A[self._perm][:, self._perm].tocsc(), "NATURAL"
        try:
            return spla.splu(A, permc_spec=spec, diag_pivot_thresh=threshold, options={"SymmetricMode": symmetric})
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise SingularMatrix(str(exc)) from None

    def _solve(self, b: np.ndarray) -> np.ndarray:
        if self._partial or self._perm is None:
            return self._lu.solve(b)
        x = np.empty_like(b)
        x[self._perm] = self._lu.solve(b[self._perm])
        return x

    @property
    def shape(self) -> tuple:
        return self._A.shape

    def apply(self, b: np.ndarray) -> np.ndarray:
        """The factor's solve without its accuracy check: as a preconditioner (of another matrix) the Krylov
        iteration judges the result, and the check's product with A would cost as much again."""
        return self._solve(np.asarray(b, dtype=float))

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        x = self._solve(b)
        if not self._partial and not self._accurate(x, b):
            self._lu, self._partial = self._factor(1.0), True
            x = self._solve(b)
        if not np.all(np.isfinite(x)):
            raise SingularMatrix("the sparse solve returned non-finite values")
        return x

    def _accurate(self, x: np.ndarray, b: np.ndarray) -> bool:
        if not np.all(np.isfinite(x)):
            return False
        scale = self._size * float(np.abs(x).max()) + float(np.abs(b).max())
        return float(np.abs(self._A @ x - b).max()) <= BACKWARD_ERROR * scale


def _nested_dissection(A: sp.csc_matrix) -> np.ndarray | None:
    """METIS's fill-reducing permutation of the graph of A + A^T, or None (small, or no pymetis)."""
    if pymetis is None or A.shape[0] < NESTED_DISSECTION_MIN:
        return None
    S = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)  # the pattern (of A^T: same graph)
    S = (S + S.T).tocsr()
    S.setdiag(0)
    S.eliminate_zeros()
    if hasattr(pymetis, "CSRAdjacency"):  # pymetis 2025 and later; the keywords below are deprecated there
        perm, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(S.indptr, S.indices))
    else:  # pragma: no cover - older pymetis
        perm, _ = pymetis.nested_dissection(xadj=S.indptr, adjncy=S.indices)
    return np.asarray(perm, dtype=np.int64)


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
    # a fixed start: ARPACK's own random start continues its generator from the process's earlier calls, so
    # the eigenvector (and the saddle escape that follows it) would depend on what ran before
    v0 = np.random.default_rng(0).standard_normal(n)
    # shift-invert through our own factor: scipy's would factorise K + shift I with partial pivoting (5x slower)
    K = sp.csc_matrix(K)
    inverse = factorize(K + shift * sp.identity(n, format="csc"))
    OPinv = spla.LinearOperator((n, n), matvec=inverse.solve, dtype=float)
    with one_blas_thread():
        w, v = spla.eigsh(K, k=1, sigma=-shift, which="LM", tol=1e-8, maxiter=2000, v0=v0, OPinv=OPinv)
    return float(w[0]), v[:, 0]


def _amg(A: sp.spmatrix, dim: int):
    """A smoothed-aggregation V-cycle of the symmetric part of A; near-null space: translations."""
    S = sp.csr_matrix(0.5 * (A + A.T))
    B = np.kron(np.ones((S.shape[0] // dim, 1)), np.eye(dim)) if dim > 1 else np.ones((S.shape[0], 1))
    return pyamg.smoothed_aggregation_solver(S, B=B, max_coarse=400, coarse_solver="splu").aspreconditioner(cycle="V")


def solve(A: sp.spmatrix, b: np.ndarray, symmetric: bool = False, split: tuple | None = None,
          dim: int = 1, cache: dict | None = None, keys: np.ndarray | None = None) -> np.ndarray:
    """x with A x = b, A positive (semi-)definite up to a small non-symmetric part.

    ``split = (p, t)``: index arrays of the mechanical unknowns (``dim``
    coordinates per sphere, sphere-major) and the temperatures, for the
    block Gauss-Seidel preconditioner of a coupled system; without it the
    whole system has ``dim`` unknowns per sphere. ``cache``: a dict kept by
    the caller across the Newton iterations of one solve, in which the
    multigrid preconditioner is built once and reused (rebuilt when the
    iteration does not converge with it); once a fresh one has failed, the
    later solves sharing the cache go to the LU (``_direct``: the last factor,
    kept in the cache, preconditions GMRES first). ``keys``: a label per
    unknown, the same for the same unknown in the caller's next system, so
    that a factor kept from a system whose unknowns differ (spheres joined
    to or dropped from the load path) can precondition this one; without
    them a kept factor serves only a system of its shape. Raises SingularMatrix.
    """
    n = A.shape[0]
    cache = {} if cache is None else cache
    if n <= DIRECT_MAX or pyamg is None:
        return factorize(A).solve(b)
    if cache.get("direct"):
        return _direct(A, b, cache, keys)
    A = sp.csr_matrix(A)
    scale = float(np.abs(b).max()) or 1.0
    for fresh in (False, True):
        rebuilt = fresh or cache.get("M") is None or cache.get("shape") != A.shape
        if rebuilt:
            cache["M"], cache["shape"] = _preconditioner(A, split, dim), A.shape
        count = [0]
        tick = lambda *_: count.__setitem__(0, count[0] + 1)
        watch = _Rate(GMRES_RESTART * GMRES_CYCLES, window=STALL_WINDOW, first=STALL_WINDOW + 1)
        try:
            with one_blas_thread():
                if symmetric:
                    x, info = spla.cg(A, b / scale, M=cache["M"], rtol=KRYLOV_RTOL, maxiter=500, callback=tick)
                else:
                    x, info = spla.gmres(A, b / scale, M=cache["M"], rtol=KRYLOV_RTOL, restart=GMRES_RESTART,
                                         maxiter=GMRES_CYCLES, callback=watch, callback_type="pr_norm")
                    count[0] = len(watch.res)
        except _Slow:
            info = -1
        if info == 0 and np.all(np.isfinite(x)):
            if count[0] > REBUILD_AFTER:  # the matrix has drifted from the preconditioner's: rebuild next time
                cache["M"] = None
            return x * scale
        if rebuilt:  # a fresh preconditioner has failed already: another would too, and so would the next
            cache["direct"] = True  # Newton step's (the matrices of one solve differ little): go direct from now on
            break
    return _direct(A, b, cache, keys)  # the iteration stalled even with a fresh preconditioner: the exact solve


class _Slow(Exception):
    """GMRES converges too slowly to finish within its budget (``_Rate``)."""


class _Rate:
    """GMRES's callback (preconditioned residuals): raises _Slow once the rate over the last ``window``
    iterations (None: since the first), extrapolated, would not reach KRYLOV_RTOL of the first residual
    within the iterations left of ``budget``; judged from iteration ``first`` on. The decision depends on
    the residuals only: the same matrices give the same decision (a wall-time budget would make the
    answers' rounding depend on load).

    Two uses. GMRES on the factor of an earlier matrix (``_direct``: the rate since the first, from the 4th
    iteration): the factor of a matrix whose contact set has changed since (a re-minimisation between the
    coupled steps opens and closes contacts) is a poor preconditioner: 1,000 spheres, a residual of 0.67,
    0.36 and 0.16 after 1, 5 and 10 iterations, where a factor of a nearby matrix gains four digits per
    iteration. Each iteration costs a solve with the factor (10^4 spheres: about 0.1 s), so finding that out
    after the whole budget would cost as much as the fresh factor; the rate tells after a few. GMRES on
    multigrid (``solve``: the rate of the last 20): where multigrid suits the matrix (the lattices) GMRES
    gains a digit every 5 to 10 iterations to the end; on a random packing's coupled system it gains three
    or four in the first 40 and then stalls near 1e-4 (1,000 spheres: 9.0e-5, 8.3e-5, 8.2e-5 after 50, 60
    and 70), so the whole budget of 180 used to go before the LU took over (0.37 s of a 1.1 s warm-started
    solve). The recent window, not the whole run, sees that stall.
    """

    def __init__(self, budget: int, window: int | None = None, first: int = 4):
        self.budget, self.window, self.first = budget, window, first
        self.res: list[float] = []

    def __call__(self, r: float):
        self.res.append(r)
        k = len(self.res)
        if k < self.first:
            return
        span = k - 1 if self.window is None else self.window
        before, now = self.res[-1 - span], self.res[-1]
        if now <= 0 or now <= KRYLOV_RTOL * self.res[0]:  # exact, or converged: GMRES stops here
            return
        if now >= before:  # stagnating
            raise _Slow
        rate = (now / before) ** (1.0 / span)
        if math.log(KRYLOV_RTOL * self.res[0] / now) / math.log(rate) > self.budget - k:
            raise _Slow


#: The window of the multigrid GMRES's stall test (``_Rate``).
STALL_WINDOW = 20


def _direct(A: sp.spmatrix, b: np.ndarray, cache: dict, keys: np.ndarray | None = None) -> np.ndarray:
    """x with A x = b by LU: GMRES preconditioned by the cached factor of an earlier matrix (``_kept``),
    else (it does not reach KRYLOV_RTOL in REUSE_CYCLES) a fresh factor, which the cache then keeps."""
    M = _kept(A, cache, keys)
    if M is not None:
        scale = float(np.abs(b).max()) or 1.0
        try:
            with one_blas_thread():
                x, info = spla.gmres(sp.csr_matrix(A), b / scale, M=M, rtol=KRYLOV_RTOL, restart=REUSE_RESTART,
                                     maxiter=REUSE_CYCLES, callback=_Rate(REUSE_RESTART * REUSE_CYCLES),
                                     callback_type="pr_norm")
        except _Slow:
            info = -1
        if info == 0 and np.all(np.isfinite(x)):  # info 0: the true residual is below KRYLOV_RTOL |b|
            return x * scale
    cache["lu"] = None  # the old factor goes before the new one is made: at 10^4 spheres each holds ~600 MB
    lu = factorize(A)
    x = lu.solve(b)
    cache["lu"], cache["keys"] = lu, None if keys is None else np.asarray(keys)
    return x


def _kept(A: sp.spmatrix, cache: dict, keys: np.ndarray | None):
    """The cached factor as a preconditioner of A, or None (none kept, or its unknowns are not A's).

    Where the unknowns differ (the load path gained or lost spheres between two coupled steps, which at
    10^4 spheres it does at every step) the residual of the shared unknowns goes through the old factor and
    the rest through A's diagonal: the old system's rows of a dropped sphere get zero, and GMRES corrects the
    few unknowns that the factor does not know."""
    old, known = cache.get("lu"), cache.get("keys")
    if old is None:
        return None
    if keys is None or known is None or (len(keys) == len(known) and np.array_equal(keys, known)):
        return spla.LinearOperator(A.shape, old.apply, dtype=float) if old.shape == A.shape else None
    order = np.argsort(known, kind="stable")
    at = np.minimum(np.searchsorted(known[order], keys), len(known) - 1)
    shared = known[order][at] == keys
    dst, src = np.flatnonzero(shared), order[at[shared]]
    d = np.asarray(A.diagonal(), dtype=float)
    inv = 1.0 / np.where(d != 0, d, 1.0)
    n0 = old.shape[0]

    def apply(r):
        r0 = np.zeros(n0)
        r0[src] = r[dst]
        y = inv * r
        y[dst] = old.apply(r0)[src]
        return y

    return spla.LinearOperator(A.shape, apply, dtype=float)


def _preconditioner(A: sp.csr_matrix, split: tuple | None, dim: int):
    if split is None:
        return _amg(A, dim)
    p, t = split
    Mp, Mt = _amg(A[p][:, p], dim), _amg(A[t][:, t], 1)
    Atp = A[t][:, p]

    def block(r):
        x = np.empty_like(r)
        x[p] = Mp @ r[p]
        x[t] = Mt @ (r[t] - Atp @ x[p])
        return x

    return spla.LinearOperator(A.shape, block)
