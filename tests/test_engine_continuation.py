"""Continuation in dT and in strain: paths, adaptivity and the step floor."""
import numpy as np
import pytest

import thermoopt
from thermoopt import chain, continuation, methods, verify
from thermoopt.solve import scene_parameters
from engine_helpers import scene


@pytest.mark.parametrize("mode,key", [("dT", "load.t_hot"), ("strain", "load.strain")])
def test_continuation_path(mode, key):
    sc = scene("PTFE", n=10, strain=0.005, dT=600.0, h=1e6)
    direct = thermoopt.solve(sc)
    r = thermoopt.solve(sc, method="newton", start="cold", continuation=mode)
    assert r.method == "newton+continuation"
    assert r.force == pytest.approx(direct.force, rel=1e-9)
    path = r.continuation
    assert path.key == key
    values = np.array(path.values)
    target = sc.t_hot if mode == "dT" else sc.strain
    assert values[-1] == pytest.approx(target, rel=1e-12)
    assert np.all(np.diff(values) > 0) if mode == "dT" else np.all(np.diff(values) < 0)
    assert len(path.force) == len(values) == len(path.states)
    assert path.force[-1] == pytest.approx(direct.force, rel=1e-9)
    assert np.all(np.isfinite(path.heat))
    assert r.to_dict()["continuation"]["key"] == key


def test_steps_grow_on_easy_paths():
    sc = scene("SS304", n=10, strain=0.02, dT=900.0, h=1e7)
    r = thermoopt.solve(sc, method="newton", start="cold", continuation="dT")
    # the cold start does not fail here, so continuation is not needed: no path
    assert r.continuation is None
    P = scene_parameters(sc)
    corrector, sys = methods.corrector_for("newton", sc, 1e-10, 50)
    accept = lambda z, PP: verify.check(*chain.split(z, PP), PP, 1e-10)
    z, path, _ = methods._dT_path(P, corrector, sys, accept)
    steps = np.diff(path.values)
    assert len(steps) <= 4 and steps[-1] >= steps[0] or len(steps) <= 2


def test_step_floor_raises_clear_error():
    sc = scene("SS304", n=4, strain=0.02, dT=300.0)
    P = scene_parameters(sc)
    _, sys = methods.corrector_for("newton", sc, 1e-10, 50)

    def failing(z0, PP):
        return z0 * np.nan, 1

    accept = lambda z, PP: verify.check(*chain.split(z, PP), PP, 1e-10)
    z0 = methods.start(dict(P, t_hot=P["t_cold"]))
    with pytest.raises(thermoopt.ConvergenceError, match="stalled at 300.*step fell below"):
        continuation.follow(sys, failing, accept, P, "t_hot", P["t_cold"], z0, min_step=1e-3)
