"""Thornton-Ning's elastic-plastic law: closed forms of MODEL.md, continuity, and the chain on first loading."""
import math

import casadi as ca
import numpy as np
import pytest

import thermoopt
from thermoopt import InvalidScene, Scene, contacts, laws, paths
from thermoopt.contacts import thornton_ning as tn
from thermoopt.materials import LIBRARY

LAW = contacts.get("thornton-ning")
E, R, PY = 1.05e11, 5e-4, 3.44e8  # SS304-like ghost pair of a 1 mm sphere


def c_of(gamma_max=0.0, **kw):
    return dict({"E_star": E, "R_star": R, "p_y": PY, "gamma_max": gamma_max}, **kw)


def test_capabilities_and_registry():
    assert contacts.get("Thornton-Ning") is LAW
    assert LAW.has(contacts.INVERTIBLE)
    assert not LAW.has(contacts.ELASTIC) and not LAW.has(contacts.POWER_LAW)
    assert LAW.material_fields == ("p_y",) and LAW.history == ("gamma_max",)


def test_yield_onset():
    g_y = tn.yield_overlap(E, R, PY)
    assert g_y == pytest.approx((math.pi * PY / (2 * E)) ** 2 * R, rel=1e-15)
    # F_y is the Hertz force there, and Hertz's peak pressure is p_y
    assert tn.yield_force(E, R, PY) == pytest.approx(laws.hertz_force(E, R, g_y), rel=1e-14)
    assert tn.peak_pressure(E, R, laws.contact_radius(R, g_y)) == pytest.approx(PY, rel=1e-14)
    below = np.array([0.1, 0.5, 0.999]) * g_y
    np.testing.assert_allclose(LAW.force(below, c_of()), laws.hertz_force(E, R, below), rtol=1e-14)
    assert not LAW.yielded(0.999 * g_y, c_of()) and LAW.yielded(1.001 * g_y, c_of())


def test_plastic_branch_and_continuity_at_yield():
    g_y, F_y = tn.yield_overlap(E, R, PY), tn.yield_force(E, R, PY)
    g = np.array([2.0, 10.0, 1e3]) * g_y
    np.testing.assert_allclose(LAW.force(g, c_of()), F_y + math.pi * PY * R * (g - g_y), rtol=1e-14)
    np.testing.assert_allclose(LAW.radius(g, c_of()), np.sqrt(R * g), rtol=1e-14)
    # F and a continuous at gamma_y, and F is C1 there (both slopes pi p_y R*): Newton-friendly
    lo, hi = g_y * (1 - 1e-10), g_y * (1 + 1e-10)
    assert LAW.force(lo, c_of()) == pytest.approx(LAW.force(hi, c_of()), rel=1e-9)
    assert LAW.radius(lo, c_of()) == pytest.approx(LAW.radius(hi, c_of()), rel=1e-9)
    assert LAW.stiffness(lo, c_of()) == pytest.approx(LAW.stiffness(hi, c_of()), rel=1e-9)
    assert LAW.stiffness(hi, c_of()) == pytest.approx(math.pi * PY * R, rel=1e-12)


def test_unloading_curve_is_models_formula():
    g_y = tn.yield_overlap(E, R, PY)
    G = 300 * g_y
    c = c_of(G)
    F_max = tn.yield_force(E, R, PY) + math.pi * PY * R * (G - g_y)
    a_max = math.sqrt(R * G)
    R_p = 4 * E * a_max**3 / (3 * F_max)
    g_p = G - (3 * F_max / (4 * E * math.sqrt(R_p))) ** (2 / 3)
    g = np.linspace(g_p, G, 7)[1:-1]
    np.testing.assert_allclose(LAW.force(g, c), 4 / 3 * E * math.sqrt(R_p) * (g - g_p) ** 1.5, rtol=1e-9)
    np.testing.assert_allclose(LAW.radius(g, c), np.sqrt(R_p * (g - g_p)), rtol=1e-9)
    # continuity at gamma_max, with a kink: unloading is stiffer than loading
    lo, hi = G * (1 - 1e-12), G * (1 + 1e-12)
    assert LAW.force(lo, c) == pytest.approx(F_max, rel=1e-9) and LAW.force(hi, c) == pytest.approx(F_max, rel=1e-9)
    assert LAW.radius(lo, c) == pytest.approx(a_max, rel=1e-9) and LAW.radius(hi, c) == pytest.approx(a_max, rel=1e-9)
    assert LAW.stiffness(lo, c) == pytest.approx(2 * E * a_max, rel=1e-9)
    assert LAW.stiffness(lo, c) > 1.5 * LAW.stiffness(hi, c)
    # unloading ends at the plastic overlap: no force, no contact area, and none below it
    assert LAW.force(g_p * (1 + 1e-9), c) < 1e-9 * F_max
    assert LAW.force(np.array([g_p, 0.5 * g_p, -g_y]), c).max() == 0.0
    assert LAW.radius(g_p, c) < 1e-9 * a_max
    # reloading past gamma_max continues the loading line
    assert LAW.force(2 * G, c) == pytest.approx(LAW.force(2 * G, c_of()), rel=1e-12)


def test_an_elastic_history_unloads_on_hertz():
    g_y = tn.yield_overlap(E, R, PY)
    g = np.array([0.2, 0.6]) * g_y
    np.testing.assert_allclose(LAW.force(g, c_of(0.8 * g_y)), laws.hertz_force(E, R, g), rtol=1e-14)
    np.testing.assert_allclose(LAW.radius(g, c_of(0.8 * g_y)), laws.contact_radius(R, g), rtol=1e-14)
    assert LAW.dissipation(0.8 * g_y, c_of()) == pytest.approx(0.0, abs=1e-18 * LAW.energy(g_y, c_of()))


def test_dissipation_is_the_area_of_the_loop():
    """Load once to gamma_max, unload to F = 0: the area between the curves, by quadrature."""
    from scipy.integrate import quad

    g_y = tn.yield_overlap(E, R, PY)
    G = 50 * g_y
    w_load = quad(lambda g: float(LAW.force(g, c_of())), 0, G, points=[g_y], epsabs=0, epsrel=1e-12)[0]
    g_p = tn._Branches(c_of(G)).g_p
    w_back = quad(lambda g: float(LAW.force(g, c_of(G))), g_p, G, epsabs=0, epsrel=1e-12)[0]
    D = LAW.dissipation(G, c_of())
    assert D > 0 and D == pytest.approx(w_load - w_back, rel=1e-9)
    # the energy at frozen history is the potential of the force, and below G what unloading gives back
    assert LAW.energy(G, c_of(G)) == pytest.approx(w_back, rel=1e-9)


def test_casadi_symbols_follow_every_branch():
    g_y = tn.yield_overlap(E, R, PY)
    G = 40 * g_y
    g = np.array([0.5 * g_y, 2 * g_y, 0.99 * G, 2 * G])
    gs, hs = ca.SX.sym("g", 4), ca.SX.sym("h", 4)
    c = c_of(hs)
    f = ca.Function("f", [gs, hs], [LAW.force(gs, c), LAW.radius(gs, c), ca.jacobian(LAW.force(gs, c), gs)])
    hist = np.array([0.0, 0.0, G, G])
    F, a, J = (np.array(v) for v in f(g, hist))
    cn = c_of(hist)
    np.testing.assert_allclose(F.ravel(), LAW.force(g, cn), rtol=1e-14)
    np.testing.assert_allclose(a.ravel(), LAW.radius(g, cn), rtol=1e-14)
    np.testing.assert_allclose(np.diag(J), LAW.stiffness(g, cn), rtol=1e-12)


def _scene(mat="SS304", law="thornton-ning", strain=0.01, **load):
    return Scene.from_dict({"chain": {"n": 6, "radius": 1e-3, "material": mat},
                            "load": dict({"strain": strain, "t_cold": 300.0, "t_hot": 300.0}, **load),
                            "model": {"contact": law}})


@pytest.mark.parametrize("mat", ["SS304", "Al", "PTFE"])
def test_uniform_chain_on_the_plastic_branch(mat):
    """One material at uniform T: every overlap is 2 R eps, and F is the plastic branch of the ghost pair."""
    eps, Rr = 0.01, 1e-3
    r = thermoopt.solve(_scene(mat, strain=eps))
    m = LIBRARY[mat]
    Eg = m.E / (2 * (1 - m.nu**2))
    g = 2 * Rr * eps
    g_y = tn.yield_overlap(Eg, Rr / 2, m.p_y)
    assert g > g_y
    np.testing.assert_allclose(r.overlap, g, rtol=1e-9)
    F = tn.yield_force(Eg, Rr / 2, m.p_y) + math.pi * m.p_y * Rr / 2 * (g - g_y)
    np.testing.assert_allclose(r.contact_force, F, rtol=1e-9)
    np.testing.assert_allclose(r.contact_radius, Rr * math.sqrt(eps), rtol=1e-9)


def test_heat_through_the_loading_contact_radius():
    """alpha = 0, dT > 0: a = R sqrt(eps) on the loading branch as for Hertz, so Q is Hertz's closed form."""
    data = {"chain": {"n": 5, "radius": 1e-3, "material": {"E": 193e9, "nu": 0.29, "k": 16.2, "alpha": 0.0,
                                                             "p_y": 3.44e8}},
            "load": {"strain": 0.02, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}}
    hz = thermoopt.solve(Scene.from_dict(data))
    pl = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert pl.heat == pytest.approx(hz.heat, rel=1e-9) and pl.force < 0.1 * hz.force


def test_elastic_scene_is_hertz_under_either_law():
    """PTFE yields at eps ~ 2e-3: at 1e-4 every contact stays elastic and the laws agree."""
    hz = thermoopt.solve(_scene("PTFE", "hertz", strain=1e-4, t_hot=310.0))
    pl = thermoopt.solve(_scene("PTFE", strain=1e-4, t_hot=310.0))
    assert pl.force == pytest.approx(hz.force, rel=1e-9) and pl.heat == pytest.approx(hz.heat, rel=1e-9)


@pytest.mark.parametrize("mat, eps_y", [("SS304", 6.6e-6), ("Al", 7.8e-5), ("PTFE", 2.26e-3)])
def test_library_yield_onset_strains(mat, eps_y):
    """Uniform chain: gamma_y = 2 R eps_y with the ghost pair, so eps_y = (pi p_y / (2 E_g))^2 / 4."""
    m = LIBRARY[mat]
    Eg = m.E / (2 * (1 - m.nu**2))
    assert (math.pi * m.p_y / (2 * Eg)) ** 2 / 4 == pytest.approx(eps_y, rel=0.02)


def test_p_y_input():
    base = {"chain": {"n": 2, "radius": 1e-3}, "load": {"strain": 0.01, "t_cold": 300, "t_hot": 300},
            "model": {"contact": "thornton-ning"}}
    mat = {"E": 1e9, "nu": 0.3, "k": 1.0, "alpha": 1e-5}
    with pytest.raises(InvalidScene, match=r"chain\.material.*p_y") as exc:
        Scene.from_dict({**base, "chain": {**base["chain"], "material": mat}})
    assert "\n" not in str(exc.value) and exc.value.key == "chain.material.p_y"
    for bad in (0.0, -1e8, "soft"):
        with pytest.raises(InvalidScene, match=r"chain\.material\.p_y") as exc:
            Scene.from_dict({**base, "chain": {**base["chain"], "material": {**mat, "p_y": bad}}})
        assert "\n" not in str(exc.value)
    with pytest.raises(InvalidScene, match=r"chain\.materials\[1\]\.p_y"):
        Scene.from_dict({**base, "chain": {**base["chain"], "materials": ["Al", mat]}})
    s = Scene.from_dict({**base, "chain": {**base["chain"], "material": {**mat, "p_y": 5e7}}})
    assert np.all(s.p_y == 5e7)
    assert np.all(Scene.from_dict({**base, "chain": {**base["chain"], "material": mat, "p_y": 2e7}}).p_y == 2e7)
    # the elastic law does not need it
    assert np.all(np.isnan(Scene.from_dict({**base, "chain": {**base["chain"], "material": mat},
                                            "model": {"contact": "hertz"}}).p_y))
    mixed = Scene.from_dict({**base, "chain": {**base["chain"], "materials": ["Al", "PTFE"]}})
    assert list(mixed.p_y) == [LIBRARY["Al"].p_y, LIBRARY["PTFE"].p_y]


def test_sensitivity_to_p_y_at_frozen_history():
    """On the loading branch F = F_y + pi p_y R* (gamma - gamma_y): dF/dp_y at fixed overlaps, in closed form."""
    s = _scene("Al", strain=0.01)
    r = thermoopt.solve(s)
    m = LIBRARY["Al"]
    Eg, Rs, g = m.E / (2 * (1 - m.nu**2)), 0.5e-3, 2e-3 * 0.01
    g_y = tn.yield_overlap(Eg, Rs, m.p_y)
    # uniform T, walls fixed: the overlaps stay 2 R eps, so dF/dp_y is the law's partial derivative
    dF = 3 * tn.yield_force(Eg, Rs, m.p_y) / m.p_y + math.pi * Rs * (g - g_y) - math.pi * m.p_y * Rs * 2 * g_y / m.p_y
    assert r.sensitivity("force", "chain.p_y") == pytest.approx(dF, rel=1e-6)
    with pytest.raises(InvalidScene, match="chain.p_y"):
        thermoopt.solve(_scene("Al", "hertz")).sensitivity("force", "chain.p_y")


def test_fit_recovers_p_y_of_one_material():
    """A mixed chain under the plastic law: equal forces, so the overlaps (and displacements) tell p_y apart."""
    from thermoopt import inverse

    def mixed(p_y_al):
        return Scene.from_dict({"chain": {"n": 6, "radius": 1e-3, "materials": [
            "SS304", {"name": "Al", "E": 70e9, "nu": 0.33, "k": 237.0, "alpha": 23.6e-6, "p_y": p_y_al}]},
            "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 400.0, "h_wall": 1e6},
            "model": {"contact": "thornton-ning"}})

    truth = thermoopt.solve(mixed(4.4e8))
    data = {"particle": list(range(1, 7)), "u": [float(v) for v in truth.u]}
    f = inverse.fit(mixed(2e8), data, ["p_y:Al"])
    assert f.converged and abs(f.params["p_y:Al"] / 4.4e8 - 1) < 1e-5
    with pytest.raises(InvalidScene, match="p_y"):
        inverse.fit(_scene("Al", "hertz"), data, ["p_y"])


def test_elastic_range_is_hertz_bit_for_bit():
    """Where ``in_elastic_range`` holds, force, radius and energy are Hertz's exactly (the elastic route
    reuses the Hertz verdict on that promise); it fails at yield and once the history has yielded."""
    hz = contacts.get("hertz")
    g_y = tn.yield_overlap(E, R, PY)
    g = np.array([1e-3, 0.3, 0.9, 0.999999]) * g_y
    for gm in (0.0, 0.5 * g_y, g_y):
        c = c_of(gm)
        assert np.all(LAW.in_elastic_range(g, c))
        for f in ("force", "radius", "energy"):
            assert np.array_equal(getattr(LAW, f)(g, c), getattr(hz, f)(g, c)), (f, gm)
    assert not np.any(LAW.in_elastic_range(np.array([g_y, 1.5 * g_y]), c_of()))
    assert not np.any(LAW.in_elastic_range(0.5 * g_y, c_of(1.01 * g_y)))  # set contact: R_p > R*
    assert not np.any(hz.in_elastic_range(g, c_of()))  # a law without an elastic range: never


def _elastic_tn(n=12, **load):
    mat = {"E": 193e9, "nu": 0.29, "k": 16.2, "alpha": 17.3e-6, "p_y": 5e10}
    return {"chain": {"n": n, "radius": 1e-3, "material": mat},
            "load": dict({"strain": 0.004, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e7}, **load)}


@pytest.mark.parametrize("n", [12, 500])
def test_elastic_tn_scene_takes_the_elastic_route(n, monkeypatch):
    """A TN scene below yield everywhere is solved as the Hertz scene (state identical to the bit: the same
    fast path ran), verified once, and agrees with the plastic route forced on it."""
    data = _elastic_tn(n)
    legs = []
    leg = paths._Follower.leg
    monkeypatch.setattr(paths._Follower, "leg", lambda self, *a: legs.append(a) or leg(self, *a))
    checks = []  # the state is verified once, by the elastic method (its verdict is this law's too)
    check = paths.check
    monkeypatch.setattr(paths, "check", lambda *a: checks.append(a) or check(*a))
    hz = thermoopt.solve(Scene.from_dict(data))
    fast = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert all(np.array_equal(a, b) for a, b in zip(fast.state, hz.state))
    assert fast.force == hz.force and fast.heat == hz.heat and fast.path == [] and legs == [] and checks == []
    # the plastic route (the elastic range switched off) follows the load and finds the same state
    monkeypatch.setattr(type(LAW), "in_elastic_range", lambda self, g, c: 0 * g > 0)
    slow = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert len(legs) == 1
    assert slow.force == pytest.approx(hz.force, rel=1e-9) and slow.heat == pytest.approx(hz.heat, rel=1e-9)


def test_tn_scene_past_yield_takes_the_plastic_route():
    # p_y low enough that the wall contacts yield at this strain: the answer is not Hertz's
    data = _elastic_tn(12)
    data["chain"]["material"] = dict(data["chain"]["material"], p_y=2e9)
    hz = thermoopt.solve(Scene.from_dict(data))
    pl = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert pl.force < 0.99 * hz.force


def test_parameters_for_the_elastic_range_are_the_hertz_scenes():
    """chain.for_law derives what chain.parameters gives for the Hertz scene (the elastic route's P)."""
    from thermoopt import chain

    data = _elastic_tn(5)
    tn_scene = Scene.from_dict({**data, "model": {"contact": "thornton-ning"}})
    hz_scene = Scene.from_dict(data)
    hz = contacts.get("hertz")
    P = chain.for_law(chain.parameters(tn_scene, chain.scales_for(tn_scene)), hz, chain.force_scale(tn_scene, hz))
    Q = chain.parameters(hz_scene, chain.scales_for(hz_scene))
    assert set(P) - {"_materials"} == set(Q) and "p_y" not in P and "gamma_max" not in P
    for k in Q:
        assert np.array_equal(P[k], Q[k]) if isinstance(Q[k], np.ndarray) else P[k] == Q[k], k
    mp, mq = chain.material_constants(P), chain.material_constants(Q)
    assert set(mp) == set(mq) and all(np.array_equal(mp[k], mq[k]) for k in mq)


def test_fields_at_reads_the_cached_constants_or_the_tables():
    """``chain.fields_at``: a constant p_y comes from the parameters' cached material constants (the very
    arrays); a tabulated one is taken at each particle's temperature, as ``contact_fields`` gives it."""
    from thermoopt import chain
    from thermoopt.model import scene_parameters

    data = _elastic_tn(6)
    P = scene_parameters(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    T = np.linspace(300.0, 500.0, 6)
    assert chain.fields_at(P, T)["p_y"] is chain.material_constants(P)["p_y"]
    np.testing.assert_array_equal(chain.fields_at(P, T)["p_y"], chain.contact_fields(P, LAW)["p_y"])
    mat = dict(data["chain"]["material"], p_y=[[250.0, 6e10], [900.0, 2e10]])
    Pt = scene_parameters(Scene.from_dict({**data, "chain": dict(data["chain"], material=mat),
                                           "model": {"contact": "thornton-ning", "properties": "temperature"}}))
    want = chain.contact_fields(chain.at_temperature(Pt, T), LAW)["p_y"]
    np.testing.assert_array_equal(chain.fields_at(Pt, T)["p_y"], want)
    assert want[0] > want[-1]  # p_y falls with temperature: the hot wall contact is the softer


ELASTIC_PATH = [{"t_hot": 450.0}, {"strain": 0.0035}, {"t_hot": 520.0, "strain": 0.0042}]


@pytest.mark.parametrize("n", [12, 500])
def test_elastic_tn_path_takes_the_elastic_route(n, monkeypatch):
    """A TN path that stays below yield: every state (each step's end and its interior samples) is solved as
    the Hertz scene at that load, and the entries are the Hertz path's; the plastic route agrees."""
    data = _elastic_tn(n)
    data["load"] = dict(data["load"], path=ELASTIC_PATH)
    laws = []
    run = paths.methods.run
    monkeypatch.setattr(paths.methods, "run", lambda m, sc, P, o: laws.append(sc.contact) or run(m, sc, P, o))
    quiet = paths.methods.quiet
    monkeypatch.setattr(paths.methods, "quiet", lambda sc, P, o: laws.append(sc.contact) or quiet(sc, P, o))
    hz = thermoopt.solve(Scene.from_dict(data))
    laws.clear()
    fast = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert fast.converged and set(laws) == {"hertz"} and all(e["dissipated"] == 0 for e in fast.path)
    assert [e["force"] for e in fast.path] == pytest.approx([e["force"] for e in hz.path], rel=1e-10)
    assert [e["heat"] for e in fast.path] == pytest.approx([e["heat"] for e in hz.path], rel=1e-10)
    np.testing.assert_allclose(fast.overlap, hz.overlap, rtol=1e-10)
    # the plastic route (the elastic range switched off) follows the same path to the same states
    monkeypatch.setattr(type(LAW), "in_elastic_range", lambda self, g, c: 0 * g > 0)
    laws.clear()
    slow = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert "thornton-ning" in laws
    assert [e["force"] for e in slow.path] == pytest.approx([e["force"] for e in hz.path], rel=1e-9)
    np.testing.assert_allclose(slow.overlap, hz.overlap, rtol=1e-9)


def test_a_path_that_yields_after_elastic_entries_leaves_the_elastic_route():
    """Entries below yield take the elastic route; the entry that passes yield is followed under the law, and
    the cycle back keeps its plastic set (less force than Hertz)."""
    data = _elastic_tn(12)
    data["chain"]["material"] = dict(data["chain"]["material"], p_y=1e10)
    data["load"] = dict(data["load"], strain=0.002, path=[{"strain": 0.003}, {"strain": 0.006}, {"strain": 0.0055}])
    hz = thermoopt.solve(Scene.from_dict(data))
    tn = thermoopt.solve(Scene.from_dict({**data, "model": {"contact": "thornton-ning"}}))
    assert tn.path[0]["force"] == pytest.approx(hz.path[0]["force"], rel=1e-10) and tn.path[0]["dissipated"] == 0
    assert tn.path[1]["dissipated"] > 0 and tn.force < 0.99 * hz.force


def test_elastic_force_limit_is_the_elastic_range_in_force():
    """Below ``elastic_force_limit`` Hertz's overlap is in the elastic range, just above it is not; a set
    contact has none; the limit does not fall as R* grows (``paths._Follower.step_elastic`` relies on both)."""
    hz = contacts.get("hertz")
    F_y = float(LAW.elastic_force_limit(c_of()))
    assert F_y == pytest.approx(tn.yield_force(E, R, PY), rel=1e-15)
    assert np.all(LAW.in_elastic_range(hz.overlap(np.array([1e-6, 0.5, 0.999999]) * F_y, c_of()), c_of()))
    assert not np.any(LAW.in_elastic_range(hz.overlap(1.000001 * F_y, c_of()), c_of()))
    assert LAW.elastic_force_limit(c_of(1.01 * tn.yield_overlap(E, R, PY))) == 0
    radii = np.linspace(0.5, 2.0, 7) * R
    for gm in (0.0, 0.9 * tn.yield_overlap(E, R, PY)):
        assert np.all(np.diff(LAW.elastic_force_limit(c_of(gm, R_star=radii))) >= 0)
    assert np.all(hz.elastic_force_limit(c_of()) == 0)  # a law without an elastic range: never


def test_step_bound_holds_the_elastic_states_of_a_leg():
    """The force bound of a leg's envelope (``step_elastic``'s proof) lies above the Hertz force at loads along
    the leg, and the test declines a leg whose end yields."""
    from thermoopt import existence
    from thermoopt.model import scene_parameters
    from thermoopt.solve import _options

    data = _elastic_tn(12)
    scene = Scene.from_dict({**data, "model": {"contact": "thornton-ning"}})
    f = paths._Follower(scene, scene_parameters(scene), _options(scene, {}))
    a, b = (0.004, 300.0, 500.0), (0.0042, 300.0, 520.0)
    P_el = f.elastic_scene()[1]
    bound = existence.force_bound(dict(P_el, strain=0.0042, t_cold=300.0, t_hot=520.0), 0.0042)
    for lam in (0.0, 0.3, 0.7, 1.0):
        load = tuple(x + lam * (y - x) for x, y in zip(a, b))
        hz = thermoopt.solve(Scene.from_dict(data).replace(**dict(zip(("load.strain", "load.t_cold", "load.t_hot"),
                                                                        load))))
        assert hz.force < bound
    assert f.step_elastic(a, b)
    assert not f.step_elastic(a, (0.9, 300.0, 520.0))  # far past yield at the end
    soft_data = dict(data, chain=dict(data["chain"], material=dict(data["chain"]["material"], p_y=1e9)))
    soft = Scene.from_dict({**soft_data, "model": {"contact": "thornton-ning"}})
    assert not paths._Follower(soft, scene_parameters(soft), _options(soft, {})).step_elastic(a, b)


@pytest.mark.parametrize("n", [12, 500])
def test_elastic_tn_path_takes_hertz_sampling(n, monkeypatch):
    """A TN path whose steps provably stay elastic solves one state per entry, as Hertz's does, and every
    entry and the final state are bit for bit those of the sampled route (interior samples checked)."""
    data = _elastic_tn(n)
    data["load"] = dict(data["load"], path=ELASTIC_PATH)
    states = []
    solve_at = paths._Follower.solve_at
    monkeypatch.setattr(paths._Follower, "solve_at", lambda self, *a, **k: states.append(a) or solve_at(self, *a, **k))
    hz = thermoopt.solve(Scene.from_dict(data))
    n_hertz, states[:] = len(states), []
    scene = {**data, "model": {"contact": "thornton-ning"}}
    fast = thermoopt.solve(Scene.from_dict(scene))
    # Hertz: the [load] state and every entry; TN: the same, its [load] state by ``elastic_first_load``
    assert len(states) + 1 == n_hertz == len(ELASTIC_PATH) + 1
    monkeypatch.setattr(paths._Follower, "step_elastic", lambda self, a, b: False)
    states[:] = []
    sampled = thermoopt.solve(Scene.from_dict(scene))
    assert len(states) == 3 * len(ELASTIC_PATH)  # each step's end and its two interior samples
    assert fast.path == sampled.path and all(e["steps"] == 1 and e["turns"] == 0 for e in fast.path)
    assert all(np.array_equal(x, y) for x, y in zip(fast.state, sampled.state))
    assert fast.force == sampled.force and fast.heat == sampled.heat
    assert [e["force"] for e in fast.path] == pytest.approx([e["force"] for e in hz.path], rel=1e-10)


@pytest.mark.parametrize("path", [(), ({"t_hot": 450.0},)])
def test_elastic_route_gives_no_stale_answer_after_arrays_are_unfrozen_by_hand(path):
    """The elastic route's derived scene, parameters and fields are kept for the scene's own cached
    parameters only: radii changed in place by hand give the answer of a scene made with them."""
    data = _elastic_tn(8)
    data["load"] = dict(data["load"], path=list(path))
    scene = Scene.from_dict({**data, "model": {"contact": "thornton-ning"}})
    thermoopt.solve(scene)
    owner = scene.radius.base  # the private copy: only reachable on purpose
    owner.setflags(write=True)
    owner *= 2
    fresh = Scene.from_dict({**data, "chain": dict(data["chain"], radius=2e-3), "model": {"contact": "thornton-ning"}})
    assert thermoopt.solve(scene).force == pytest.approx(thermoopt.solve(fresh).force, rel=1e-9)
