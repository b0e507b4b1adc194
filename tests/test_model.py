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


def _steel(n, **load):
    return thermoopt.Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "material": "SS304"},
                                      "load": {"strain": 0.025, "t_cold": 300, "t_hot": 600, "h_wall": 1e7, **load}})


@pytest.mark.parametrize("n", [1, 3, 10, 100])
def test_compiled_contact_state_is_the_numpy_contact_state(n):
    # the verifier judges the compiled path's answer from the contact state the compiled function returns:
    # it must be chain.contact_state of exactly that (w, T), and give the same verdict
    from thermoopt import chain, compiled, methods, verify
    from thermoopt.model import scene_parameters

    sc = _steel(n)
    P = scene_parameters(sc)
    z, it, w, T, c = compiled.compiled(model_of(sc), 1e-12, 50)(chain.parameter_vector(P))
    w_np, T_np = chain.split(z, P)
    np.testing.assert_array_equal(w, w_np)
    np.testing.assert_array_equal(T, T_np)
    ref = chain.contact_state(w, T, P)
    for k in compiled.STATE_FIELDS:
        np.testing.assert_allclose(c[k], ref[k], rtol=1e-13, atol=0, err_msg=k)
    assert set(c["law_constants"]) == set(ref["law_constants"])
    fast, slow = verify.check(w, T, P, 1e-10, contacts=c), verify.check(w, T, P, 1e-10)
    assert fast.status == slow.status == verify.Status.CONVERGED and it >= 0
    assert fast.residual == pytest.approx(slow.residual, rel=1e-3, abs=1e-15)
    assert methods.start(P) == pytest.approx(np.asarray(compiled.compiled(model_of(sc), 1e-12, 50).start(
        chain.parameter_vector(P))).ravel(), rel=1e-12, abs=1e-12)


def test_generated_code_and_the_virtual_machine_give_one_answer(monkeypatch, tmp_path):
    # a structure solved often runs generated C code (built in the background, kept on disk); until then,
    # or without a compiler, the same functions run in CasADi's virtual machine: one verified answer
    from thermoopt import compiled, methods

    monkeypatch.setenv("THERMOOPT_CACHE", str(tmp_path))
    sc = _steel(7, t_hot=500)
    compiled.compiled.cache_clear()
    monkeypatch.setattr(compiled, "_BUILDS", {})
    vm = thermoopt.solve(sc)
    if compiled._compiler() is None:
        pytest.skip("no C compiler")
    assert methods.build_native(sc)
    assert list(tmp_path.glob("native/thermoopt_n7_00_hertz-*.so"))
    native = thermoopt.solve(sc)
    compiled.compiled.cache_clear()
    assert native.method == vm.method == "auto:newton" and native.status == vm.status == "CONVERGED"
    assert native.force == pytest.approx(vm.force, rel=1e-10) and native.heat == pytest.approx(vm.heat, rel=1e-10)
    np.testing.assert_allclose(native.T, vm.T, rtol=1e-12)
    assert abs(native.iterations - vm.iterations) <= 1 and native.warnings == vm.warnings


def test_without_a_compiler_the_virtual_machine_solves(monkeypatch, tmp_path):
    from thermoopt import compiled, methods

    monkeypatch.setenv("THERMOOPT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(compiled.shutil, "which", lambda name: str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(compiled, "_BUILDS", {})
    compiled.compiled.cache_clear()
    sc = _steel(5)
    try:
        assert not methods.build_native(sc)  # the compiler fails: no library, and no second try
        rows = [thermoopt.solve(sc) for _ in range(compiled.NATIVE_AFTER + 2)]
        assert compiled.native(model_of(sc)) is None and compiled._BUILDS[model_of(sc)].failed
    finally:
        compiled.compiled.cache_clear()
    assert all(r.status == "CONVERGED" and r.force == rows[0].force for r in rows)
    assert not list(tmp_path.glob("native/*.so"))


def test_result_quantities_are_computed_on_first_access_and_survive_pickling():
    import pickle

    from thermoopt import chain

    r = thermoopt.solve(_steel(10))
    kept = pickle.loads(pickle.dumps(r))
    want = chain.chain_quantities(*r.state, r.params)
    for k, v in want.items():
        np.testing.assert_allclose(r.quantities[k], v, rtol=1e-13, err_msg=k)
        np.testing.assert_allclose(getattr(kept, k), v, rtol=1e-13, err_msg=k)
    assert r.to_dict()["force"] == pytest.approx(float(want["force"]), rel=1e-13)
