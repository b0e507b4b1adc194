"""The packing network's analytic Jacobian against central differences of its residual, and the reused
``Pattern`` (values only) against a fresh assembly.

Every Newton step, trust-region iteration and stability check of a packing uses this Jacobian; a wrong
entry would show only as slow convergence, so it is checked entry by entry here, with walls, side walls,
unsolved spheres and a temperature field that makes every coupling term non-zero.
"""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

from thermoopt.packing import files
from thermoopt.packing import network as nw
from thermoopt.packing import solver as sv
from thermoopt.packing.scene import PackingScene

DATA = pathlib.Path(__file__).parent / "data"
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


@pytest.fixture(scope="module")
def case():
    m = sv.build_model(PackingScene.from_packing(files.read(DATA / "random_80_walls.csv"), LOAD))
    x, T = sv.start_state(m)
    T = T + 20.0 * np.sin(np.arange(m.n))  # uneven: every pair carries heat and a dF/dT term
    active = np.ones(m.n, bool)
    active[[3, 17, 41]] = False  # unsolved spheres: their rows and columns are dropped
    cs = nw.search(m, x, T, sv.search_margin(m), active)
    pos, tem = nw.dof_layout(m, active)
    size = int(max(pos.max(), tem.max())) + 1
    return m, cs, x, T, pos, tem, size


def _residual(m, cs, x, T, pos, tem, size, z):
    xz, Tz = nw.scatter(m, z, pos, tem, x, T)
    return nw.gather(m, nw.evaluate(m, cs, xz, Tz), pos, tem, size)


def test_the_jacobian_matches_central_differences(case):
    m, cs, x, T, pos, tem, size = case
    ev = nw.evaluate(m, cs, x, T, derivatives=True)
    assert (ev.gamma > 0).sum() > 50 and (ev.w_gamma > 0).any()
    J = nw.jacobian(m, ev, pos, tem, size).toarray()
    col = nw.unknown_scales(m, pos, tem, size)[0]
    h = 1e-5  # scaled units: 1e-5 ell and 1e-5 T_s, far below every overlap (the error falls as h^2: 3e-7 here)
    fd = np.empty_like(J)
    for k in range(size):
        e = np.zeros(size)
        e[k] = h
        fd[:, k] = (_residual(m, cs, x, T, pos, tem, size, e) - _residual(m, cs, x, T, pos, tem, size, -e)) / (2 * h)
    fd /= col[None, :]  # per SI unit of the unknown, as J
    scale = np.abs(J).max(axis=1, keepdims=True)  # per row: forces (N/m) and heat (W/K) differ by decades
    empty = scale[:, 0] == 0  # a free sphere (no contact in the list): its row is zero, and so are the differences
    assert 0 < empty.sum() < 5 and not fd[empty].any()
    assert (np.abs(J - fd)[~empty] <= 1e-5 * scale[~empty]).all()


@pytest.mark.parametrize("temperatures", [True, False])
@pytest.mark.parametrize("geometric", [True, False])
def test_a_reused_pattern_gives_the_fresh_assembly(case, temperatures, geometric):
    m, cs, x, T, pos, tem, size = case
    t = tem if temperatures else -np.ones_like(tem)
    ev = nw.evaluate(m, cs, x, T, derivatives=True)
    pattern = nw.jacobian_pattern(m, ev, pos, t, size, temperatures=temperatures, geometric=geometric)
    x2 = x + 1e-3 * m.ell * np.cos(np.arange(x.size)).reshape(x.shape)  # the same contacts, other values
    ev2 = nw.evaluate(m, cs, x2, T + 1.0, derivatives=True)
    fresh = nw.jacobian(m, ev2, pos, t, size, temperatures=temperatures, geometric=geometric).toarray()
    reused = nw.jacobian(m, ev2, pos, t, size, temperatures=temperatures, geometric=geometric,
                         pattern=pattern).toarray()
    assert np.abs(reused - fresh).max() <= 1e-12 * np.abs(fresh).max()
