"""Load paths and the Thornton-Ning law on packings (INTERFACE.md, "Contact laws, yield and load paths").

The independent reference is the chain: an SC lattice with clearance is
nx * ny independent columns, and the chain's own load-path follower
(``thermoopt.paths``, tested against closed forms elsewhere) gives each
column's force and heat after every path entry.
"""
from __future__ import annotations

import numpy as np
import pytest

import thermoopt
from thermoopt import ContactLost, InvalidScene, Scene
from thermoopt.packing import network as nw

PATH = [{"t_hot": 500.0}, {"t_hot": 480.0}]
LOAD = {"strain": 0.003, "t_cold": 300.0, "t_hot": 300.0}


def sc_scene(contact="thornton-ning", path=PATH, **packing):
    spec = {"lattice": "sc", "cells": [2, 2, 3], "radius": 1e-3, "material": "SS304", "clearance": 0.1,
            "sides": "periodic", **packing}
    return Scene.from_dict({"model": {"contact": contact}, "packing": spec, "load": dict(LOAD, path=path),
                            "solve": {"method": "newton"}})


def chain_scene(contact="thornton-ning", path=PATH):
    return Scene.from_dict({"model": {"contact": contact}, "chain": {"n": 3, "radius": 1e-3, "material": "SS304"},
                            "load": dict(LOAD, path=path)})


@pytest.mark.parametrize("contact", ["thornton-ning", "hertz"])
def test_sc_columns_follow_the_chains_load_path(contact):
    packing = thermoopt.solve(sc_scene(contact))
    chain = thermoopt.solve(chain_scene(contact))
    assert packing.converged and chain.converged
    columns = 4
    assert packing.quantities["force"] / columns == pytest.approx(chain.force, rel=1e-9)
    assert packing.quantities["heat"] / columns == pytest.approx(chain.heat, rel=1e-9)
    assert len(packing.path) == len(chain.path) == 2
    for mine, theirs in zip(packing.path, chain.path):
        assert mine["converged"]
        assert mine["force"] / columns == pytest.approx(theirs["force"], rel=1e-9)
        assert mine["heat"] / columns == pytest.approx(theirs["heat"], rel=1e-9)
    if contact == "thornton-ning":  # the plastic set: heated and cooled back 20 K it carries far less
        assert packing.path[1]["force"] < 0.5 * packing.path[0]["force"]
    else:  # elastic: the path does not change the answer
        direct = thermoopt.solve(sc_scene(contact, path=[]).replace({"load.t_hot": 480.0}))
        assert packing.quantities["force"] == pytest.approx(direct.quantities["force"], rel=1e-9)


def test_cooling_back_opens_the_packing_where_the_chain_opens():
    path = [{"t_hot": 500.0}, {"t_hot": 460.0}]
    with pytest.raises(ContactLost) as lost:
        thermoopt.solve(sc_scene(path=path))
    with pytest.raises(ContactLost) as chain_lost:
        thermoopt.solve(chain_scene(path=path))
    assert "opens between" in str(lost.value)
    lo, hi = sorted(entry[2] for entry in lost.value.info["opening"]["between"])
    chain_at = float(str(chain_lost.value).split("at t_hot = ")[1].split(" ")[0])
    assert lo - 1.0 <= chain_at <= hi + 1.0  # bracketed by the smallest step (40 K / 64), give or take


def test_fcc_heated_under_plasticity_carries_less_than_hertz_and_keeps_the_json_path():
    def fcc(contact):
        return Scene.from_dict({"model": {"contact": contact},
                                "packing": {"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3,
                                            "material": "SS304", "sides": "periodic"},
                                "load": dict(LOAD, path=[{"t_hot": 400.0}])})
    plastic, elastic = thermoopt.solve(fcc("thornton-ning")), thermoopt.solve(fcc("hertz"))
    assert 0 < plastic.quantities["force"] < 0.3 * elastic.quantities["force"]
    out = plastic.to_dict()
    assert [set(e) >= {"force", "heat", "converged"} for e in out["path"]] == [True]
    assert not any("beyond yield" in w for w in plastic.warnings)
    assert any("beyond yield" in w for w in elastic.warnings)  # the elastic law says it has left its range


def test_history_is_kept_by_contact_identity_through_new_searches():
    s = sc_scene(path=[])
    from thermoopt.packing.solver import build_model, start_state

    model = build_model(s)
    x, T = start_state(model)
    ev = nw.evaluate(model, nw.search(model, x, T, 0.0), x, T)
    history = nw.ContactHistory().updated(model, ev)
    wide = nw.search(model, x, T, 5 * model.ell)  # another candidate set, in another order
    pairs, walls = history.at(model, wide)
    again = nw.evaluate(model, wide, x, T)
    assert np.allclose(pairs, np.maximum(again.gamma, 0.0))
    assert np.allclose(walls, np.maximum(again.w_gamma, 0.0))
    assert history.updated(model, ev).at(model, wide)[0] == pytest.approx(pairs)  # idempotent


def test_a_law_that_needs_p_y_names_the_material_that_lacks_it():
    data = {"model": {"contact": "thornton-ning"},
            "packing": {"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "sides": "periodic",
                        "material": {"E": 1e9, "nu": 0.3, "k": 1.0, "alpha": 1e-5}},
            "load": LOAD}
    with pytest.raises(InvalidScene, match="p_y"):
        Scene.from_dict(data)


def test_a_plastic_step_with_history_is_continued_by_the_leg_not_by_a_dt_path_from_dt_0(monkeypatch):
    # a relaxed random packing heated while compressed under Thornton-Ning: once contacts remember overlaps, a
    # dT path from dT = 0 at the step's frozen history starts from a packing that carries 1e-10 N (heating
    # pressed the contacts beyond where dT = 0 leaves them) and failed there after 13 s; the leg halves its
    # own step instead. This packing still fails (TN on disordered packings: docs/packings.md), but fails as
    # the leg's failure, in a few seconds
    from thermoopt.errors import ConvergenceError
    from thermoopt.packing import solver as sv
    from thermoopt.packing.random import random_packing
    from thermoopt.packing.scene import PackingScene

    real = sv.continuation_dT

    def dT_path(scene, opts, order):
        assert scene.history is None or not len(scene.history), "a dT path from dT = 0 at a plastic history"
        return real(scene, opts, order)

    monkeypatch.setattr(sv, "continuation_dT", dT_path)
    p = random_packing(120, 1e-3, spread=0.2, seed=1, method="relax")
    scene = PackingScene.from_packing(p, {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6},
                                      model={"contact": "thornton-ning"})
    with pytest.raises(ConvergenceError) as err:
        thermoopt.solve(scene)
    assert "path_at" in err.value.info
