"""The stability eigenvalue that the staggered solve computes at its answer (``leave_saddle``) travels with the
answer, and is the value that ``stability`` computes there afresh: the check is made once, not twice."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

from thermoopt.packing import files
from thermoopt.packing import solver as sv
from thermoopt.packing.scene import PackingScene
import thermoopt

DATA = pathlib.Path(__file__).parent / "data"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


def _lattice():
    return thermoopt.Scene.from_dict({
        "packing": {"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304",
                    "radius_spread": 0.002, "seed": 1},
        "load": LOAD})


@pytest.mark.parametrize("make", [lambda: PackingScene.from_packing(files.read(DATA / "random_80_walls.csv"), LOAD),
                                  _lattice], ids=["random", "lattice"])
def test_the_staggered_answer_carries_the_eigenvalue_that_stability_gives(make, monkeypatch):
    scene = make()
    model = sv.build_model(scene)
    x, T = sv.start_state(model)
    a = sv.solve_network(model, x, T, "staggered", 1e-10, 50, [])
    assert a.min_eigenvalue is not None
    lam = sv.stability(model, a)
    assert lam is not None
    assert abs(a.min_eigenvalue - lam) <= 1e-8 * abs(lam) + 1e-14
    # and _attempt takes it instead of solving the eigenproblem again
    calls = []
    monkeypatch.setattr(sv, "stability", lambda *args: calls.append(1) or lam)
    b = sv._attempt(scene, model, x, T, {"tol": 1e-10, "max_iter": 50}, ["staggered"])
    assert calls == [] and b.min_eigenvalue == a.min_eigenvalue
    assert np.array_equal(b.x, a.x)


def test_above_the_size_bound_no_eigenvalue_is_computed_and_no_search_is_made(monkeypatch):
    scene = PackingScene.from_packing(files.read(DATA / "random_80_walls.csv"), LOAD)
    model = sv.build_model(scene)
    x, T = sv.start_state(model)
    a = sv.solve_network(model, x, T, "staggered", 1e-10, 50, [])
    solved = int(np.count_nonzero(a.active)) * len(model.axes)
    Tm = sv.mechanical_temperatures(model, a.T, a.active)
    assert sv.lowest_mode(model, a.x, Tm, a.active)[0] is not None
    monkeypatch.setattr(sv, "STABILITY_MAX_DOF", solved - 1)
    searches = []
    real = sv.nw.search
    monkeypatch.setattr(sv.nw, "search", lambda *args, **kw: searches.append(1) or real(*args, **kw))
    assert sv.lowest_mode(model, a.x, Tm, a.active) == (None, None)
    assert sv.stability(model, a) is None and searches == []
