"""The minimiser's Hessian by sphere blocks (``network.BlockPattern``, ``_System.hessian``) and the
mechanics-only evaluation (``evaluate(derivatives="stiffness")``): the same numbers as the entry-wise
assembly, to the bit, and the energy's Hessian by central differences of its gradient."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

import thermoopt
from thermoopt.packing import files
from thermoopt.packing import network as nw
from thermoopt.packing import solver as sv
from thermoopt.packing.random import random_packing
from thermoopt.packing.scene import PackingScene

DATA = pathlib.Path(__file__).parent / "data"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


def _random_3d():
    return sv.build_model(PackingScene.from_packing(files.read(DATA / "random_200.csv"), LOAD))


def _random_2d():
    p = random_packing(40, 1.0e-3, spread=0.2, seed=4, dim=2, method="relax")
    return sv.build_model(PackingScene.from_packing(p, dict(LOAD, strain=0.01)))


def _self_images():
    """One sc column in a periodic cell one diameter wide: every sphere touches its own x and y images."""
    s = thermoopt.Scene.from_dict({"packing": {"lattice": "sc", "cells": [1, 1, 3], "radius": 1e-3,
                                               "material": "SS304", "sides": "periodic"},
                                   "load": LOAD})
    return sv.build_model(s)


def _system(model, fixed_share: float, seed: int = 0):
    x, T = sv.start_state(model)
    x = x + np.random.default_rng(seed).normal(scale=0.3 * model.ell, size=x.shape) * np.isin(
        np.arange(3), model.axes)  # off the lattice's symmetric start, so no term vanishes by symmetry
    movable = np.random.default_rng(seed).random(model.n) >= fixed_share
    cs = nw.search(model, x, T, sv.search_margin(model), movable)
    return sv._System(model, cs, movable, x, T, "mechanics")


@pytest.mark.parametrize("make, fixed", [(_random_3d, 0.0), (_random_3d, 0.1), (_random_2d, 0.2),
                                         (_self_images, 0.0)])
def test_block_hessian_is_the_entrywise_jacobian_negated_to_the_bit(make, fixed):
    model = make()
    sys = _system(model, fixed)
    z = np.zeros(sys.size)
    _, ev = sys.residual(z, derivatives=True)
    full = nw.evaluate(model, sys.cs, *sys.state(z), derivatives=True)  # every derivative, as before
    J = sys.jacobian(full)  # the entry-wise Pattern
    H = sys.hessian(ev)
    assert H.shape == J.shape == (sys.size, sys.size) and H.blocksize == (len(model.axes),) * 2
    assert np.array_equal(H.toarray(), -J.toarray())
    v = np.random.default_rng(1).standard_normal(sys.size)
    assert np.array_equal(H @ v, -(J @ v))
    if make is _self_images:
        assert (sys.cs.i == sys.cs.j).any()  # pairs of a sphere with its own image: both ends in one block
    # without the geometric term: the positive semi-definite normal stiffness of the entry-wise assembly
    bp = nw.BlockPattern(sys.cs, sys.pos, model.axes, sys.size, float(sys.row[0] * sys.col[0]))
    assert np.array_equal(bp.matrix(ev, geometric=False).toarray(), sys.jacobian(full, geometric=False).toarray())


@pytest.mark.parametrize("make", [_random_3d, _random_2d])
def test_block_hessian_is_the_energy_hessian(make):
    """H v against central differences of the scaled force (minus the energy's gradient) along v."""
    model = make()
    sys = _system(model, 0.1, seed=3)
    z = np.zeros(sys.size)
    _, ev = sys.residual(z, derivatives=True)
    H = sys.hessian(ev)
    rng = np.random.default_rng(2)
    for _ in range(3):
        v = rng.standard_normal(sys.size)
        v *= 1e-4 / np.abs(v).max()  # a step well inside every contact's overlap scale (ell units)
        fd = -(sys.residual(z + v)[0] - sys.residual(z - v)[0]) / 2
        assert np.abs(H @ v - fd).max() <= 1e-6 * np.abs(fd).max()


def test_stiffness_only_evaluation_leaves_out_the_temperature_derivatives():
    model = _random_3d()
    sys = _system(model, 0.0)
    x, T = sys.state(np.zeros(sys.size))
    full = nw.evaluate(model, sys.cs, x, T, derivatives=True)
    mech = nw.evaluate(model, sys.cs, x, T, derivatives="stiffness")
    for name in ("F", "gamma", "force", "p_dF_dg", "w_dF_dg", "w_F"):
        assert np.array_equal(getattr(mech, name), getattr(full, name))
    assert mech.energy == full.energy
    with pytest.raises(AttributeError):
        mech.p_dG_dg  # noqa: B018 (the central differences were not taken)
    # a mechanics system asks for no more than that
    _, ev = sys.residual(np.zeros(sys.size), derivatives=True)
    assert not hasattr(ev, "p_dF_dR") and hasattr(ev, "p_dF_dg")


def test_hessian_and_block_layout_refuse_what_they_do_not_describe():
    model = _random_3d()
    x, T = sv.start_state(model)
    active = np.ones(model.n, bool)
    cs = nw.search(model, x, T, sv.search_margin(model), active)
    coupled = sv._System(model, cs, active, x, T, "coupled")
    with pytest.raises(ValueError, match="only a mechanics system"):
        coupled.hessian(None)
    # the coupled layout puts each sphere's temperature between its coordinates and the next sphere's
    with pytest.raises(ValueError, match="not contiguous"):
        nw.BlockPattern(cs, coupled.pos, model.axes, coupled.size, 1.0)
