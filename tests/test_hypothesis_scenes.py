"""Property: any scene dict, valid or not, either solves to a verified equilibrium or raises ThermooptError.

Each key is drawn from a plausible range most of the time and from bad
values (wrong type, out of range, NaN, inf, a misspelt key) some of the time,
so roughly a third of the scenes are valid. A valid scene must then give a
Result whose numbers are all finite, whose residual, recomputed here from
the state, is within tolerance, whose contacts are all closed, and whose
temperatures lie between the walls'; or a NoEquilibrium with a one-line
reason. Nothing else may escape. (A residual above tol is accepted only
at the chain's double-precision floor, ``chain.residual_floor``, and the
result then says so in a warning.)

The run is derandomised (the same examples every time, so CI is
reproducible); set THERMOOPT_HYPOTHESIS_EXAMPLES=500 to explore afresh.
"""
from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import thermoopt  # noqa: E402
from thermoopt import InvalidScene, NoEquilibrium, Scene, ThermooptError  # noqa: E402
from thermoopt import chain  # noqa: E402

EXPLORE = os.environ.get("THERMOOPT_HYPOTHESIS_EXAMPLES")
SETTINGS = settings(max_examples=int(EXPLORE or 60), deadline=None, derandomize=not EXPLORE,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

BAD = st.one_of(st.text(max_size=4), st.booleans(), st.just(math.nan), st.just(math.inf), st.just(-math.inf),
                st.floats(-1e3, 0.0), st.lists(st.floats(0, 1), max_size=2), st.none())


def log_uniform(lo: float, hi: float):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


def maybe_bad(good, p_bad: int = 25):
    """``good`` most of the time; one time in ``p_bad`` a bad value."""
    # the trigger is a middle value: hypothesis favours the ends of an integer range
    return st.integers(1, p_bad).flatmap(lambda i: BAD if i == p_bad // 2 else good)


INLINE = st.fixed_dictionaries({
    "E": maybe_bad(log_uniform(1e8, 1e12), 60), "nu": maybe_bad(st.floats(-0.5, 0.49), 60),
    "k": maybe_bad(log_uniform(0.05, 500.0), 60),
    "alpha": maybe_bad(st.one_of(st.just(0.0), log_uniform(1e-6, 3e-4)), 60)})
MATERIAL = st.integers(0, 30).flatmap(
    lambda i: st.sampled_from(["SS305", "steel", ""]) if i == 15 else  # unknown names, now and then
    INLINE if i in (5, 10, 20, 25, 30) else st.sampled_from(["SS304", "Al", "PTFE", "aluminium", "teflon", "ss304"]))


@st.composite
def scene_dicts(draw) -> dict:
    n = draw(maybe_bad(st.integers(1, 20), 25))
    size = n if isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 20 else 3
    chain_ = {"n": n}
    base_r = draw(log_uniform(1e-5, 1e-1))
    if draw(st.integers(0, 4)) == 0:
        chain_["radius"] = draw(st.lists(maybe_bad(st.floats(0.5, 2.0).map(lambda f: f * base_r), 100),
                                         min_size=size, max_size=size))
    else:
        chain_["radius"] = draw(maybe_bad(st.just(base_r)))
    if draw(st.integers(0, 3)) == 0:
        chain_["materials"] = draw(st.lists(MATERIAL, min_size=1, max_size=min(3, size)))
    else:
        chain_["material"] = draw(MATERIAL)
    t_cold = draw(st.floats(200.0, 1000.0))
    dT = draw(st.integers(0, 6).flatmap(lambda i: st.just(0.0) if i == 3 else st.floats(-150.0, 1000.0)))
    load = {"strain": draw(maybe_bad(log_uniform(1e-4, 0.3))),
            "t_cold": draw(maybe_bad(st.just(t_cold))),
            "t_hot": draw(maybe_bad(st.just(t_cold + dT)))}
    if draw(st.booleans()):
        load["t_ref"] = draw(maybe_bad(st.floats(200.0, 1200.0)))
    wall = st.one_of(st.just("inf"), log_uniform(1.0, 1e9), st.just(0.0))
    pick = draw(st.integers(0, 3))
    if pick == 1:
        load["h_wall"] = draw(maybe_bad(wall))
    elif pick == 2:
        load["h_cold"], load["h_hot"] = draw(maybe_bad(wall)), draw(maybe_bad(wall))
    data = {"chain": chain_, "load": load}
    if draw(st.booleans()):
        data["solve"] = {"method": draw(maybe_bad(st.sampled_from(["auto", "auto", "reduced", "newton", "kinsol"]),
                                                  30)),
                         "tol": draw(maybe_bad(st.sampled_from([1e-8, 1e-10, 1e-12]), 30))}
    if draw(st.integers(0, 30)) == 15:  # a misspelt key somewhere
        table = draw(st.sampled_from(["chain", "load"]))
        data[table][draw(st.sampled_from(["strian", "radus", "materail", "t_hott", "nn"]))] = 1.0
    return data


def _floats(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _floats(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _floats(v)
    elif isinstance(obj, float):
        yield obj


def check_result(scene: Scene, result) -> None:
    tol = scene.solve_options["tol"]
    d = result.to_dict()
    assert d["converged"] is True
    assert all(math.isfinite(v) for v in _floats(d)), "NaN or inf in a reported answer"
    # the residual recomputed here, from the returned state and fresh parameters; above tol only at
    # the double-precision floor of the chain (chain.residual_floor), and then the result says so
    w, T = result.state
    P = chain.parameters(scene, chain.scales_for(scene))
    # relative to the answer's own force and heat flow (where no heat can flow: uniform temperatures)
    c = chain.contact_state(w, T, P)
    rF, rQ = chain.residual(w, T, P, c=c)
    F_s = np.max(c["F"])
    no_heat = scene.dT == 0 or scene.h_cold == 0 or scene.h_hot == 0
    Q_s = np.max(c["G"]) * np.max(T) if no_heat else np.max(np.abs(c["Q"]))
    res = max(np.max(np.abs(rF)) / F_s, np.max(np.abs(rQ)) / Q_s)
    # two evaluations of one state's residual (here numpy's; a short chain's verdict is judged on the contact
    # state its compiled Newton evaluated) agree to within the state's double-precision floor
    floor = chain.residual_floor(w, T, P, F_s=F_s, Q_s=Q_s)
    assert math.isclose(res, result.residual, rel_tol=1e-6, abs_tol=floor)
    spread = max(np.ptp(c["F"]) / F_s, np.ptp(c["Q"]) / Q_s)
    if max(res, spread) > tol:
        assert max(res, spread) <= min(floor, 1e-6), f"residual {res:.3g} above tol {tol:.3g} and the floor"
        assert any("floor" in w_ for w_ in d["warnings"]), "a residual above tol is not reported"
    assert np.all(np.asarray(d["contacts"]["overlap"]) > 0), "an open contact was reported as an equilibrium"
    assert d["force"] > 0
    lo, hi = min(scene.t_cold, scene.t_hot), max(scene.t_cold, scene.t_hot)
    slack = 1e-8 * max(hi - lo, 1.0)
    assert np.all(np.asarray(d["particles"]["T"]) >= lo - slack) and np.all(np.asarray(d["particles"]["T"]) <= hi + slack)
    # heat runs from hot to cold, up to the residual: each particle's imbalance is at most res * Q_s
    noise = scene.n * max(tol, res) * Q_s
    assert d["heat"] * np.sign(scene.dT) >= -noise, "heat flows from cold to hot"


@SETTINGS
@given(scene_dicts())
def test_random_scene_solves_or_raises_the_projects_error(data):
    try:
        scene = Scene.from_dict(data)
    except InvalidScene as exc:
        event("invalid scene")
        text = str(exc)
        assert text and "\n" not in text and exc.key, text
        return
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            result = thermoopt.solve(scene)
    except NoEquilibrium as exc:
        event(f"no equilibrium: {type(exc).__name__}")
        assert str(exc) and "\n" not in str(exc).strip()
        return
    except ThermooptError as exc:  # any other project error must at least explain itself
        event(f"other project error: {type(exc).__name__}")
        assert str(exc)
        return
    event(f"solved by {result.method}")
    check_result(scene, result)
