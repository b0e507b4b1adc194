"""Random jammed packings: solved (not reported loose), rechecked by a brute-force residual; loose ones stay loose.

``data/random_120.csv``: 120 SS304 spheres (radius spread 10 %) jammed by
spheropack's Lubachevsky-Stillinger, periodic sides (``random_packing(120,
1e-3, spread=0.1, seed=1, method="ls")``), stored so the test needs no
spheropack. Before the energy minimisation re-searched its contacts, it was
reported ContactLost at eps 0.005, dT 200 K.
"""
from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest

import thermoopt
from thermoopt import ContactLost
from thermoopt.packing import files
from thermoopt.packing.scene import PackingScene

from packing_helpers import brute_force_residual

DATA = pathlib.Path(__file__).parent / "data" / "random_120.csv"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


@pytest.fixture(scope="module")
def packing():
    box = [float(v) for v in re.search(r"box = \[(.*?)\]", DATA.read_text()).group(1).split(",")]
    return files.read(DATA, box=box)


@pytest.fixture(scope="module")
def solved(packing):
    s = PackingScene.from_packing(packing, LOAD)
    return s, thermoopt.solve(s)


def test_a_jammed_random_packing_solves_and_passes_a_brute_force_residual(solved):
    s, r = solved
    assert r.converged and r.force > 0
    active = np.ones(s.n, bool)
    active[r.rattlers] = False
    rF, rQ, pairs = brute_force_residual(s, r.x, r.T, active)
    assert rF < 1e-8 and rQ < 1e-8
    listed = {(min(a, b), max(a, b)) for a, b in zip(r.contact_i, r.contact_j) if b >= 0}
    assert listed == pairs
    assert np.all(np.asarray(r.overlap) > 0)
    assert r.T[active].min() >= 300.0 - 1e-9 and r.T[active].max() <= 500.0 + 1e-9


def test_a_random_packing_cooled_below_its_strain_is_contact_lost(packing):
    # every sphere shrinks by alpha * 150 K = 2.6e-3 of its radius, more than the strain 1e-3 closes
    load = {"strain": 0.001, "t_cold": 150.0, "t_hot": 150.0, "t_ref": 300.0, "h_wall": 1e6}
    with pytest.raises(ContactLost, match="load path"):
        thermoopt.solve(PackingScene.from_packing(packing, load))


def test_a_random_packing_with_a_gap_to_the_hot_wall_is_contact_lost(packing):
    from dataclasses import replace

    taller = replace(packing, H0=packing.H0 * 1.02)  # 2 % taller: a strain of 0.5 % leaves a gap
    with pytest.raises(ContactLost, match="load path"):
        thermoopt.solve(PackingScene.from_packing(taller, LOAD))
