"""The reduced march under a law with history: the search in log F (``reduced._in_force``) against Broyden on
(F, Q) and against the independent plain-Python march of test_paths; long plastic chains verify as marched."""
import numpy as np
import pytest

import thermoopt
from thermoopt import chain, methods, reduced, verify
from thermoopt.materials import LIBRARY
from thermoopt.model import scene_parameters

from test_paths import PATH, independent_path


def scene(path=(), materials=("SS304",), n=6, method="reduced", **load):
    L = dict({"strain": 0.02, "t_cold": 300.0, "t_hot": 300.0}, **load)
    L["path"] = [dict(e) for e in path]
    return thermoopt.Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "materials": list(materials)}, "load": L,
                                      "model": {"contact": "thornton-ning"}, "solve": {"method": method}})

pytestmark = pytest.mark.filterwarnings("ignore:.*(good progress|xtol).*:RuntimeWarning")


def _states(s, monkeypatch):
    """Every frozen-history reduced.solve call of a path solve: (P, tol, max_iter, T0, answer)."""
    seen, solve = [], reduced.solve

    def spy(P, tol, max_iter=100, T0=None, FQ0=None):
        out = solve(P, tol, max_iter, T0, FQ0)
        if FQ0 is None and not reduced.is_decoupled(P):
            seen.append((P, tol, max_iter, None if T0 is None else np.array(T0), out))
        return out

    monkeypatch.setattr(reduced, "solve", spy)
    r = thermoopt.solve(s)
    monkeypatch.setattr(reduced, "solve", solve)
    return r, seen


def test_search_in_force_agrees_with_broyden_on_both_unknowns(monkeypatch):
    # a heat-cool cycle of a set SS304 chain: heating loads the contacts plastically, cooling unloads them
    s = scene(path=[{"t_hot": 400.0}, {"t_hot": 385.0}], n=8, strain=0.01)
    r, seen = _states(s, monkeypatch)
    assert r.converged and len(seen) >= 3
    monkeypatch.setattr(reduced, "_in_force", lambda *a: None)  # Broyden on (log F, Q), as before the search
    unloading = 0
    for P, tol, max_iter, T0, (F, Q, T, _) in seen:
        F0, Q0, T_0, _ = reduced.solve(P, tol, max_iter, T0=T0)
        assert F == pytest.approx(F0, rel=1e-9) and Q == pytest.approx(Q0, rel=1e-9)
        np.testing.assert_allclose(T, T_0, rtol=1e-12)
        c = reduced.Constants(P)
        unloading += bool(np.any(c.law.overlap(F, c.constants(c.radii(T))) < P["gamma_max"]))
    assert unloading  # the kinked case (below the history) is among them


def test_reduced_path_against_the_independent_march():
    s = scene(path=PATH, materials=("SS304", "Al"))
    r = thermoopt.solve(s)
    assert r.converged and all(e["converged"] for e in r.path)
    mats = [LIBRARY[("SS304", "Al")[i % 2]] for i in range(s.n)]
    ref = independent_path(mats, 1e-3, [(s.strain, s.t_cold, s.t_hot)] + s.path_states(), s.t_ref)
    for e, (F, Q, _) in zip(r.path, ref[1:]):
        assert e["force"] == pytest.approx(F, rel=1e-9) and e["heat"] == pytest.approx(Q, rel=1e-9)
    np.testing.assert_allclose(r.overlap, ref[-1][2], rtol=1e-9)


def test_long_plastic_chain_verifies_as_marched(monkeypatch):
    """N = 1000 past yield, heated and partly cooled: each state is the reduced march's, verified on the full
    per-particle residual (no Newton fallback), and the search agrees with Broyden."""
    s = thermoopt.Scene.from_dict({
        "chain": {"n": 1000, "radius": 1e-3, "material": "SS304"},
        "load": {"strain": 0.0158, "t_cold": 300.0, "t_hot": 300.0, "t_ref": 300.0, "h_wall": 1e6,
                 "path": [{"t_hot": 400.0}, {"t_hot": 380.0}]},
        "model": {"contact": "thornton-ning"}})
    full = methods.full
    monkeypatch.setattr(methods, "full", lambda *a, **k: pytest.fail("the reduced march did not verify"))
    r, seen = _states(s, monkeypatch)
    monkeypatch.setattr(methods, "full", full)
    assert r.converged and all(e["converged"] for e in r.path)
    assert r.path[1]["force"] < r.path[0]["force"]  # cooling unloads
    monkeypatch.setattr(reduced, "_in_force", lambda *a: None)
    P, tol, max_iter, T0, (F, Q, T, _) = seen[-1]
    F0, Q0, _, _ = reduced.solve(P, tol, max_iter, T0=T0)
    assert F == pytest.approx(F0, rel=1e-9) and Q == pytest.approx(Q0, rel=1e-9)


def test_state_from_force_closes_the_hot_wall_to_rounding_under_a_law_with_history():
    """The positions' rounding is spread over the contacts: at N = 1000, unloaded from a plastic state, the hot
    wall's overlap as the chain model computes it from the positions is the law's own to far below its elastic
    part gamma - gamma_p (in plain double sums it was 4e-10 of it, and failed verification)."""
    s = thermoopt.Scene.from_dict({"chain": {"n": 1000, "radius": 1e-3, "material": "SS304"},
                                   "load": {"strain": 0.0158, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6},
                                   "model": {"contact": "thornton-ning"}})
    P = scene_parameters(s)
    F, Q, T, _ = reduced.solve(P, 1e-10)
    C = reduced.Constants(P)
    P = dict(P, t_hot=460.0, gamma_max=C.overlaps(F, C.radii(T)))  # the loaded state's history, cooled
    F, Q, T, _ = reduced.solve(P, 1e-10, T0=T)
    C = reduced.Constants(P)
    k = C.constants(C.radii(T))
    gamma, slack = C.law.overlap(F, k), C.law.overlap(0 * F, k)
    assert np.all(gamma < P["gamma_max"])  # unloading
    got = chain.contact_state(reduced.state_from_force(F, T, P), T, P)["gamma"]
    assert abs(got[-1] - gamma[-1]) <= 1e-11 * (gamma[-1] - slack[-1])
    assert verify.check(reduced.state_from_force(F, T, P), T, P, 1e-10).ok
