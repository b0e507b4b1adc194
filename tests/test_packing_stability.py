"""Stability of the packing solver (issue 12, Checks): every lattice and a random packing over strain x dT
(heated and cooled) either solves or gives a correct ContactLost; the continuation's ContactLost says where
the load path opens, checked against the chain's exact threshold; rattler-rich, barely jammed packings and
packings whose side walls touch.

benchmarks/packing_stability.py maps the same classes over a larger grid (docs/benchmarks.md).
"""
import math

import numpy as np
import pytest

import thermoopt
from thermoopt.errors import ContactLost, NoEquilibrium
from thermoopt.packing.random import random_packing
from thermoopt.packing.scene import PackingScene
from thermoopt.packing.solver import solve_packing

SS304 = "SS304"
COLUMN = {"packing": {"lattice": "sc", "cells": [1, 1, 4], "radius": 1e-3, "material": SS304},
          "load": {"strain": 0.001, "t_cold": 300.0, "t_hot": 150.0}}
CHAIN = {"chain": {"n": 4, "radius": 1e-3, "material": SS304}, "load": dict(COLUMN["load"])}


def _chain_threshold(key, lo, hi):
    """The value of load.KEY where the 4-sphere chain stops having an equilibrium (lo solves, hi does not),
    by bisection on the chain solver (written for chains, apart from the packing solver)."""
    base = thermoopt.Scene.from_dict(CHAIN)

    def ok(v):
        try:
            thermoopt.solve(base.replace({f"load.{key}": v}))
            return True
        except NoEquilibrium:
            return False

    assert ok(lo) and not ok(hi)
    for _ in range(45):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def test_cooling_continuation_locates_the_opening_at_the_chains_threshold():
    # method newton: no chain reduction, the network continuation in dT itself
    scene = thermoopt.Scene.from_dict(COLUMN)
    with pytest.raises(ContactLost) as err:
        solve_packing(scene, method="newton")
    opening = err.value.info["opening"]
    assert opening["parameter"] == "t_hot" and opening["load_path_lost"]
    assert opening["value"] == pytest.approx(_chain_threshold("t_hot", 250.0, 150.0), abs=1e-4)
    # the column's five contacts (two walls, three pairs) open together
    assert sorted(opening["contacts"]) == sorted(["0-cold wall", "0-1", "1-2", "2-3", "3-hot wall"])
    assert f"t_hot = {opening['value']:.6g} K" in str(err.value)


def test_strain_continuation_locates_the_strain_at_which_the_column_opens():
    scene = thermoopt.Scene.from_dict(COLUMN)
    with pytest.raises(ContactLost) as err:
        solve_packing(scene, method="newton", continuation="strain")
    opening = err.value.info["opening"]
    assert opening["parameter"] == "strain" and opening["load_path_lost"]
    assert opening["value"] == pytest.approx(_chain_threshold("strain", 0.002, 0.001), rel=1e-6)


def _random_scene(load, n=16, seed=3, sides="periodic"):
    p = random_packing(n, 1e-3, spread=0.2, seed=seed, method="relax", sides=sides)
    return PackingScene.from_packing(p, load)


PACKINGS = {
    "sc": lambda load: thermoopt.Scene.from_dict(
        {"packing": {"lattice": "sc", "cells": [2, 2, 2], "radius": 1e-3, "material": SS304}, "load": load}),
    "bcc": lambda load: thermoopt.Scene.from_dict(
        {"packing": {"lattice": "bcc", "cells": [1, 1, 2], "radius": 1e-3, "material": SS304}, "load": load}),
    "fcc": lambda load: thermoopt.Scene.from_dict(
        {"packing": {"lattice": "fcc", "cells": [1, 1, 2], "radius": 1e-3, "material": SS304}, "load": load}),
    "square": lambda load: thermoopt.Scene.from_dict(
        {"packing": {"lattice": "square", "cells": [2, 3], "radius": 1e-3, "material": SS304}, "load": load}),
    "hex": lambda load: thermoopt.Scene.from_dict(
        {"packing": {"lattice": "hex", "cells": [2, 3], "radius": 1e-3, "material": SS304}, "load": load}),
    "random": _random_scene,
}
#: (strain, t_hot) with t_cold = t_ref = 300 K: cooled hard at a small strain (the load path opens), cooled
#: at a larger one, no gradient, heated
GRID = [(0.0005, 150.0), (0.01, 150.0), (0.002, 300.0), (0.002, 700.0)]


@pytest.mark.parametrize("name", list(PACKINGS))
def test_every_packing_over_strain_and_dT_solves_or_gives_a_correct_contact_lost(name):
    lost = 0
    # the random packing's cooled opening costs 40 s of continuation: its grid starts at the larger strain
    for strain, t_hot in (GRID if name != "random" else GRID[1:]):
        load = {"strain": strain, "t_cold": 300.0, "t_hot": t_hot, "h_wall": 1e6}
        scene = PACKINGS[name](load)
        try:
            r = thermoopt.solve(scene)
        except ContactLost as exc:
            lost += 1
            opening = exc.info.get("opening")
            if opening is None:  # proved by the solver: loose even at the spheres' largest radii
                assert "no closed load path" in str(exc)
                continue
            t_star = opening["value"]
            assert opening["load_path_lost"] and t_hot < t_star < 300.0, (name, strain, t_hot, str(exc))
            # just short of the opening an equilibrium exists, with little force left (10 % back: closer, the
            # force is so far below the scale F_s that the inner solves stall at the verifier's tolerance)
            back = thermoopt.solve(PACKINGS[name]({**load, "t_hot": t_star + 0.1 * (300.0 - t_star)}))
            full = thermoopt.solve(PACKINGS[name]({**load, "t_hot": 300.0}))
            assert back.converged and 0 < back.force < 0.1 * full.force
            continue
        assert r.converged and r.residual <= scene.solve_options["tol"] and r.force > 0, (name, strain, t_hot)
        assert math.isfinite(r.heat) and (r.heat > 0) == (t_hot > 300.0) or t_hot == 300.0
    # the strongly cooled, barely compressed point opens (SS304 shrinks by 2.6e-3 over 150 K)
    assert lost >= 1 or name == "random", name


def test_rattler_rich_and_barely_jammed_random_packings():
    # barely compressed: many spheres carry nothing; they are reported, not solved, and the rest verify
    scene = _random_scene({"strain": 2e-4, "t_cold": 300.0, "t_hot": 400.0, "h_wall": 1e6}, n=24, seed=5)
    r = thermoopt.solve(scene)
    assert r.converged and len(r.rattlers) >= 1
    assert all(math.isnan(r.T[i]) for i in r.rattlers) and np.all(np.isfinite(np.delete(r.T, r.rattlers)))
    assert any("rattlers" in w for w in r.warnings)
    assert all(t is None for t in (r.to_dict()["particles"]["T"][i] for i in r.rattlers))
    # more compression joins more of them to the load path
    denser = thermoopt.solve(scene.replace({"load.strain": 5e-3}))
    assert len(denser.rattlers) <= len(r.rattlers) and denser.coordination >= r.coordination


@pytest.mark.parametrize("lattice, cells", [("fcc", [1, 1, 2]), ("hex", [2, 3]), ("sc", [2, 2, 2])])
def test_packings_whose_side_walls_touch_carry_side_force_when_heated(lattice, cells):
    scene = thermoopt.Scene.from_dict({"packing": {"lattice": lattice, "cells": cells, "radius": 1e-3,
                                                   "material": SS304, "sides": "walls"},
                                       "load": {"strain": 0.002, "t_cold": 300.0, "t_hot": 700.0, "h_wall": 1e6}})
    r = thermoopt.solve(scene)
    assert r.converged and r.residual <= scene.solve_options["tol"]
    side = np.asarray(r.contact_j) == -3
    assert side.any() and np.all(np.asarray(r.contact_force)[side] > 0)
    # side walls are adiabatic: no heat through them
    assert np.all(np.asarray(r.contact_heat)[side] == 0)
    # the lateral stress the side walls hold is compressive
    assert r.stress_tensor[0, 0] > 0


def test_fcc_saddle_is_left_for_the_stable_state_next_to_it():
    # from its affine start Newton ends on a saddle whose in-plane contacts stay just open; the stable state
    # next to it (those contacts closed, the same wall force) is what the solver reports
    scene = thermoopt.Scene.from_dict({"packing": {"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3,
                                                   "material": SS304},
                                       "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 300.0}})
    r = thermoopt.solve(scene)
    assert r.min_eigenvalue >= -1e-8 and not any(w.startswith("unstable") for w in r.warnings)
    assert r.coordination == pytest.approx(8.5)


@pytest.mark.parametrize("lattice, cells", [("sc", [2, 2, 2]), ("bcc", [2, 2, 2]), ("square", [3, 3])])
def test_frictionless_sc_bcc_and_square_lattices_are_saddles_with_no_stable_loaded_state_nearby(lattice, cells):
    scene = thermoopt.Scene.from_dict({"packing": {"lattice": lattice, "cells": cells, "radius": 1e-3,
                                                   "material": SS304},
                                       "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 300.0}})
    r = thermoopt.solve(scene)
    assert r.converged and r.min_eigenvalue < -1e-4
    assert any(w.startswith("unstable equilibrium") for w in r.warnings)
    # minimising the energy at frozen T from the saddle pushed sideways by 1e-5 R: the lattice collapses
    # (layers slide into the hollows of the next), and the wall force all but vanishes
    from thermoopt.packing import network as nw
    from thermoopt.packing.solver import build_model, hot_wall_force, minimise, Answer

    x, T = r.state
    push = np.random.default_rng(0).standard_normal(x.shape) * np.array([1.0, 0.0 if lattice == "square" else 1.0,
                                                                         0.0])
    model = build_model(scene)
    everyone = np.ones(scene.n, bool)
    x1 = x + 1e-8 * push
    x2, _ = minimise(model, x1, T, everyone, 1e-10, 100)
    before = hot_wall_force(model, Answer(x=x, T=T, active=everyone, iterations=0, method=""))
    after = hot_wall_force(model, Answer(x=x2, T=T, active=everyone, iterations=0, method=""))
    assert before == pytest.approx(r.force) and after < 1e-3 * before
