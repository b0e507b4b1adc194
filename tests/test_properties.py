"""Temperature-dependent properties (issue 11, point 3): tables, their use in the chain, fast paths declining.

The chain check is an independent implementation: a plain-Python march on (F, Q) with the laws of
MODEL.md written out here, each particle's properties at its own temperature, the thermal growth as a
numerical integral of the interpolated alpha.
"""
from __future__ import annotations

import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from scipy import integrate, optimize

import thermoopt
from thermoopt import InvalidScene, fastpaths
from thermoopt.model import model_of
from thermoopt.properties import Table, parse
from thermoopt.sensitivity import sensitivity

LOAD = {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0, "h_wall": 1e6}
SS = {"E": 193e9, "nu": 0.29, "k": 16.2, "alpha": 17.3e-6}


def scene(material, n=10, load=None, **model):
    d = {"chain": {"n": n, "radius": 1e-3}, "load": dict(LOAD, **(load or {}))}
    d["chain"]["materials" if isinstance(material, list) else "material"] = material
    if model:
        d["model"] = model
    return thermoopt.Scene.from_dict(d)


# ------------------------------------------------------------------ the table itself
TAB = Table((250.0, 300.0, 500.0, 900.0), (10.0, 12.0, 11.0, 20.0))


def test_value_is_linear_interpolation_and_clamped():
    T = np.linspace(200, 1000, 801)
    assert np.allclose(TAB.value(T), np.interp(T, TAB.t, TAB.v), rtol=0, atol=1e-12)


def test_value_and_integral_are_the_same_in_casadi_sx():
    x = ca.SX.sym("x")
    a = ca.SX.sym("a")
    f = ca.Function("f", [x, a], [TAB.value(x), TAB.integral(a, x)])
    for T in (240.0, 260.0, 300.0, 420.0, 899.0, 950.0):
        v, i = f(T, 280.0)
        assert float(v) == pytest.approx(float(TAB.value(T)), abs=1e-13)
        assert float(i) == pytest.approx(float(TAB.integral(280.0, T)), rel=1e-13, abs=1e-12)


def test_integral_is_exact_for_piecewise_linear():
    for a, b in ((300.0, 600.0), (260.0, 880.0), (700.0, 310.0), (200.0, 1000.0), (400.0, 400.0)):
        lo, hi = min(a, b), max(a, b)  # trapezoids between every breakpoint: exact for piecewise linear
        x = np.unique(np.concatenate(([lo, hi], [t for t in TAB.t if lo < t < hi])))
        y = np.interp(x, TAB.t, TAB.v)
        exact = float(np.sum((x[1:] - x[:-1]) * (y[1:] + y[:-1]) / 2)) * (1 if b >= a else -1)
        assert float(TAB.integral(a, b)) == pytest.approx(exact, rel=1e-12, abs=1e-12)


# ------------------------------------------------------------------ the chain
def const_table(v):
    return [[250.0, v], [450.0, v], [900.0, v]]


def test_constant_tables_equal_the_constant_scene():
    s0 = scene(["SS304", "Al"], n=7)
    s1 = scene([{**SS, **{f: const_table(v) for f, v in SS.items()}},
                {"E": const_table(70e9), "nu": 0.33, "k": const_table(237.0), "alpha": const_table(23.6e-6)}], n=7)
    assert "constant_properties" not in model_of(s1).features
    r0, r1 = thermoopt.solve(s0), thermoopt.solve(s1)
    assert r1.force == pytest.approx(r0.force, rel=1e-12)
    assert r1.heat == pytest.approx(r0.heat, rel=1e-12)
    assert np.allclose(r1.T, r0.T, rtol=1e-12, atol=0)
    assert np.allclose(r1.x, r0.x, rtol=1e-12, atol=0)


def test_table_scene_takes_no_fast_path_yet_solves_and_verifies():
    s = scene("SS304", properties="temperature")
    m = model_of(s)
    assert "constant_properties" not in m.features
    assert fastpaths.applicable(m) == []
    r = thermoopt.solve(s)
    assert r.converged and r.status == "CONVERGED"
    assert not any(w in r.method for w in ("reduced", "decoupled", "compiled"))
    assert r.residual < 1e-9
    # every method of the full system agrees
    r2 = thermoopt.solve(s, method="kinsol")
    assert r2.force == pytest.approx(r.force, rel=1e-9)
    # the default stays the paper's constants
    assert "constant_properties" in model_of(scene("SS304")).features


def test_different_tables_never_share_a_model():
    a = scene({**SS, "k": [[250.0, 10.0], [900.0, 30.0]]})
    b = scene({**SS, "k": [[250.0, 10.0], [900.0, 40.0]]})
    assert model_of(a).key != model_of(b).key and model_of(a).casadi is not model_of(b).casadi
    assert thermoopt.solve(a).heat != pytest.approx(thermoopt.solve(b).heat, rel=1e-3)
    assert model_of(a) is model_of(scene({**SS, "k": [[250.0, 10.0], [900.0, 30.0]]}))


K_TAB = [[250.0, 12.0], [400.0, 16.0], [700.0, 24.0]]
E_TAB = [[250.0, 200e9], [700.0, 150e9]]
A_TAB = [[250.0, 15e-6], [500.0, 18e-6], [700.0, 21e-6]]


def _interp(tab, T):
    t, v = np.array(tab).T
    return float(np.interp(T, t, v))


def march(n, R, nu, h, load, k_tab, E_tab, a_tab):
    """Independent (F, Q) march of MODEL.md with properties at each particle's temperature."""
    t_c, t_h, t_ref, eps = load["t_cold"], load["t_hot"], load.get("t_ref", load["t_cold"]), load["strain"]

    def radius(T):
        strain, _ = integrate.quad(lambda s: _interp(a_tab, s), t_ref, T, epsabs=1e-16, epsrel=1e-13,
                                   points=[p[0] for p in a_tab if min(t_ref, T) < p[0] < max(t_ref, T)] or None)
        return R * (1 + strain)

    def Eg(T):  # ghost modulus
        return _interp(E_tab, T) / (2 * (1 - nu ** 2))

    def hertz_gamma(F, E_star, R_star):
        return (3 * F / (4 * E_star * math.sqrt(R_star))) ** (2 / 3)

    def wall_G(a, k):
        return 1 / (1 / (4 * k * a) + 1 / (h * math.pi * a * a))

    def chain(F, Q):
        T1 = optimize.brentq(lambda T: wall_G(math.sqrt(hertz_gamma(F, Eg(T), radius(T) / 2) * radius(T) / 2),
                                              _interp(k_tab, T)) * (T - t_c) - Q, t_c, t_h + 200, xtol=1e-14)
        Ts, gam = [T1], [hertz_gamma(F, Eg(T1), radius(T1) / 2)]
        for _ in range(n - 1):
            Tm = Ts[-1]

            def pair(T):
                Rm, Rn = radius(Tm), radius(T)
                Rs = 1 / (1 / Rm + 1 / Rn)
                Es = 1 / (2 * (1 - nu ** 2) / _interp(E_tab, Tm) / 2 + 2 * (1 - nu ** 2) / _interp(E_tab, T) / 2)
                g = hertz_gamma(F, Es, Rs)
                km, kn = _interp(k_tab, Tm), _interp(k_tab, T)
                return 2 * math.sqrt(g * Rs) * 2 * km * kn / (km + kn) * (T - Tm) - Q, g

            Tn = optimize.brentq(lambda T: pair(T)[0], Tm, t_h + 200, xtol=1e-14)
            Ts.append(Tn)
            gam.append(pair(Tn)[1])
        TN = Ts[-1]
        gN = hertz_gamma(F, Eg(TN), radius(TN) / 2)
        aN = math.sqrt(gN * radius(TN) / 2)
        heat = wall_G(aN, _interp(k_tab, TN)) * (t_h - TN) - Q
        give = gam[0] / 2 + sum(gam[1:]) + gN / 2
        geom = sum(2 * radius(T) for T in Ts) - (1 - eps) * 2 * R * n - give
        return np.array(Ts), heat, geom

    return chain


def test_tabulated_chain_against_an_independent_march():
    load = {"strain": 0.01, "t_cold": 300.0, "t_hot": 650.0, "t_ref": 320.0, "h_wall": 2e5}
    n, R, nu = 5, 1e-3, 0.3
    s = scene({"E": E_TAB, "nu": nu, "k": K_TAB, "alpha": A_TAB}, n=n, load=load)
    r = thermoopt.solve(s, tol=1e-12)
    ch = march(n, R, nu, load["h_wall"], load, K_TAB, E_TAB, A_TAB)
    sol = optimize.root(lambda y: (lambda T, a, b: [a / r.heat, b / (R * 1e-4)])(*ch(y[0] * r.force, y[1] * r.heat)),
                        [1.0, 1.0], method="hybr", tol=1e-14)
    F, Q = sol.x[0] * r.force, sol.x[1] * r.heat
    T, _, _ = ch(F, Q)
    assert F == pytest.approx(r.force, rel=1e-8)
    assert Q == pytest.approx(r.heat, rel=1e-8)
    assert np.allclose(T, r.T, rtol=0, atol=1e-6)
    # and the tables matter: the constant scene at t_ref is a different answer
    s_c = scene({"E": _interp(E_TAB, 320), "nu": nu, "k": _interp(K_TAB, 320), "alpha": _interp(A_TAB, 320)},
                n=n, load=load)
    assert thermoopt.solve(s_c).heat != pytest.approx(r.heat, rel=1e-2)


def test_library_tables_soften_and_conduct_more_when_hot():
    s = scene("SS304", properties="temperature", load={"t_hot": 800.0})
    r, r0 = thermoopt.solve(s), thermoopt.solve(scene("SS304", load={"t_hot": 800.0}))
    assert r.converged and r0.converged
    assert r.heat != pytest.approx(r0.heat, rel=1e-2)
    m = dict(s.tables)
    k_hot = m["k"][0][0].value(800.0)
    assert 22 < k_hot < 23 and 14 < m["k"][0][0].value(300.0) < 15.5
    assert m["E"][0][0].value(800.0) < 0.85 * m["E"][0][0].value(300.0)


def test_tabulated_p_y_under_thornton_ning():
    s = scene("SS304", properties="temperature", contact="thornton-ning", load={"strain": 0.002})
    r = thermoopt.solve(s)
    assert r.converged
    # a hotter, weaker chain carries less force under the plastic law than the constant p_y at 300 K
    r0 = thermoopt.solve(scene("SS304", contact="thornton-ning", load={"strain": 0.002}))
    assert r.force < r0.force


# ------------------------------------------------------------------ sensitivities and fits
def test_sensitivity_to_a_table_scale_factor_matches_central_differences():
    load = {"t_hot": 600.0, "h_wall": 2e5}

    def sc(f):
        return scene({"E": E_TAB, "nu": 0.3, "k": [[t, f * v] for t, v in K_TAB], "alpha": A_TAB}, n=6, load=load)

    r = thermoopt.solve(sc(1.0), tol=1e-12)
    k_ref = _interp(K_TAB, LOAD["t_cold"])  # the chain.k slot holds the table's value at t_ref
    h = 1e-5
    for q in ("heat", "force"):
        dq = sensitivity(r, q, "chain.k") * k_ref  # d q / d (scale factor)
        up, dn = thermoopt.solve(sc(1 + h), tol=1e-12), thermoopt.solve(sc(1 - h), tol=1e-12)
        fd = (getattr(up, q) - getattr(dn, q)) / (2 * h)
        assert dq == pytest.approx(fd, rel=1e-5, abs=1e-9 * abs(getattr(r, q)))
    # alpha's table scales its integral
    a_ref = _interp(A_TAB, LOAD["t_cold"])
    d = sensitivity(r, "force", "chain.alpha") * a_ref

    def sa(f):
        return scene({"E": E_TAB, "nu": 0.3, "k": K_TAB, "alpha": [[t, f * v] for t, v in A_TAB]}, n=6, load=load)

    fd = (thermoopt.solve(sa(1 + h), tol=1e-12).force - thermoopt.solve(sa(1 - h), tol=1e-12).force) / (2 * h)
    assert d == pytest.approx(fd, rel=1e-5)


def test_fit_recovers_the_scale_of_a_conductivity_table():
    from thermoopt import inverse

    truth = scene({"E": E_TAB, "nu": 0.3, "k": [[t, 1.3 * v] for t, v in K_TAB], "alpha": A_TAB}, n=6,
                  load={"h_wall": 2e5})
    r = thermoopt.solve(truth)
    data = {"particle": list(range(1, 7)), "T": [float(x) for x in r.T]}
    start = scene({"E": E_TAB, "nu": 0.3, "k": K_TAB, "alpha": A_TAB}, n=6, load={"h_wall": 2e5})
    fit = inverse.fit(start, data, ["k"])
    k_ref = _interp(K_TAB, LOAD["t_cold"])
    assert fit.params["k"] / k_ref == pytest.approx(1.3, rel=1e-6)


# ------------------------------------------------------------------ bad input
BAD = [
    ({**SS, "k": [[300.0, 16.0]]}, "chain.material.k has 1 point"),
    ({**SS, "k": [[300.0, 16.0], [250.0, 17.0]]}, "below the previous"),
    ({**SS, "k": [[300.0, 16.0], [300.0, 17.0]]}, "repeats"),
    ({**SS, "k": [[250.0, 16.0], [900.0, -1.0]]}, "out of range"),
    ({**SS, "E": [[250.0, 1e9], [900.0, 0.0]]}, "chain.material.E"),
    ({**SS, "k": [[300.0, 16.0], [500.0, 17.0]]}, "does not cover|lies outside"),
    ({**SS, "k": [[250.0, 16.0], ["x", 17.0]]}, "not a \\[T"),
    ({**SS, "alpha": [[250.0, -1e-6], [350.0, 1e-6], [900.0, 2e-6]]}, "is 0 at load.t_ref"),
]


@pytest.mark.parametrize("mat,text", BAD)
def test_bad_tables_are_one_line_errors(mat, text):
    with pytest.raises(InvalidScene, match=text) as e:
        scene(mat)
    assert "\n" not in str(e.value) and e.value.key.startswith("chain.material.")


def test_bad_table_choices():
    with pytest.raises(InvalidScene, match="no temperature tables"):
        scene("Al", properties="temperature")
    with pytest.raises(InvalidScene, match="model.properties"):
        scene("SS304", properties="variable")
    with pytest.raises(InvalidScene, match="lies outside"):
        scene("SS304", properties="temperature", load={"t_hot": 1200.0})
    with pytest.raises(InvalidScene, match="chain.k has 1 point"):
        thermoopt.Scene.from_dict({"chain": {"n": 3, "radius": 1e-3, "material": "SS304", "k": [[300, 1.0]]},
                                   "load": LOAD})


def test_cli_exit_2_on_a_bad_table(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[chain]\nn = 3\nradius = 1e-3\nmaterial = { E = 1e9, nu = 0.3, k = [[300.0, 1.0], [300.0, 2.0]], '
                 'alpha = 1e-5 }\n[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 400.0\n')
    out = subprocess.run([sys.executable, "-m", "thermoopt", "solve", str(p), "--json"], capture_output=True,
                         text=True)
    assert out.returncode == 2
    assert "chain.material.k" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_parse_rejects_non_tables():
    with pytest.raises(InvalidScene):
        parse("abc", "chain.k", lambda v: v > 0, "k > 0")
    with pytest.raises(InvalidScene):
        parse([[300, 1.0], [400, True]], "chain.k", lambda v: v > 0, "k > 0")


def test_fitted_scene_keeps_the_scaled_table():
    from thermoopt import inverse

    truth = scene("SS304", n=6, load={"h_wall": 2e5}, properties="temperature")
    r = thermoopt.solve(truth)
    data = {"particle": list(range(1, 7)), "T": [float(x) for x in r.T]}
    start = truth.replace({"chain.material": {"name": "steel", **{f: [[t, 0.8 * v] for t, v in pts] if f == "k"
                                                                   else [[t, v] for t, v in pts]
                                                                   for f, pts in thermoopt.materials.TEMPERATURE_DATA[
                                                                       "SS304"].items()}, "nu": 0.29}})
    fit = inverse.fit(start, data, ["k"])
    assert fit.params["k"] == pytest.approx(float(truth.k[0]), rel=1e-6)
    tab = dict(fit.scene.tables)["k"][0][0]
    assert tab.value(800.0) == pytest.approx(dict(truth.tables)["k"][0][0].value(800.0), rel=1e-6)
    assert fit.result.heat == pytest.approx(r.heat, rel=1e-6)


def test_tables_are_refused_where_they_would_be_ignored():
    base = scene("SS304", n=3)
    s = base.replace({"model.properties": "temperature"})
    assert "constant_properties" not in model_of(s).features
    with pytest.raises(InvalidScene, match="continuum model"):
        thermoopt.solve_cma(s) if hasattr(thermoopt, "solve_cma") else __import__("thermoopt.cma").cma.solve_cma(s)
    from thermoopt.packing.scene import PackingScene  # packings take constants: a table is an error, not ignored

    with pytest.raises(InvalidScene, match="packing.material.k is a table"):
        PackingScene.from_dict({"packing": {"lattice": "sc", "cells": [1, 1, 2], "radius": 1e-3,
                                            "material": {**SS, "k": [[250.0, 14.0], [900.0, 24.0]]}},
                                "load": LOAD})


def test_p_y_table_under_hertz_changes_no_structure():
    s = scene({**SS, "p_y": [[250.0, 4e8], [900.0, 1e8]]})
    assert "constant_properties" in model_of(s).features  # the elastic law does not use p_y
    r = thermoopt.solve(s)
    assert any("beyond yield" in w for w in r.warnings)


def test_thermal_change_check_uses_the_integral_of_a_table():
    big = [[250.0, 1e-3], [300.0, 1e-3], [900.0, 2e-3]]  # 600 K at ~1.5e-3 1/K: a radius grows by ~0.9
    with pytest.raises(InvalidScene, match="more than half"):
        scene({**SS, "alpha": big}, load={"t_hot": 900.0})


def test_plastic_path_with_tables():
    load = {"strain": 0.01, "t_cold": 300.0, "t_hot": 300.0, "path": [{"t_hot": 330.0}, {"t_hot": 300.0}]}
    s = scene("SS304", n=5, load=load, contact="thornton-ning", properties="temperature")
    r = thermoopt.solve(s)
    assert r.converged and all(e["converged"] for e in r.path)
    assert r.path[-1]["force"] < r.path[0]["force"]  # heated and cooled back: the plastic set
    wide = scene("SS304", n=5, load={**load, "strain": 0.002, "path": [{"t_hot": 500.0}, {"t_hot": 300.0}]},
                 contact="thornton-ning", properties="temperature")
    # the chain comes loose on the way back; the proof of contact loss uses the constant-property march, so
    # a table scene may report it as a stalled path (also NoEquilibrium, exit 3) at the same place
    with pytest.raises(thermoopt.errors.NoEquilibrium, match="path entry 2"):
        thermoopt.solve(wide)


def test_sweep_of_a_table_scene_solves_each_point_with_its_tables():
    from thermoopt.sweeps import sweep

    s = scene("SS304", n=6, properties="temperature")
    rows = sweep(s, {"load.t_hot": [500.0, 700.0]}, threads=1)
    heat = [float(h) for h in rows["heat"]]
    assert all(bool(c) for c in rows["converged"])
    for t_hot, h in zip((500.0, 700.0), heat):
        assert h == pytest.approx(thermoopt.solve(s.replace({"load.t_hot": t_hot})).heat, rel=1e-9)


# ------------------------------------------------------------------ one entry of a table
def _k_scene(k_tab, n=6, **load):
    return scene({"E": E_TAB, "nu": 0.3, "k": k_tab, "alpha": A_TAB}, n=n, load=dict({"h_wall": 2e5}, **load))


@pytest.mark.parametrize("knot, value", [(400.0, 19.0), (250.0, 9.5)])
def test_fit_recovers_one_entry_of_a_conductivity_table(knot, value):
    """Synthetic temperatures of a chain whose k table differs from the start's in one entry: the fit of
    k@T finds that entry (the others untouched, the fitted scene carrying the new table)."""
    from thermoopt import inverse

    truth_tab = [[t, value if t == knot else v] for t, v in K_TAB]
    r = thermoopt.solve(_k_scene(truth_tab))
    data = {"particle": list(range(1, 7)), "T": [float(x) for x in r.T]}
    fit = inverse.fit(_k_scene(K_TAB), data, [f"k@{knot:g}"])
    assert fit.params[f"k@{knot:g}"] == pytest.approx(value, rel=1e-6)
    tab = dict(fit.scene.tables)["k"][0][0]
    assert tab.t == tuple(t for t, _ in K_TAB)
    assert tab.v == pytest.approx([v for _, v in truth_tab], rel=1e-6)
    assert fit.result.heat == pytest.approx(r.heat, rel=1e-6)


def test_fit_of_a_table_entry_per_material_with_a_scale():
    """k:NAME@T in a mixed chain, fitted together with h_wall: both recovered."""
    from thermoopt import inverse

    other = {"name": "plain", "E": 150e9, "nu": 0.3, "k": 20.0, "alpha": 16e-6}

    def sc(k_tab, h):
        mats = [{"name": "tab", "E": E_TAB, "nu": 0.3, "k": k_tab, "alpha": A_TAB}, other] * 4
        return scene(mats, n=8, load={"h_wall": h})

    truth_tab = [[250.0, 12.0], [400.0, 13.0], [700.0, 24.0]]
    r = thermoopt.solve(sc(truth_tab, 3e5))
    data = {"particle": list(range(1, 9)), "T": [float(x) for x in r.T]}
    fit = inverse.fit(sc(K_TAB, 1e5), data, ["k:tab@400", "h_wall"])
    assert fit.params["k:tab@400"] == pytest.approx(13.0, rel=1e-5)
    assert fit.params["h_wall"] == pytest.approx(3e5, rel=1e-5)


def test_table_entry_derivative_is_exact():
    """The knot correction a fit moves is exact: the model at a correction d has the equilibrium of the
    scene whose table holds entry + d."""
    from thermoopt import chain, verify
    from thermoopt.inverse.parameters import parameter_mapping, parse_free, base_parameters

    start = _k_scene(K_TAB)
    free = parse_free(start, ["k@400"])
    base = base_parameters(start, free)
    P = parameter_mapping(base, free, [17.5])
    moved = thermoopt.solve(_k_scene([[250.0, 12.0], [400.0, 17.5], [700.0, 24.0]]), tol=1e-12)
    v = verify.check(*moved.state, P, 1e-10)  # the other scene's equilibrium is this P's
    assert v.ok, v.reason
    (sl,) = [sl for (f, _), sl in chain.knot_slices(P["tables"]).items() if f == "k"]
    assert P[chain.KNOTS][sl].tolist() == [0.0, 1.5, 0.0]
    assert np.count_nonzero(chain.parameter_vector(P)[-chain.knot_count(P["tables"]):]) == 1
    # and the unmoved P is not at that equilibrium (the check can fail)
    assert not verify.check(*moved.state, base, 1e-10).ok


@pytest.mark.parametrize("name, text", [("k@450", "no knot at 450 K .knots: 250, 400, 700"),
                                        ("k[2]@400", "belongs to a material's table"),
                                        ("nu@300", "nu is not tabulated"),
                                        ("k@hot", "not a temperature"),
                                        ("k:steel@400", "no particle of material")])
def test_bad_table_entry_names(name, text):
    from thermoopt.inverse.parameters import parse_free

    with pytest.raises(InvalidScene, match=text) as e:
        parse_free(_k_scene(K_TAB), [name])
    assert "\n" not in str(e.value)


def test_sensitivity_to_one_table_entry_matches_central_differences():
    r = thermoopt.solve(_k_scene(K_TAB), tol=1e-12)
    h = 1e-4
    for knot in (250.0, 400.0):
        def moved(d):
            return thermoopt.solve(_k_scene([[t, v + d if t == knot else v] for t, v in K_TAB]), tol=1e-12)

        for q in ("heat", "force"):
            fd = (getattr(moved(h), q) - getattr(moved(-h), q)) / (2 * h)
            dq = sensitivity(r, q, f"chain.k@{knot:g}")
            assert dq == pytest.approx(fd, rel=1e-5, abs=1e-9 * abs(getattr(r, q)))
    assert sensitivity(r, "heat", "chain.k@400") > 0
    with pytest.raises(InvalidScene, match="no knot at 300 K"):
        sensitivity(r, "heat", "chain.k@300")
    with pytest.raises(InvalidScene, match="table entry is chain.X@T"):
        sensitivity(r, "heat", "load.t_hot@400")


@pytest.mark.parametrize("formulation", ["reduced", "full"])
def test_fit_of_two_table_entries_in_either_formulation(formulation):
    """k@400 and alpha@500 together, by Levenberg-Marquardt (reduced) and by Ipopt over state and
    parameters (full, where the entry's slot is its correction from the scene's value)."""
    from thermoopt import inverse

    truth = _k_scene([[250.0, 12.0], [400.0, 19.0], [700.0, 24.0]])
    r = thermoopt.solve(truth)
    data = {"particle": list(range(1, 7)), "T": [float(x) for x in r.T]}
    fit = inverse.fit(_k_scene(K_TAB), data, ["k@400", "alpha@500"], formulation=formulation)
    assert fit.params["k@400"] == pytest.approx(19.0, rel=1e-6)
    assert fit.params["alpha@500"] == pytest.approx(18e-6, rel=1e-6)
