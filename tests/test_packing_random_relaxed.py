"""Random jammed packings solved by ``staggered`` (minimise the energy, then coupled Newton steps each followed by
a re-minimisation), verified, and rechecked by a residual written apart from the engine.

``data/random_200.csv``: 200 SS304 spheres, radii +-10 %, periodic sides, jammed by spheropack's
Lubachevsky-Stillinger (``random_packing(200, 1e-3, spread=0.1, seed=1, method="ls")``): the README's
speed case. ``data/random_80_walls.csv``: 80 spheres between side walls from the soft-sphere compression
(``random_packing(80, 1e-3, spread=0.1, seed=2, sides="walls", method="relax")``). Both are stored so that
the tests need no spheropack and no generation time. The load is the issue's: eps 0.005, dT 200 K.
"""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

import thermoopt
from thermoopt.packing import files
from thermoopt.packing import network as nw
from thermoopt.packing import solver as sv
from thermoopt.packing.scene import PackingScene

from packing_helpers import brute_force_residual

DATA = pathlib.Path(__file__).parent / "data"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


@pytest.fixture(scope="module", params=["random_200.csv", "random_80_walls.csv"])
def solved(request):
    s = PackingScene.from_packing(files.read(DATA / request.param), LOAD)  # box and sides from the file
    return s, thermoopt.solve(s)


def test_a_random_packing_solves_verified_and_stable(solved):
    s, r = solved
    assert r.converged and r.method == "staggered" and r.force > 0
    assert r.residual <= 1e-10  # the verifier's relative per-sphere residual, at the default tol
    assert r.min_eigenvalue is not None and r.min_eigenvalue >= sv.UNSTABLE  # a minimum, not a saddle
    assert 0 < len(r.rattlers) < 0.05 * s.n


def test_a_random_packing_passes_a_brute_force_residual_and_contact_set(solved):
    s, r = solved
    active = np.ones(s.n, bool)
    active[r.rattlers] = False
    rF, rQ, pairs = brute_force_residual(s, r.x, r.T, active)
    assert rF < 1e-8 and rQ < 1e-8
    listed = {(min(a, b), max(a, b)) for a, b in zip(r.contact_i, r.contact_j) if b >= 0}
    assert listed == pairs  # every overlapping pair (rattlers' grazing ones too) listed, none more
    assert np.all(np.asarray(r.overlap) > 0)
    assert r.T[active].min() >= 300.0 - 1e-9 and r.T[active].max() <= 500.0 + 1e-9


def test_the_minimisation_never_lets_a_pair_close_unseen():
    # from the affine start spheres travel many overlap scales; the Verlet list must follow them: at the
    # minimum a fresh search finds no overlapping pair that the last candidate list lacked, and the force is
    # balanced with the fresh contact set
    p = files.read(DATA / "random_80_walls.csv")
    m = sv.build_model(PackingScene.from_packing(p, LOAD))
    x, T = sv.start_state(m)
    everyone = np.ones(m.n, bool)
    xm, its = sv.minimise(m, x, T, everyone, sv.MINIMISED, 100)
    assert its > 0 and float(np.abs(xm - x).max()) > 2 * m.ell  # it did move far
    ev = nw.evaluate(m, nw.search(m, xm, T, 0.0), xm, T)
    assert float(np.abs(ev.force).max()) / m.F_s < 1e-8


def test_an_unsolved_sphere_left_grazing_a_solved_one_is_moved_out_and_the_rest_stay(solved):
    # the minimisation's tolerance can leave a rattler touching a neighbour by ~1e-12 m: enough heat from a
    # hot solved sphere into the rattler (judged at its smallest radius, t_cold here) to fail the completeness test (seen on a
    # 100-sphere packing without expansion); the rattler is moved out, the solved spheres stay
    s, r = solved
    model = sv.build_model(s)
    x, T = (np.array(v, dtype=float) for v in r.state)
    active = np.isfinite(T)
    Tv = sv.mechanical_temperatures(model, T, active)
    rattler = int(r.rattlers[0])
    ev = nw.evaluate(model, nw.search(model, x, Tv, 2e-4), x, Tv)  # neighbours within 0.2 R
    mine = ((ev.cs.i == rattler) & active[ev.cs.j]) | ((ev.cs.j == rattler) & active[ev.cs.i])
    k = int(np.flatnonzero(mine)[np.argmax(ev.gamma[mine])])
    towards = ev.n[k] if ev.cs.i[k] == rattler else -ev.n[k]
    x[rattler] += towards * (1e-12 - ev.gamma[k])  # now overlapping that neighbour by 1e-12 m
    nudged = nw.evaluate(model, nw.search(model, x, Tv, 0.0), x, Tv)
    assert (((nudged.cs.i == rattler) | (nudged.cs.j == rattler)) & (nudged.gamma > 0)).any()
    x2 = sv.clear_unsolved(model, x, Tv, active)
    ev2 = nw.evaluate(model, nw.search(model, x2, Tv, 0.0), x2, Tv)
    assert not (((ev2.cs.i == rattler) | (ev2.cs.j == rattler)) & (ev2.gamma > 0)).any()
    assert list(np.flatnonzero(np.abs(x2 - x).max(axis=1) > 0)) == [rattler]


def test_a_sphere_that_its_own_temperature_makes_grazing_does_not_stall_the_contact_set():
    # 30 spheres cooled by 100 K at strain 0.03: one sphere is held only by contacts that go grazing when it is
    # solved (it cools with the packing); judged at t_cold when unsolved (the first convention), it overlapped
    # again and the search-and-solve passes flipped it in and out until "the contact set did not settle". Now an
    # unsolved sphere is judged at its smallest radius (200 K here) and the answer passes the verifier and the
    # residual written apart from the engine, which judges rattlers the same way
    from thermoopt.packing.random import random_packing

    p = random_packing(30, 1e-3, spread=0.2, seed=1, method="relax")
    s = PackingScene.from_packing(p, {"t_cold": 300.0, "h_wall": 1e6, "strain": 0.03, "t_hot": 200.0})
    r = thermoopt.solve(s, method="staggered", continuation="none")
    assert r.converged and r.residual <= 1e-10
    active = np.ones(s.n, bool)
    active[r.rattlers] = False
    rF, rQ, _ = brute_force_residual(s, r.x, r.T, active)
    assert rF < 1e-8 and rQ < 1e-8
