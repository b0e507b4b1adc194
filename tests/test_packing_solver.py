"""The packing solver against chains, an independent layered reduction, symmetry and a brute-force residual."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import fsolve

import thermoopt
from thermoopt import ContactLost, Scene
from thermoopt.materials import LIBRARY
from thermoopt.packing import Packing, lattices
from thermoopt.packing.scene import PackingScene

from packing_helpers import brute_force_residual, e_star, hertz, wall_G

SS = LIBRARY["SS304"]
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}


def scene(packing, load=LOAD, **solve):
    return Scene.from_dict({"packing": packing, "load": load, **({"solve": solve} if solve else {})})


def column_totals(result, nx_ny):
    """(F, Q) per column of an sc lattice: the top sphere's hot-wall force, the bottom sphere's cold-wall heat."""
    i, j = np.asarray(result.contact_i), np.asarray(result.contact_j)
    F = {int(a) % nx_ny: f for a, b, f in zip(i, j, result.contact_force) if b == -2}
    Q = {int(a) % nx_ny: q for a, b, q in zip(i, j, result.contact_heat) if b == -1}
    return [F[c] for c in range(nx_ny)], [Q[c] for c in range(nx_ny)]


# ------------------------------------------------------------------ sc with clearance = chains
@pytest.mark.parametrize("method", ["auto", "newton"])
def test_sc_with_clearance_is_nx_ny_chains(method):
    mats = ["SS304", "Al", "PTFE", {"E": 150e9, "nu": 0.3, "k": 40.0, "alpha": 12e-6}]
    pk = {"lattice": "sc", "cells": [2, 2, 6], "radius": 1e-3, "materials": mats, "clearance": 0.05}
    load = {"strain": 0.01, "t_cold": 300.0, "t_hot": 420.0, "h_cold": 1e6, "h_hot": 3e6}
    r = thermoopt.solve(scene(pk, load, method=method))
    assert r.converged and r.model == ("chains" if method == "auto" else "network")
    F, Q = column_totals(r, 4)
    for c, m in enumerate(mats):
        chain = thermoopt.solve(Scene.from_dict({"chain": {"n": 6, "radius": 1e-3, "material": m}, "load": load}))
        assert F[c] == pytest.approx(chain.force, rel=1e-9)
        assert Q[c] == pytest.approx(chain.heat, rel=1e-9)
    assert r.coordination == 2 and not len(r.rattlers)


def test_sc_columns_do_not_wander_sideways():
    """Each column of an sc lattice with clearance slides freely sideways: the zero modes are pinned."""
    pk = {"lattice": "sc", "cells": [3, 2, 4], "radius": 1e-3, "material": "SS304", "clearance": 0.1}
    s = scene(pk, method="newton")
    r = thermoopt.solve(s)
    assert np.abs(r.x[:, :2] - s.packing.centres[:, :2]).max() < 1e-15
    assert r.residual < 1e-10


# ------------------------------------------------------------------ fcc along [001] = layered 1-D reduction
def layered_fcc(cells, radius, load):
    """FCC compressed along [001], periodic: every layer is uniform, so one z and one T per layer.

    Each sphere touches 4 spheres of the next layer at lateral offset a/2 and
    the wall plane if it is in the first or last layer; in-layer contacts
    carry no net force and no heat (one temperature per layer).
    """
    E, nu, k, al = SS.E, SS.nu, SS.k, SS.alpha
    L = 2 * cells[2]
    a = math.sqrt(2) * 2 * radius
    s = a / 2  # lateral offset to the neighbours of the next layer
    H0 = 2 * radius + (L - 1) * radius * math.sqrt(2)
    H = (1 - load["strain"]) * H0
    t0, t1, tr, h = load["t_cold"], load["t_hot"], load["t_cold"], load["h_wall"]
    Es, Eg = e_star(E, nu, E, nu), E / (2 * (1 - nu**2))

    def pieces(v):
        z, T = v[:L] * radius, t0 + (t1 - t0) * v[L:]
        R = radius * (1 + al * (T - tr))
        up_F, up_Q = [], []
        for l in range(L - 1):
            dz = z[l + 1] - z[l]
            d = math.hypot(s, dz)
            g = R[l] + R[l + 1] - d
            Rs = R[l] * R[l + 1] / (R[l] + R[l + 1])
            up_F.append(4 * hertz(Es, Rs, g) * dz / d)  # vertical force of the 4 contacts
            up_Q.append(4 * 2 * k * math.sqrt(max(g, 0) * Rs) * (T[l + 1] - T[l]))  # downwards
        gc, gh = 2 * (R[0] - z[0]), 2 * (R[-1] - (H - z[-1]))
        Fc, Fh = hertz(Eg, R[0] / 2, gc), hertz(Eg, R[-1] / 2, gh)
        Qc = wall_G(math.sqrt(gc * R[0] / 2), k, h) * (T[0] - t0)
        Qh = wall_G(math.sqrt(gh * R[-1] / 2), k, h) * (t1 - T[-1])
        return np.array([Fc] + up_F + [Fh]), np.array([Qc] + up_Q + [Qh])

    def residual(v):
        F, Q = pieces(v)
        return np.concatenate([(F[:-1] - F[1:]) / F.mean(), (Q[1:] - Q[:-1]) / abs(Q).mean()])

    z_guess = (radius + np.arange(L) * radius * math.sqrt(2)) * (1 - load["strain"]) / radius
    v = fsolve(residual, np.concatenate([z_guess, np.linspace(0.1, 0.9, L)]), xtol=1e-13)
    assert np.abs(residual(v)).max() < 1e-10
    F, Q = pieces(v)
    per_layer = 2 * cells[0] * cells[1]
    return F[-1] * per_layer, Q.mean() * per_layer


@pytest.mark.parametrize("load", [LOAD, {"strain": 0.01, "t_cold": 300.0, "t_hot": 900.0, "h_wall": 1e5}])
def test_fcc_001_equals_the_layered_reduction(load):
    cells = [2, 2, 3]
    r = thermoopt.solve(scene({"lattice": "fcc", "cells": cells, "radius": 1e-3, "material": "SS304"}, load))
    F, Q = layered_fcc(cells, 1e-3, load)
    assert r.force == pytest.approx(F, rel=1e-8)
    assert r.heat == pytest.approx(Q, rel=1e-8)
    assert r.stress_tensor[2, 2] == pytest.approx(r.stress, rel=1e-9)  # Love-Weber = wall stress


# ------------------------------------------------------------------ symmetry
def test_symmetric_packing_gives_a_symmetric_answer():
    """Hex rows of 4 and 3 spheres between side walls, radii and materials mirror-symmetric in x:
    the equilibrium is symmetric under x -> Lx - x."""
    R, rows = 1e-3, 5
    h = math.sqrt(3) * R
    pts, rad, mat = [], [], []
    for l in range(rows):
        xs = R + 2 * R * np.arange(4) if l % 2 == 0 else 2 * R + 2 * R * np.arange(3)
        for x in xs:
            pts.append([x, R, R + l * h])
            edge = abs(x - 4 * R) > 2.5 * R  # the outer spheres: a smaller Al sphere, mirrored
            rad.append(R * (0.999 if edge else 1.0)), mat.append(1 if edge else 0)
    p = Packing(centres=np.array(pts), radii=np.array(rad), material=np.array(mat), materials=(SS, LIBRARY["Al"]),
                Lx=8 * R, Ly=2 * R, H0=2 * R + (rows - 1) * h, sides="walls", dim=2)
    s = PackingScene.from_packing(p, {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0, "h_wall": 1e6})
    r = thermoopt.solve(s)
    x = r.x
    mirror = np.column_stack([p.Lx - x[:, 0], x[:, 1], x[:, 2]])
    for i in range(s.n):
        j = int(np.argmin(np.linalg.norm(x - mirror[i], axis=1)))
        assert np.linalg.norm(x[j] - mirror[i]) < 1e-12
        assert r.T[j] == pytest.approx(r.T[i], abs=1e-9)
    assert len(r.rattlers) == 0 and r.force > 0


# ------------------------------------------------------------------ disordered packings, brute force
@pytest.mark.parametrize("kind, cells, sides, method", [("fcc", [2, 2, 2], "periodic", "staggered"),
                                                        ("fcc", [2, 2, 2], "walls", "auto"),
                                                        ("hex", [4, 4], "periodic", "auto"),
                                                        ("sc", [1, 1, 4], "periodic", "newton")])
def test_perturbed_packing_passes_an_independent_brute_force_residual(kind, cells, sides, method):
    s = scene({"lattice": kind, "cells": cells, "radius": 1e-3, "materials": ["SS304", "Al"], "sides": sides,
               "radius_spread": 0.002, "seed": 3}, method=method)
    r = thermoopt.solve(s)
    active = np.ones(s.n, bool)
    active[r.rattlers] = False
    rF, rQ, pairs = brute_force_residual(s, r.x, r.T, active)
    assert rF < 1e-8 and rQ < 1e-8
    listed = {(min(a, b), max(a, b)) for a, b in zip(r.contact_i, r.contact_j) if b >= 0}
    assert listed == pairs  # every overlapping pair listed, none more
    assert np.all(np.asarray(r.overlap) > 0)


# ------------------------------------------------------------------ rattlers
def test_a_shrunken_sphere_is_a_rattler_with_no_temperature():
    base = lattices.lattice("fcc", [2, 2, 2], 1e-3, [SS])
    radii = np.array(base.radii)
    radii[13] *= 0.9  # well inside its cage
    p = Packing(centres=base.centres, radii=radii, material=base.material, materials=base.materials,
                Lx=base.Lx, Ly=base.Ly, H0=base.H0, sides="periodic")
    s = PackingScene.from_packing(p, LOAD)
    r = thermoopt.solve(s)
    assert list(r.rattlers) == [13]
    d = r.to_dict()
    assert d["rattlers"] == [13] and d["particles"]["T"][13] is None
    assert 13 not in set(r.contact_i) | set(r.contact_j)
    assert any("rattler" in w for w in r.warnings)


# ------------------------------------------------------------------ strain x dT: solve or ContactLost
@pytest.mark.parametrize("kind, cells", [("fcc", [2, 2, 2]), ("sc", [2, 2, 3]), ("hex", [3, 3]),
                                         ("square", [3, 4])])
@pytest.mark.parametrize("strain", [0.001, 0.01])
@pytest.mark.parametrize("t_hot", [150.0, 300.0, 700.0])
def test_heated_and_cooled_lattices_solve_or_lose_contact(kind, cells, strain, t_hot):
    load = {"strain": strain, "t_cold": 300.0, "t_hot": t_hot, "t_ref": 300.0, "h_wall": 1e6}
    s = scene({"lattice": kind, "cells": cells, "radius": 1e-3, "material": "PTFE", "clearance": 0.0}, load)
    try:
        r = thermoopt.solve(s)
    except ContactLost as exc:
        assert "load path" in str(exc) or "open" in str(exc)
        return
    assert r.converged and r.residual <= 1e-10 and r.force > 0
    assert np.all(np.asarray(r.overlap) > 0)


def test_a_loose_packing_is_contact_lost_not_the_false_root():
    load = {"strain": 0.001, "t_cold": 150.0, "t_hot": 150.0, "t_ref": 300.0, "h_wall": 1e6}
    s = scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "PTFE"}, load)
    with pytest.raises(ContactLost, match="load path"):
        thermoopt.solve(s)
    r = thermoopt.solve(s, on_failure="return")
    assert not r.converged and "load path" in r.message


# ------------------------------------------------------------------ warm starts and continuation
def test_warm_start_reaches_the_same_state_in_fewer_iterations():
    s = scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304"})
    first = thermoopt.solve(s)
    again = thermoopt.solve(s.replace({"load.t_hot": 510.0}), guess=first)
    fresh = thermoopt.solve(s.replace({"load.t_hot": 510.0}))
    assert again.force == pytest.approx(fresh.force, rel=1e-9)
    assert again.iterations <= fresh.iterations


def test_continuation_in_dT_matches_the_direct_solve():
    from thermoopt.packing import solver

    s = scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304"},
              {"strain": 0.005, "t_cold": 300.0, "t_hot": 800.0, "h_wall": 1e6})
    direct = thermoopt.solve(s)
    a = solver.continuation_dT(s, dict(s.solve_options), ["newton"])
    from thermoopt.packing.verify import verify_packing

    v = verify_packing(solver.build_model(s), a.x, a.T, a.active, 1e-10)
    assert v.ok
    assert v.contacts.w_F[v.contacts.cs.wall_kind == 1].sum() == pytest.approx(direct.force, rel=1e-9)


def test_stable_lattices_pass_the_stiffness_check():
    r = thermoopt.solve(scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304"}))
    assert r.min_eigenvalue is not None and r.min_eigenvalue > -1e-8
    assert not any("unstable" in w for w in r.warnings)


def test_continuation_in_strain_matches_the_direct_solve():
    from thermoopt.packing import solver
    from thermoopt.packing.verify import verify_packing

    s = scene({"lattice": "hex", "cells": [3, 3], "radius": 1e-3, "material": "Al", "sides": "walls"},
              {"strain": 0.004, "t_cold": 300.0, "t_hot": 450.0, "h_wall": 1e6})
    direct = thermoopt.solve(s)
    a = solver.continuation_strain(s, dict(s.solve_options), ["newton"])
    assert a.method == "newton:continuation-strain"
    v = verify_packing(solver.build_model(s), a.x, a.T, a.active, 1e-10)
    assert v.ok
    assert v.contacts.w_F[v.contacts.cs.wall_kind == 1].sum() == pytest.approx(direct.force, rel=1e-8)


# ------------------------------------------------------------------ the one verifier judges packings too
def test_packings_are_judged_by_the_core_verifier_with_the_core_statuses():
    from thermoopt import Status, Verdict
    from thermoopt.packing import solver
    from thermoopt.packing.verify import verify_packing

    s = scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "SS304"})
    r = thermoopt.solve(s)
    chain = thermoopt.solve(Scene.from_dict({"chain": {"n": 4, "radius": 1e-3, "material": "SS304"}, "load": LOAD}))
    assert r.status == chain.status == "CONVERGED" and r.to_dict()["status"] == "CONVERGED"
    model = solver.build_model(s)
    x, T = r.state
    active = np.isfinite(T)
    v = verify_packing(model, x, T, active, 1e-10)
    assert isinstance(v, Verdict) and v.status == Status.CONVERGED and v.ok and v.reason == ""
    # a solved sphere left out while it still presses on its neighbours: the contact set is incomplete
    out = active.copy()
    out[0] = False
    v = verify_packing(model, x, T, out, 1e-10)
    assert v.status == Status.INCOMPLETE and not v.ok and "was not solved" in v.reason
    # every sphere moved off the hot wall: no load path (the core's CONTACT_OPEN)
    low = x.copy()
    low[:, 2] -= 0.5e-3
    v = verify_packing(model, low, T, active, 1e-10)
    assert v.status == Status.CONTACT_OPEN and "load path" in v.reason
    # one sphere pushed 1e-3 of a radius sideways: a residual failure naming that sphere (0-based, as the JSON)
    bad = x.copy()
    bad[5, 0] += 1e-6
    v = verify_packing(model, bad, T, active, 1e-10)
    assert v.status == Status.RESIDUAL and f"(sphere {v.worst})" in v.reason and v.residual > 1e-6


def test_a_failed_packing_result_carries_the_verifier_status():
    load = {"strain": 0.001, "t_cold": 150.0, "t_hot": 150.0, "t_ref": 300.0, "h_wall": 1e6}
    s = scene({"lattice": "fcc", "cells": [2, 2, 2], "radius": 1e-3, "material": "PTFE"}, load)
    r = thermoopt.solve(s, on_failure="return")
    assert not r.converged and r.status == "NO_EQUILIBRIUM"  # proven loose: no state to judge
    assert r.to_dict()["status"] == r.status


def test_a_packing_lists_its_contacts_with_the_core_wall_codes():
    from thermoopt.model import COLD_WALL, HOT_WALL, SIDE_WALL

    r = thermoopt.solve(scene({"lattice": "hex", "cells": [3, 3], "radius": 1e-3, "material": "Al",
                               "sides": "walls"}, {**LOAD, "strain": 0.004}))
    j = np.asarray(r.contact_j)
    assert {COLD_WALL, HOT_WALL, SIDE_WALL} == set(j[j < 0].tolist())
    assert np.all(np.asarray(r.contact_i) >= 0) and len(j) == len(r.contact_force)
