"""Load paths: history along a path, checked against an independent plain-Python march; energy; contact loss."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import fsolve

import thermoopt
from thermoopt import ContactLost, InvalidScene, Scene
from thermoopt.materials import LIBRARY

PI = math.pi
# scipy's fsolve says so when the independent march is at the rounding floor (the answers are checked to 1e-8)
pytestmark = pytest.mark.filterwarnings("ignore:.*(good progress|xtol).*:RuntimeWarning")


def scene(law="thornton-ning", path=(), materials=("SS304",), n=6, **load):
    L = dict({"strain": 0.02, "t_cold": 300.0, "t_hot": 300.0}, **load)
    if path:
        L["path"] = [dict(e) for e in path]
    return Scene.from_dict({"chain": {"n": n, "radius": 1e-3, "materials": list(materials)}, "load": L,
                            "model": {"contact": law}})


# ------------------------------------------------------------------ an independent implementation
def _tn(F, E, R, py, G):
    """Overlap and contact radius at force F of a Thornton-Ning contact with largest overlap G (MODEL.md)."""
    gy = (PI * py / (2 * E)) ** 2 * R
    Fy = PI**3 * py**3 * R**2 / (6 * E**2)
    Ge = max(G, gy)
    Fmax = Fy + PI * py * R * (Ge - gy)
    amax = math.sqrt(R * Ge)
    Rp = 4 * E * amax**3 / (3 * Fmax)
    gp = Ge - (3 * Fmax / (4 * E * math.sqrt(Rp))) ** (2 / 3)
    if F >= Fmax:
        g = gy + (F - Fy) / (PI * py * R)
        return g, math.sqrt(R * g)
    g = gp + (3 * F / (4 * E * math.sqrt(Rp))) ** (2 / 3)
    return g, math.sqrt(Rp * (g - gp))


def _contacts(mats, Rref, T, t_ref):
    """Per contact (cold wall first): E*, R*, p_y, k_left, k_right, and whether it is a wall."""
    R = [Rref * (1 + m.alpha * (t - t_ref)) for m, t in zip(mats, T)]
    out = []
    m0 = mats[0]
    out.append((m0.E / (2 * (1 - m0.nu**2)), R[0] / 2, m0.p_y, "wall", m0.k))
    for i in range(len(mats) - 1):
        a, b = mats[i], mats[i + 1]
        E = 1 / ((1 - a.nu**2) / a.E + (1 - b.nu**2) / b.E)
        out.append((E, R[i] * R[i + 1] / (R[i] + R[i + 1]), min(a.p_y, b.p_y), "pair", 2 * a.k * b.k / (a.k + b.k)))
    mN = mats[-1]
    out.append((mN.E / (2 * (1 - mN.nu**2)), R[-1] / 2, mN.p_y, "wall", mN.k))
    return out


def independent(mats, Rref, load, t_ref, H, F0=1.0):
    """(F, Q, overlaps) of the chain at load (strain, t_cold, t_hot) with history H, by the (F, Q) march."""
    eps, tc, th = load
    n = len(mats)
    L0 = 2 * Rref * n

    def march(F, Q):
        T = [tc] * n
        for _ in range(200):  # the radii depend weakly on T: a fixed point on the profile
            cs = _contacts(mats, Rref, T, t_ref)
            ga = [_tn(F, E, R, py, h) for (E, R, py, _, _), h in zip(cs, H)]
            G = [(4 if kind == "wall" else 2) * k * a for (_, _, _, kind, k), (_, a) in zip(cs, ga)]
            T_new = list(tc + np.cumsum([Q / g for g in G[:-1]]))
            if max(abs(x - y) for x, y in zip(T_new, T)) < 1e-13 * max(th - tc, 1):
                T = T_new
                break
            T = T_new
        return T, [g for g, _ in ga], G

    def ends(y):
        F, Q = math.exp(y[0]), y[1]
        T, g, G = march(F, Q)
        need = eps * L0 + 2 * sum(Rref * m.alpha * (t - t_ref) for m, t in zip(mats, T))
        total = g[0] / 2 + sum(g[1:-1]) + g[-1] / 2
        return [(total - need) / (Rref * eps), (G[-1] * (th - T[-1]) - Q) / max(abs(Q), 1e-3)]

    y = fsolve(ends, [math.log(F0), 0.0 if th == tc else 0.01], xtol=1e-14)
    F, Q = math.exp(y[0]), y[1]
    T, g, _ = march(F, Q)
    return F, Q, np.array(g)


def independent_path(mats, Rref, loads, t_ref):
    """Each state solved with the history of the ones before it (no contact turns inside a leg)."""
    H = np.zeros(len(mats) + 1)
    out = []
    for load in loads:
        F, Q, g = independent(mats, Rref, load, t_ref, H)
        H = np.maximum(H, g)
        out.append((F, Q, g))
    return out


PATH = [{"t_hot": 450.0}, {"t_hot": 440.0, "strain": 0.0199}, {"strain": 0.0198}]


@pytest.mark.parametrize("materials", [("SS304",), ("SS304", "Al")])
def test_path_against_the_independent_march(materials):
    s = scene(path=PATH, materials=materials)
    r = thermoopt.solve(s)
    assert r.converged and len(r.path) == len(PATH) and all(e["converged"] for e in r.path)
    mats = [LIBRARY[materials[i % len(materials)]] for i in range(s.n)]
    loads = [(s.strain, s.t_cold, s.t_hot)] + s.path_states()
    ref = independent_path(mats, 1e-3, loads, s.t_ref)
    for e, (F, Q, _) in zip(r.path, ref[1:]):
        assert e["force"] == pytest.approx(F, rel=1e-8) and e["heat"] == pytest.approx(Q, rel=1e-8)
    np.testing.assert_allclose(r.overlap, ref[-1][2], rtol=1e-8)
    # the answer is the last state, at the last entry's load
    assert r.force == pytest.approx(ref[-1][0], rel=1e-8)
    # unloading from a plastic state leaves less force than loading straight there
    direct = thermoopt.solve(scene(materials=materials, strain=0.0198, t_hot=440.0))
    assert r.force < 0.8 * direct.force


def test_refined_path_gives_the_same_answer():
    coarse = thermoopt.solve(scene(path=PATH))
    fine = []
    state = {"strain": 0.02, "t_cold": 300.0, "t_hot": 300.0}
    for entry in PATH:
        new = dict(state, **entry)
        for k in range(1, 11):
            fine.append({key: state[key] + k / 10 * (new[key] - state[key]) for key in new if new[key] != state[key]}
                        or dict(entry))
        state = new
    r = thermoopt.solve(scene(path=fine))
    assert len(r.path) == 10 * len(PATH)
    assert r.force == pytest.approx(coarse.force, rel=1e-9) and r.heat == pytest.approx(coarse.heat, rel=1e-9)
    np.testing.assert_allclose(r.overlap, coarse.overlap, rtol=1e-9)
    for k, e in enumerate(coarse.path):
        assert r.path[10 * k + 9]["force"] == pytest.approx(e["force"], rel=1e-9)


def test_hertz_path_does_not_change_the_answer():
    r = thermoopt.solve(scene("hertz", path=PATH))
    direct = thermoopt.solve(scene("hertz", strain=0.0198, t_hot=440.0))
    assert r.force == pytest.approx(direct.force, rel=1e-10) and r.heat == pytest.approx(direct.heat, rel=1e-10)
    assert [e["dissipated"] for e in r.path] == [0.0] * len(PATH)
    # and the plastic law without a path: the load from the reference state alone
    assert thermoopt.solve(scene()).path == []


def _loop(law, lo=0.01, hi=0.011, k=40):
    up = [{"strain": lo + (hi - lo) * i / k} for i in range(k + 1)]
    return thermoopt.solve(scene(law, path=up + up[-2::-1], materials=("Al",), strain=lo, n=3))


def test_closed_elastic_path_dissipates_nothing():
    r = _loop("hertz")
    F = np.array([e["force"] for e in r.path])
    eps = np.array([e["strain"] for e in r.path])
    L0 = 6e-3
    work = np.trapezoid(F, L0 * eps) if hasattr(np, "trapezoid") else np.trapz(F, L0 * eps)
    k = len(F) // 2
    np.testing.assert_allclose(F[k + 1:], F[:k][::-1], rtol=1e-9)  # unloading retraces loading
    assert abs(work) < 1e-9 * float(np.max(F) * L0 * 0.001)


def test_plastic_loop_dissipates_the_area_of_the_loop():
    r = _loop("thornton-ning")
    F = np.array([e["force"] for e in r.path])
    eps = np.array([e["strain"] for e in r.path])
    L0 = 6e-3
    work = float(np.trapezoid(F, L0 * eps) if hasattr(np, "trapezoid") else np.trapz(F, L0 * eps))
    first, last = r.path[0], r.path[-1]
    D = last["dissipated"] - first["dissipated"]
    dE = last["energy"] - first["energy"]
    assert D > 0 and work > 0
    # the wall's net work is the area between loading and unloading; it went into plastic work and
    # (the loop ends below its starting force) less stored elastic energy
    assert work == pytest.approx(D + dE, rel=1e-4)
    assert last["force"] < 0.99 * first["force"]


def test_heating_and_cooling_back_opens_a_plastic_chain(tmp_path):
    s = scene(path=[{"t_hot": 600.0}, {"t_hot": 300.0}], strain=0.01)
    with pytest.raises(ContactLost) as exc:
        thermoopt.solve(s)
    text = str(exc.value)
    assert "path entry 2" in text and "t_hot" in text and "contact" in text and "\n" not in text
    r = thermoopt.solve(s, on_failure="return")
    assert not r.converged and [e["converged"] for e in r.path] == [True, False]
    assert r.path[0]["force"] > 0
    w, T = r.state  # the last state reached, before the chain came loose
    from thermoopt import chain as chain_model

    last = chain_model.chain_quantities(w, T, r.params)
    assert 0 < last["force"] < r.path[0]["force"] and r.params["t_hot"] < 600.0
    # the elastic law comes back to where it started
    h = thermoopt.solve(scene("hertz", path=[{"t_hot": 600.0}, {"t_hot": 300.0}], strain=0.01))
    assert h.force == pytest.approx(thermoopt.solve(scene("hertz", strain=0.01)).force, rel=1e-10)
    # from the command line: exit 3, one line on stderr
    f = tmp_path / "cycle.toml"
    f.write_text('[chain]\nn = 6\nradius = 1e-3\nmaterial = "SS304"\n[model]\ncontact = "thornton-ning"\n'
                 '[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 300.0\npath = [{ t_hot = 600.0 }, { t_hot = 300.0 }]\n')
    p = subprocess.run([sys.executable, "-m", "thermoopt", "solve", str(f), "--json"], capture_output=True, text=True)
    assert p.returncode == 3 and "path entry 2" in p.stderr
    f.write_text(f.read_text().replace("{ t_hot = 300.0 }", "{ t_hot = 580.0 }"))
    p = subprocess.run([sys.executable, "-m", "thermoopt", "solve", str(f), "--json"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert [sorted(e)[:3] for e in out["path"]] and len(out["path"]) == 2
    assert {"force", "heat", "converged"} <= set(out["path"][0])


def test_bad_path_entries_are_one_line_errors():
    for bad, key in ([{"t_hto": 900.0}], "t_hto"), ([{"strain": 1.5}], "strain"), ([5], "load.path"), \
                    ({"t_hot": 900.0}, "load.path"), ([{"t_hot": -3.0}], "t_hot"):
        with pytest.raises(InvalidScene, match=key) as exc:
            scene(path=()).replace({"load.path": bad})
        assert "\n" not in str(exc.value)
    with pytest.raises(InvalidScene, match="did you mean 't_hot'"):
        scene(path=[{"t_hto": 900.0}])


def test_a_turn_inside_a_step_is_located_and_cut(monkeypatch):
    """A contact whose overlap peaks inside a leg: the step is cut at the peak, and gamma_max is the peak.

    Chains with straight legs turn at the corners of a path; the interior case is checked here on
    states whose overlaps follow a known function of the leg fraction (frozen history does not matter).
    """
    from thermoopt import paths

    s = scene(n=2)
    P = thermoopt.solve.__globals__["scene_parameters"](s)
    follower = paths._Follower(s, P, dict(s.solve_options))
    real = follower.solve_at(paths.KEYS and (0.02, 300.0, 300.0), 1.0, None)
    g0 = real.gamma.copy()
    peak_at = 0.3141
    bump = lambda lam: g0 * (1 + 0.05 * (1 - ((lam - peak_at) / 0.7) ** 2))  # contact overlaps peak at peak_at
    calls = []

    def fake_solve_at(load, lam, guess, direct=False):
        calls.append(lam)
        st = paths._State(lam, real.P, real.attempt, real.verdict, dict(real.c, gamma=bump(lam)))
        return st

    monkeypatch.setattr(follower, "solve_at", fake_solve_at)
    follower.accept(paths._State(0.0, real.P, real.attempt, real.verdict, dict(real.c, gamma=bump(0.0))))
    follower.leg(1, (0.02, 300.0, 300.0), (0.02, 300.0, 300.0))
    H = follower.history["gamma_max"]
    np.testing.assert_allclose(H, bump(peak_at), rtol=1e-11)  # the peak, not the end value
    assert follower.entries[-1].turns >= 1 and follower.entries[-1].steps >= 2
    assert min(abs(c - peak_at) for c in calls) < paths.TURN_TOL


def test_sweep_and_summary_under_the_plastic_law(tmp_path):
    """The batch fast path declines the plastic law (by its capabilities); every row is solved one by one."""
    f = tmp_path / "tn.toml"
    f.write_text('[chain]\nn = 4\nradius = 1e-3\nmaterial = "Al"\n[model]\ncontact = "thornton-ning"\n'
                 '[load]\nstrain = 0.01\nt_cold = 300.0\nt_hot = 400.0\n[sweep]\n"load.strain" = [0.01, 0.02]\n')
    out = tmp_path / "r.csv"
    p = subprocess.run([sys.executable, "-m", "thermoopt", "sweep", str(f), "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    import csv

    rows = list(csv.DictReader(open(out)))
    for row, eps in zip(rows, (0.01, 0.02)):
        direct = thermoopt.solve(Scene.from_toml(f).without_sweep().replace({"load.strain": eps}))
        assert row["converged"].lower() == "true"
        assert float(row["force"]) == pytest.approx(direct.force, rel=1e-9)
    r = thermoopt.solve(scene(path=PATH))
    assert "path entry" in r.summary() and len(r.summary().splitlines()) > len(PATH)


def test_a_path_beyond_the_validity_range_says_so_in_one_line():
    r = thermoopt.solve(scene(path=[{"strain": 0.03}, {"strain": 0.0295}], materials=("Al",)))
    lines = [w for w in r.warnings if "load path leaves" in w]
    assert len(lines) == 1 and "path entry 1" in lines[0] and "\n" not in lines[0]
    assert r.path[0]["a_over_R"] > 0.1


def test_reference_hotter_than_the_walls():
    """t_ref above the walls: the chain contracts while it is compressed from the reference state.

    Along the proportional load both grow together, so the state is the virgin loading at the end.
    """
    s = scene(path=(), t_ref=400.0, strain=0.02, materials=("Al",))
    r = thermoopt.solve(s)
    # the state is the virgin loading at the final load: one solve with zero history
    mats = [LIBRARY["Al"]] * s.n
    F, Q, g = independent(mats, 1e-3, (0.02, 300.0, 300.0), 400.0, np.zeros(s.n + 1), F0=1.3 * r.force)
    assert r.force == pytest.approx(F, rel=1e-8)
    # and a load that stays loose is a contact loss at the load itself
    with pytest.raises(ContactLost):
        thermoopt.solve(scene(t_ref=400.0, strain=0.001, materials=("Al",)))


def test_a_table_scene_that_comes_loose_on_a_plastic_path_is_contact_lost(tmp_path):
    """SS304 with its handbook tables, heated and cooled back: the chain opens on the way back. That is a
    ContactLost at the step where it happens (entry, load, contact), exit 3, the states so far kept."""
    data = {"chain": {"n": 3, "radius": 1e-3, "material": "SS304"},
            "load": {"strain": 0.002, "t_cold": 300.0, "t_hot": 300.0, "h_wall": 1e6,
                     "path": [{"t_hot": 500.0}, {"t_hot": 300.0}]},
            "model": {"contact": "thornton-ning", "properties": "temperature"}}
    s = Scene.from_dict(data)
    with pytest.raises(ContactLost) as exc:
        thermoopt.solve(s)
    text = str(exc.value)
    assert "path entry 2" in text and "t_hot = " in text and "contact 2-3 is the first to open" in text
    assert "\n" not in text and exc.value.info["contact"] == 2
    lam = exc.value.info["lam"]  # where on the leg: the last state solved, shortly before the loss
    assert 0 < lam < 0.2
    r = thermoopt.solve(s, on_failure="return")
    assert not r.converged and [e["converged"] for e in r.path] == [True, False]
    w, T = r.state
    from thermoopt import chain as chain_model

    last = chain_model.chain_quantities(w, T, r.params)
    assert 0 < last["force"] < 0.05 * r.path[0]["force"]  # the last state is nearly loose
    assert r.params["t_hot"] == pytest.approx(500.0 - 200.0 * lam)
    f = tmp_path / "cycle.toml"
    f.write_text('[chain]\nn = 3\nradius = 1e-3\nmaterial = "SS304"\n[model]\ncontact = "thornton-ning"\n'
                 'properties = "temperature"\n[load]\nstrain = 0.002\nt_cold = 300.0\nt_hot = 300.0\nh_wall = 1e6\n'
                 'path = [{ t_hot = 500.0 }, { t_hot = 300.0 }]\n')
    p = subprocess.run([sys.executable, "-m", "thermoopt", "solve", str(f)], capture_output=True, text=True)
    assert p.returncode == 3 and "contact lost on path entry 2" in p.stderr and "Traceback" not in p.stderr
