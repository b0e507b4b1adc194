"""The packing solver's linear algebra (``thermoopt.packing.linalg``): the symmetric-mode LU with either
ordering, its fallback to partial pivoting, the shift-invert eigenvalue and the direct route once multigrid
has failed. Each result is compared with an answer computed another way."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from thermoopt.packing import files, linalg
from thermoopt.packing import network as nw
from thermoopt.packing import solver as sv
from thermoopt.packing.scene import PackingScene

DATA = pathlib.Path(__file__).parent / "data"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


@pytest.fixture(scope="module")
def newton_matrix():
    """The (positive) coupled Newton matrix of 200 random spheres at the affine start: 800 unknowns,
    non-symmetric where positions and temperatures couple."""
    m = sv.build_model(PackingScene.from_packing(files.read(DATA / "random_200.csv"), LOAD))
    x, T = sv.start_state(m)
    active = np.ones(m.n, bool)
    sys = sv._System(m, nw.search(m, x, T, sv.search_margin(m), active), active, x, T, "coupled")
    _, ev = sys.residual(np.zeros(sys.size), derivatives=True)
    J = sys.jacobian(ev)
    A = sp.csc_matrix(-(J - 1e-9 * float(np.abs(J.diagonal()).max()) * sp.identity(J.shape[0])))
    assert abs(A - A.T).max() > 0  # the coupling makes it non-symmetric
    b = np.random.default_rng(1).standard_normal(A.shape[0])
    return A, b, spla.spsolve(A, b)


@pytest.mark.parametrize("ordering", ["minimum degree", "nested dissection"])
def test_the_symmetric_mode_lu_solves_the_newton_system(newton_matrix, monkeypatch, ordering):
    A, b, reference = newton_matrix
    if ordering == "nested dissection":
        pytest.importorskip("pymetis")
        monkeypatch.setattr(linalg, "NESTED_DISSECTION_MIN", 0)
    else:
        monkeypatch.setattr(linalg, "NESTED_DISSECTION_MIN", 10 ** 9)
    f = linalg.factorize(A)
    assert (f._perm is not None) == (ordering == "nested dissection")
    x = f.solve(b)
    assert not f._partial  # the diagonal pivots were accurate enough
    assert np.abs(x - reference).max() <= 1e-9 * np.abs(reference).max()
    x2 = f.solve(2 * b)  # the factor is reused
    assert np.abs(x2 - 2 * reference).max() <= 1e-9 * np.abs(reference).max()


def test_an_inaccurate_factor_is_redone_with_partial_pivoting(newton_matrix, monkeypatch):
    A, b, reference = newton_matrix
    monkeypatch.setattr(linalg, "BACKWARD_ERROR", 0.0)  # no backward error is small enough: force the fallback
    f = linalg.factorize(A)
    x = f.solve(b)
    assert f._partial
    assert np.abs(x - reference).max() <= 1e-9 * np.abs(reference).max()


def test_a_singular_matrix_is_reported():
    A = sp.csc_matrix(np.array([[1.0, 2.0], [2.0, 4.0]]))
    with pytest.raises(linalg.SingularMatrix):
        linalg.factorize(A).solve(np.ones(2))


def test_the_lowest_eigenvalue_by_shift_invert_matches_the_closed_form():
    # the 1-D Dirichlet Laplacian has eigenvalues 2 - 2 cos(k pi / (n + 1)); shifted down by 0.5 its lowest is
    # negative, below a cluster of others: the shift-invert must find exactly that one
    n = 400
    K = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csc") - 0.5 * sp.identity(n)
    lam, v = linalg.lowest_eigenvalue(K, shift=1.0)
    assert lam == pytest.approx(2 - 2 * np.cos(np.pi / (n + 1)) - 0.5, abs=1e-9)
    assert np.abs(K @ v - lam * v).max() <= 1e-7 * np.abs(v).max()


@pytest.fixture
def calls(monkeypatch):
    """The shapes of the matrices that ``linalg.factorize`` factorises in the test, with the 800-unknown
    Newton matrix above ``DIRECT_MAX`` (the Krylov route first)."""
    monkeypatch.setattr(linalg, "DIRECT_MAX", 10)
    shapes = []
    real = linalg.factorize
    monkeypatch.setattr(linalg, "factorize", lambda M: shapes.append(M.shape) or real(M))
    return shapes


def test_once_multigrid_has_failed_the_later_solves_go_direct(newton_matrix, calls):
    A, b, reference = newton_matrix
    cache = {"direct": True}  # as a failed fresh preconditioner leaves it
    x = linalg.solve(A, b, cache=cache)
    assert calls == [A.shape]
    assert np.abs(x - reference).max() <= 1e-9 * np.abs(reference).max()


def test_the_direct_route_reuses_its_last_factor_for_a_nearby_matrix_and_refactors_a_distant_one(newton_matrix,
                                                                                                    calls):
    # consecutive Newton matrices of one solve differ little: GMRES preconditioned by the last LU solves the
    # next one in a few iterations; a matrix far from it (a changed contact set) gets a fresh factor
    A, b, reference = newton_matrix
    cache = {"direct": True}
    linalg.solve(A, b, cache=cache)
    assert len(calls) == 1 and cache["lu"] is not None
    rng = np.random.default_rng(2)
    d = float(np.abs(A.diagonal()).max())
    near = sp.csc_matrix(A + sp.diags(1e-6 * d * rng.random(A.shape[0])))
    x = linalg.solve(near, b, cache=cache)
    assert len(calls) == 1  # no new factor
    assert np.linalg.norm(near @ x - b) <= linalg.KRYLOV_RTOL * np.linalg.norm(b)
    far = sp.csc_matrix(A + sp.diags(0.5 * d * rng.random(A.shape[0])))
    kept = cache["lu"]
    x = linalg.solve(far, b, cache=cache)
    assert len(calls) == 2 and cache["lu"] is not kept  # a fresh factor, kept for the next
    assert np.abs(x - spla.spsolve(far, b)).max() <= 1e-9 * np.abs(x).max()
    linalg.solve(sp.csc_matrix(A[:-1, :-1]), b[:-1], cache=cache)  # another shape: never the old factor
    assert len(calls) == 3


def test_a_kept_factor_preconditions_a_system_whose_unknowns_differ_by_their_keys(newton_matrix, calls):
    # between two coupled steps the load path gains or loses spheres: the unknowns that both systems share
    # (by key) go through the old factor, the others through the diagonal, and GMRES does the rest
    A, b, reference = newton_matrix
    cache = {"direct": True}
    keys = np.arange(A.shape[0]) * 7  # any labels
    linalg.solve(A, b, cache=cache, keys=keys)
    keep = np.r_[0:300, 304:A.shape[0]]  # a sphere's four unknowns dropped
    fewer = sp.csc_matrix(A[keep][:, keep])
    x = linalg.solve(fewer, b[keep], cache=cache, keys=keys[keep])
    assert len(calls) == 1
    assert np.linalg.norm(fewer @ x - b[keep]) <= linalg.KRYLOV_RTOL * np.linalg.norm(b[keep])
    # the sphere rejoins with another one dropped: four unknowns that the factor does not know; whichever
    # route it takes (on this matrix, the affine start's, GMRES stalls for the first iterations and a fresh
    # factor is made), the answer is the system's
    other = np.r_[0:200, 204:A.shape[0]]
    moved = sp.csc_matrix(A[other][:, other])
    x = linalg.solve(moved, b[other], cache=cache, keys=keys[other])
    assert np.linalg.norm(moved @ x - b[other]) <= linalg.KRYLOV_RTOL * np.linalg.norm(b[other])


def test_the_multigrid_gmres_gives_up_on_a_stall_not_on_steady_progress():
    from thermoopt.packing.linalg import STALL_WINDOW, _Rate, _Slow

    def watch(budget):  # as the multigrid GMRES watches itself
        return _Rate(budget, window=STALL_WINDOW, first=STALL_WINDOW + 1)

    steady = watch(180)
    for k in range(120):  # a digit every 8 iterations: reaches KRYLOV_RTOL well inside the budget
        steady(10.0 ** (-k / 8))
    stalled = watch(180)
    seen = 0
    with pytest.raises(_Slow):
        for k in range(180):  # three digits in 30 iterations, then hardly any (a random packing's coupled system)
            stalled(10.0 ** (-k / 10) if k < 30 else 1e-3 * 0.99 ** (k - 30))
            seen += 1
    assert 30 < seen < 60
    late = watch(60)
    with pytest.raises(_Slow):  # steady, but too slow for what is left of the budget
        for k in range(60):
            late(10.0 ** (-k / 40))
