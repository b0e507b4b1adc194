"""The frozen model and the fast paths that declare what they need."""
import numpy as np
import pytest

import thermoopt
from thermoopt import contacts, fastpaths
from thermoopt.contacts.hertz import Hertz
from thermoopt.model import COLD_WALL, HOT_WALL, chain_model, model_of

BASE = {"chain": {"n": 6, "radius": 1e-3, "material": "SS304"},
        "load": {"strain": 0.02, "t_cold": 300, "t_hot": 700, "h_wall": 1e6}}


def test_chain_model_is_a_frozen_path_graph():
    m = model_of(thermoopt.Scene.from_dict(BASE))
    assert m is chain_model(6, (False, False), "hertz") and m.key == ("chain", 6, (False, False), "hertz")
    assert list(m.edges_i) == [0, 0, 1, 2, 3, 4, 5] and list(m.edges_j) == [COLD_WALL, 1, 2, 3, 4, 5, HOT_WALL]
    assert [v.name for v in m.unknowns] == ["w", "T"] and m.n_p == len(m.scalars) + 5 * 6
    with pytest.raises(AttributeError, match="frozen"):
        m.n = 7
    with pytest.raises(ValueError):
        m.edges_i[0] = 3
    assert [p.name for p in fastpaths.applicable(m)] == ["decoupled", "compiled", "reduced", "fixed_point"]


class GeneralHertz(Hertz):
    """Hertz without the power-law capability: the paths that need it must decline it."""

    name = "hertz-general"
    capabilities = frozenset({contacts.ELASTIC, contacts.INVERTIBLE})
    power = None


class ImplicitHertz(GeneralHertz):
    """Hertz offering neither inverse: only the full system applies."""

    name = "hertz-implicit"
    capabilities = frozenset({contacts.ELASTIC})

    def overlap(self, F, c):
        raise NotImplementedError("no inverse")

    radius_from_force = overlap


@pytest.fixture
def extra_laws(monkeypatch):
    monkeypatch.setitem(contacts.LAWS, GeneralHertz.name, GeneralHertz())
    monkeypatch.setitem(contacts.LAWS, ImplicitHertz.name, ImplicitHertz())


@pytest.mark.parametrize("law, paths", [("hertz-general", ["decoupled", "reduced"]), ("hertz-implicit", [])])
@pytest.mark.parametrize("t_hot", [300.0, 700.0])  # decoupled (dT = 0) and coupled
def test_fast_paths_decline_a_law_without_their_capability(extra_laws, law, paths, t_hot):
    data = {**BASE, "load": {**BASE["load"], "t_hot": t_hot}}
    ref = thermoopt.solve(thermoopt.Scene.from_dict(data))
    scene = thermoopt.Scene.from_dict({**data, "model": {"contact": law}})
    assert [p.name for p in fastpaths.applicable(model_of(scene))] == paths
    got = thermoopt.solve(scene)
    assert got.converged and got.force == pytest.approx(ref.force, rel=1e-9)
    assert got.heat == pytest.approx(ref.heat, rel=1e-9, abs=1e-300)
    np.testing.assert_allclose(got.T, ref.T, rtol=1e-11)
    if "reduced" not in paths:
        assert "newton" in got.method
        with pytest.raises(thermoopt.InvalidScene, match="reduced.*invertible"):
            thermoopt.solve(scene, method="reduced")


def test_sweeps_solve_points_one_by_one_without_the_fixed_point(extra_laws):
    data = {**BASE, "model": {"contact": "hertz-general"}, "sweep": {"load.t_hot": [400.0, 600.0]}}
    rows = thermoopt.sweep(thermoopt.Scene.from_dict(data))
    ref = thermoopt.sweep(thermoopt.Scene.from_dict({**BASE, "sweep": {"load.t_hot": [400.0, 600.0]}}))
    assert list(rows["converged"]) == [True, True]
    np.testing.assert_allclose(rows["force"], ref["force"], rtol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 10, 64])
@pytest.mark.parametrize("material, dT", [("SS304", 300.0), ("PTFE", 100.0), ("Al", -150.0)])
def test_compiled_start_is_the_expansion_start_and_verifies(n, material, dT):
    from thermoopt import chain, compiled, methods
    from thermoopt.solve import scene_parameters

    sc = thermoopt.Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "material": material},
                                    "load": {"strain": 0.02, "t_cold": 400, "t_hot": 400 + dT, "t_ref": 300,
                                             "h_wall": 1e5}})
    P = scene_parameters(sc)
    fn = compiled.compiled(model_of(sc), 1e-12, 50)
    np.testing.assert_allclose(np.asarray(fn.start(chain.parameter_vector(P))).ravel(), methods.start(P),
                               rtol=1e-12, atol=1e-12)
    fast = thermoopt.solve(sc)
    slow = thermoopt.solve(sc, method="reduced")
    assert fast.method == "auto:newton" and fast.force == pytest.approx(slow.force, rel=1e-9)
    np.testing.assert_allclose(fast.T, slow.T, rtol=1e-11)
