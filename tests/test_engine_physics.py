"""Physical checks: mirror symmetry, energy, the false root, broken load paths."""
import numpy as np
import pytest

import thermoopt
from engine_helpers import INF, scene

MIXED = {"radius": [1e-3, 0.8e-3, 1.2e-3, 1e-3], "materials": ["SS304", "Al", "PTFE", "Al"]}


def mixed(reverse=False, method="auto"):
    radius, mats = MIXED["radius"], MIXED["materials"]
    load = {"strain": 0.02, "t_cold": 300.0, "t_hot": 700.0, "t_ref": 350.0, "h_cold": 1e4, "h_hot": 1e6}
    if reverse:
        radius, mats = radius[::-1], mats[::-1]
        load.update(t_cold=700.0, t_hot=300.0, h_cold=1e6, h_hot=1e4)
    sc = thermoopt.Scene.from_dict({"chain": {"n": 4, "radius": radius, "materials": mats}, "load": load})
    return thermoopt.solve(sc, method=method, tol=1e-12)


@pytest.mark.parametrize("method", ["auto", "newton", "reduced"])
def test_mirror_symmetry(method):
    a, b = mixed(False, method), mixed(True, method)
    assert b.force == pytest.approx(a.force, rel=1e-11)
    assert b.heat == pytest.approx(-a.heat, rel=1e-11)
    assert np.allclose(b.T, a.T[::-1], rtol=1e-12)
    assert np.allclose(b.overlap, a.overlap[::-1], rtol=1e-10)
    L = (1 - 0.02) * 2 * sum(MIXED["radius"])
    assert np.allclose(b.x, L - a.x[::-1], rtol=1e-12)


@pytest.mark.parametrize("material,n", [("SS304", 1), ("Al", 5), ("PTFE", 12)])
def test_force_is_minus_energy_gradient(material, n):
    """At dT = 0, F = -dE/dL with L = (1 - eps) L0: F = (dE/deps) / L0."""
    sc = scene(material, n=n, strain=0.03, dT=0.0)
    r = thermoopt.solve(sc, method="newton", tol=1e-12)
    h = 1e-6
    Ep = thermoopt.solve(sc.replace({"load.strain": 0.03 + h}), method="newton", tol=1e-12).energy
    Em = thermoopt.solve(sc.replace({"load.strain": 0.03 - h}), method="newton", tol=1e-12).energy
    assert (Ep - Em) / (2 * h) / sc.L0 == pytest.approx(r.force, rel=1e-8)


def test_energy_gradient_with_expansion_is_not_the_force():
    """With expansion, minimising energy over T as well would be wrong; the staggered method
    still agrees with Newton, since only positions are minimised at frozen T."""
    sc = scene("PTFE", n=6, strain=0.01, dT=400.0, h=1e5)
    a = thermoopt.solve(sc, method="staggered")
    b = thermoopt.solve(sc, method="newton")
    assert a.force == pytest.approx(b.force, rel=1e-9)


FALSE_ROOT = [("PTFE", 10, 0.01, 300.0, 1e7), ("PTFE", 10, 0.005, 1000.0, 1.0), ("PTFE", 50, 0.02, 500.0, INF)]


@pytest.mark.parametrize("material,n,strain,dT,h", FALSE_ROOT)
def test_cold_start_newton_lands_on_false_root_but_auto_does_not(material, n, strain, dT, h):
    sc = scene(material, n=n, strain=strain, dT=dT, h=h)
    assert sc.alpha[0] * dT / strain > 3
    with pytest.raises(thermoopt.NoEquilibrium) as err:
        thermoopt.solve(sc, method="newton", start="cold", continuation="none")
    assert "open" in str(err.value) or "did not converge" in str(err.value)
    r = thermoopt.solve(sc)
    assert r.converged and np.all(r.overlap > 0)
    from test_engine_independent import shoot

    F, Q, T = shoot(sc)
    assert r.force == pytest.approx(F, rel=1e-9) and r.heat == pytest.approx(Q, rel=1e-9)
    # cold-start Newton with continuation in dT finds the same state, and returns its path
    c = thermoopt.solve(sc, method="newton", start="cold", continuation="dT")
    assert c.force == pytest.approx(F, rel=1e-9)


@pytest.mark.parametrize("method", ["auto", "newton", "reduced", "ipopt", "staggered", "kinsol"])
def test_no_equilibrium_raises_contact_lost(method):
    # cold wall 100 K below t_ref: contraction alpha * 100 = 1.73e-3 exceeds the strain 1e-3
    sc = scene("SS304", n=10, strain=1e-3, dT=0.0, t_cold=300.0, t_ref=400.0)
    with pytest.raises(thermoopt.ContactLost) as err:
        thermoopt.solve(sc, method=method)
    msg = str(err.value)
    assert "falls short by 0.00073" in msg and "strain" in msg
    assert err.value.info["shortfall"] == pytest.approx(17.3e-6 * 100 - 1e-3, rel=1e-9)


def test_no_equilibrium_with_gradient():
    sc = scene("Al", n=8, strain=1e-3, dT=50.0, t_cold=200.0, t_ref=300.0, h=1e5)
    with pytest.raises(thermoopt.ContactLost, match="falls short"):
        thermoopt.solve(sc)


def test_on_failure_return():
    sc = scene("SS304", n=10, strain=1e-3, dT=0.0, t_cold=300.0, t_ref=400.0)
    r = thermoopt.solve(sc, on_failure="return")
    assert not r.converged and "falls short" in r.message
    d = r.to_dict()
    assert d["converged"] is False and d["force"] is None and d["message"]
    assert isinstance(r.error, thermoopt.ContactLost)


def test_convergence_error_names_method_and_reason():
    sc = scene("PTFE", n=10, strain=0.005, dT=1000.0, h=1.0)
    with pytest.raises(thermoopt.ConvergenceError) as err:
        thermoopt.solve(sc, method="newton", start="cold", continuation="none", max_iter=2)
    assert err.value.info["method"] == "newton" and "iterations" in err.value.info
    assert "newton" in str(err.value)


def test_validity_warning_is_one_line_and_configurable():
    r = thermoopt.solve(scene("SS304", strain=0.025))
    valid = lambda r: [w for w in r.warnings if "beyond yield" not in w]  # the yield warning: test_yielding
    assert len(valid(r)) == 1 and "a/R up to 0.16" in valid(r)[0]
    assert not valid(thermoopt.solve(scene("SS304", strain=0.025), validity=0.2))
    assert not valid(thermoopt.solve(scene("SS304", strain=0.005)))


def test_regressions_from_random_scenes():
    """Two scenes found by a random stress run: a huge first step in log F (it overflowed) and a
    singular Jacobian in the fallback Newton (it escaped as an error). Both have no equilibrium:
    the chain settles near a cold wall far below t_ref, and contraction beats the strain."""
    a = thermoopt.Scene.from_dict({'chain': {'n': 5, 'radius': [0.0003579524659484167, 0.002530803036282146, 0.0004669867255086465, 0.0005510783801880165, 0.0029005906351972843], 'materials': ['PTFE']}, 'load': {'strain': 0.0013029233557750339, 't_cold': 239.6536524857587, 't_hot': 625.4036304890477, 't_ref': 300.87923391702606, 'h_cold': 7412604.227813852, 'h_hot': 0.547526387153642}})
    b = thermoopt.Scene.from_dict({'chain': {'n': 3, 'radius': [0.002853613286273575, 0.000622065625939434, 0.00043414423570683444], 'materials': ['PTFE', 'PTFE', 'Al']}, 'load': {'strain': 0.014242181010256587, 't_cold': 208.79840832246134, 't_hot': 288.0197507334929, 't_ref': 292.67375534427526, 'h_cold': 89.0102857991757, 'h_hot': 72.98424441153806}})
    for sc in (a, b):
        with pytest.raises(thermoopt.ContactLost, match="falls short"):
            thermoopt.solve(sc)
