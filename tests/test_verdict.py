"""The one verifier and the existence threshold: regression tests of issue 13 (items 1-3, 14) and a
seeded stress test near contact loss, every answer checked by a residual written here from MODEL.md."""
from __future__ import annotations

import math

import numpy as np
import pytest

import thermoopt
from thermoopt import existence, verify
from thermoopt.errors import ContactLost, ConvergenceError, InvalidScene
from thermoopt.solve import scene_parameters
from thermoopt.verify import Status


# ------------------------------------------------------------------ an independent residual (MODEL.md)
def model_residual(scene, result) -> tuple[float, float]:
    """(residual, spread) of a result relative to its own max F and max |Q|, from MODEL.md's laws.

    Overlaps are written as thermal growth + affine strain + jumps of w (docs/engine.md), so that the
    check itself keeps the precision of the state.
    """
    w, T = (np.asarray(v, float) for v in result.state)
    R0, E, nu, k, al = (np.asarray(getattr(scene, f), float) for f in ("radius", "E", "nu", "k", "alpha"))
    eps, t_ref = scene.strain, scene.t_ref
    th = R0 * al * (T - t_ref)
    R = R0 + th
    g_pair = th[:-1] + th[1:] + eps * (R0[:-1] + R0[1:]) + w[1:] - w[:-1]
    g_w1, g_w2 = 2 * (th[0] + eps * R0[0] + w[0]), 2 * (th[-1] + eps * R0[-1] - w[-1])
    Rs = 1 / (1 / R[:-1] + 1 / R[1:])
    Es = 1 / ((1 - nu[:-1] ** 2) / E[:-1] + (1 - nu[1:] ** 2) / E[1:])
    Eg = E / (2 * (1 - nu ** 2))
    hertz = lambda Es_, Rs_, g: 4 / 3 * Es_ * np.sqrt(Rs_) * np.maximum(g, 0) ** 1.5
    F = np.concatenate(([hertz(Eg[0], R[0] / 2, g_w1)], hertz(Es, Rs, g_pair), [hertz(Eg[-1], R[-1] / 2, g_w2)]))
    a_pair = np.sqrt(np.maximum(g_pair, 0) * Rs)
    kp = 2 * k[:-1] * k[1:] / (k[:-1] + k[1:])
    Q_pair = 2 * a_pair * kp * (T[1:] - T[:-1])

    def wall(Tm, Tw, g, Rm, km, h):
        a = math.sqrt(max(g, 0) * Rm / 2)
        Tws = Tw if math.isinf(h) else (4 * km * Tm + h * math.pi * a * Tw) / (4 * km + h * math.pi * a)
        return 4 * km * a * (Tm - Tws)

    Q = np.concatenate(([wall(T[0], scene.t_cold, g_w1, R[0], k[0], scene.h_cold)], Q_pair,
                        [-wall(T[-1], scene.t_hot, g_w2, R[-1], k[-1], scene.h_hot)]))
    rF, rQ = F[:-1] - F[1:], Q[1:] - Q[:-1]
    F_s, Q_s = F.max(), np.abs(Q).max()
    assert min(g_w1, g_w2, g_pair.min()) > 0, "an open contact reported as an equilibrium"
    res = max(np.abs(rF).max() / F_s, np.abs(rQ).max() / Q_s)
    return res, max(np.ptp(F) / F_s, np.ptp(Q) / Q_s)


def chain_scene(strain, n=10, material="SS304", t_cold=300.0, t_hot=800.0, t_ref=800.0, h=1e7, **chain):
    spec = {"materials": material} if isinstance(material, list) else {"material": material}
    return thermoopt.Scene.from_dict({"chain": {"n": n, "radius": chain.pop("radius", 1e-3), **spec, **chain},
                                      "load": {"strain": strain, "t_cold": t_cold, "t_hot": t_hot, "t_ref": t_ref,
                                               "h_wall": h}})


#: The issue's cooled SS304 chain: its threshold is the fold of strain(F), below the F -> 0 limit 0.00432484.
FOLD = 0.0043216402978


# ------------------------------------------------------------------ item 1: accept relative to the answer
def test_mixed_chain_near_contact_loss_is_not_reported_with_a_wrong_force():
    """Was: converged with F ~ 1e-16 N and contact forces differing by 90-130 %."""
    sc = chain_scene(0.05226, n=60, material=["PTFE", "Al", "SS304"], radius=2.0528e-4, t_cold=605.58,
                     t_hot=1551.58, t_ref=1168.23, h=26.67)
    r = thermoopt.solve(sc, on_failure="return")
    if r.converged:
        assert max(model_residual(sc, r)) <= 1e-6
    else:
        assert r.status == "NO_EQUILIBRIUM" and r.error.info["threshold"] > sc.strain


def test_scipy_near_contact_loss_returns_the_equilibrium_or_nothing():
    """Was: --method scipy returned F = 1.185e-5 N with a contact-force spread of 1.8e-4 of F."""
    sc = chain_scene(0.00432164505)
    for method in ("scipy", "auto"):
        r = thermoopt.solve(sc, method=method)
        assert r.force == pytest.approx(8.007e-6, rel=2e-4)
        assert max(model_residual(sc, r)) <= 1e-8
        assert r.status in ("CONVERGED", "AT_FLOOR") and r.to_dict()["status"] == r.status


def test_verdict_is_relative_to_the_states_own_force():
    sc = chain_scene(0.00432164505)
    r = thermoopt.solve(sc)
    P = scene_parameters(sc)
    w, T = r.state
    v = verify.check(w, T, P, 1e-10)
    assert v.ok and v.force_scale == pytest.approx(r.force, rel=1e-6) and v.force_scale < 1e-6 * P["F_s"]
    # the same state with one displacement moved by 1e-4 of an overlap: tiny on the pre-solve scale
    w2 = w.copy()
    w2[4] += 1e-4 * r.overlap[5]
    v2 = verify.check(w2, T, P, 1e-10)
    assert v2.status in (Status.RESIDUAL, Status.SPREAD) and not v2.ok and "own force" in v2.reason


def test_tiny_dT_is_not_accepted_with_a_percent_heat_spread():
    """Was: dT = 1e-10 K gave a 0.8 % spread of contact heats reported as converged."""
    sc = chain_scene(0.01, t_cold=300.0, t_hot=300.0 + 1e-10, t_ref=300.0)
    with pytest.raises(ConvergenceError, match="double precision does not resolve") as err:
        thermoopt.solve(sc)
    assert err.value.info["status"] == "IMPRECISE"
    ok = thermoopt.solve(chain_scene(0.01, t_cold=300.0, t_hot=301.0, t_ref=300.0))
    assert max(model_residual(ok.scene, ok)) <= 1e-9


def test_no_heat_scenes_are_judged_by_uniform_temperatures():
    for kw in ({"t_hot": 300.0}, {"h": 0.0}):
        sc = chain_scene(0.01, t_cold=300.0, t_ref=300.0, **{"t_hot": 600.0, **kw}) if "h" not in kw else None
        if sc is None:
            sc = thermoopt.Scene.from_dict({"chain": {"n": 5, "radius": 1e-3, "material": "SS304"},
                                            "load": {"strain": 0.01, "t_cold": 300.0, "t_hot": 600.0,
                                                     "h_cold": 0.0, "h_hot": 1e7}})
        r = thermoopt.solve(sc, method="newton")
        assert r.converged and r.status in ("CONVERGED", "AT_FLOOR")


# ------------------------------------------------------------------ item 2: the fold is the threshold
def test_equilibria_exist_down_to_the_fold():
    """Was: exit 3 at strain 0.0043216420, 'contact needs strain > 0.00432484'."""
    r = thermoopt.solve(chain_scene(0.0043216420))
    assert max(model_residual(r.scene, r)) <= 1e-7
    eps_min, F_min, _ = existence.threshold(scene_parameters(r.scene))
    assert eps_min == pytest.approx(FOLD, abs=1e-12) and r.force > F_min  # the stable branch
    with pytest.raises(ContactLost, match=r"contact needs strain > 0\.004321640(29|30)") as err:
        thermoopt.solve(chain_scene(FOLD * (1 - 1e-8)))
    assert err.value.info["shortfall"] == pytest.approx(FOLD * 1e-8, rel=1e-2)
    # just above the fold: the stable branch, reached by the default method
    above = thermoopt.solve(chain_scene(FOLD * (1 + 1e-8)))
    assert above.force > F_min and max(model_residual(above.scene, above)) <= 1e-6


def test_perfect_walls_have_no_fold():
    P = scene_parameters(chain_scene(0.004, h=math.inf))
    eps_min, _, T = existence.threshold(P)
    # T does not depend on F with perfect walls: the threshold is the isothermal-ratio limit F -> 0
    s0, _ = existence.strain_at_force(1e-30, P, T)
    assert eps_min == pytest.approx(s0, rel=1e-12)


# ------------------------------------------------------------------ item 3: no unbounded floor
@pytest.mark.parametrize("k", [1e20, 1e200])
def test_absurd_conductivity_is_refused_up_front(k):
    """Was: accepted with 'residual 3.41 at the floor 767' and Q 42 % too high (k = 1e200: NaN)."""
    with pytest.raises(InvalidScene, match=r"chain\.k = .* allowed: 0 < k <= 100000") as err:
        chain_scene(0.5, t_cold=300.0, t_hot=600.0, t_ref=300.0, k=k)
    assert err.value.key == "chain.k"


def test_high_conductivity_approaches_the_wall_limit():
    # walls limit the heat as k -> inf (2374.57 W here): up to the bound, Q rises towards it, verified
    heats = []
    for k in (1e3, 1e4, 1e5):
        r = thermoopt.solve(chain_scene(0.5, t_cold=300.0, t_hot=600.0, t_ref=300.0, k=k))
        assert max(model_residual(r.scene, r)) <= 1e-6
        heats.append(r.heat)
    assert heats[0] < heats[1] < heats[2] < 2374.57


def test_a_floor_above_the_limit_is_never_accepted():
    sc = chain_scene(0.01, t_cold=300.0, t_hot=300.0 + 1e-10, t_ref=300.0)
    P = scene_parameters(sc)
    F, Q, T = thermoopt.reduced.decoupled(dict(P, t_hot=P["t_cold"]))
    w = thermoopt.reduced.state_from_force(F, T, P)
    v = verify.check(w, np.linspace(300.0, 300.0 + 1e-10, sc.n), P, 1e-10)
    assert not v.ok


# ------------------------------------------------------------------ the stress test near contact loss
def _config(rng):
    mats = ["SS304", "Al", "PTFE"]
    n = int(rng.integers(3, 13))
    material = list(rng.choice(mats, size=int(rng.integers(2, 4)))) if rng.random() < 0.5 else str(rng.choice(mats))
    t_a = float(rng.uniform(250.0, 400.0))
    t_b = t_a + float(rng.uniform(50.0, 400.0))
    heated = rng.random() < 0.5
    t_cold, t_hot = (t_a, t_b) if heated else (t_b, t_a)  # cooled: the hot wall is the colder one
    t_ref = max(t_a, t_b) + float(rng.uniform(0.0, 200.0))  # above the chain: contact needs strain
    h = math.inf if rng.random() < 0.3 else float(10 ** rng.uniform(4, 8))
    return dict(n=n, material=material, t_cold=t_cold, t_hot=t_hot, t_ref=t_ref, h=h,
                radius=float(10 ** rng.uniform(-3.5, -2.5)))


def assert_answer(r) -> None:
    """Within tol where CONVERGED; at the floor at most FLOOR_LIMIT, and then the result says so."""
    bound = 1e-8 if r.status == "CONVERGED" else verify.FLOOR_LIMIT
    assert max(model_residual(r.scene, r)) <= bound, r.scene.describe()
    assert r.status == "CONVERGED" or any("floor" in w_ for w_ in r.warnings)


def test_seeded_stress_near_contact_loss():
    rng = np.random.default_rng(13)
    seen = {"converged": 0, "none": 0, "failed": 0}
    for _ in range(14):
        cfg = _config(rng)
        try:
            base = chain_scene(0.01, **cfg)
        except InvalidScene:
            continue
        eps_min = float(existence.threshold(scene_parameters(base))[0])
        if not 0 < eps_min < 0.5:
            continue
        neighbour = thermoopt.solve(chain_scene(eps_min * (1 + 2e-3), **cfg))  # must exist, well above
        assert_answer(neighbour)
        for u in rng.uniform(-1e-3, 1e-3, 3):
            sc = chain_scene(eps_min * (1 + u), **cfg)
            r = thermoopt.solve(sc, on_failure="return")
            if r.converged:
                seen["converged"] += 1
                assert u > 0, f"an equilibrium below the threshold {eps_min:.10g}: {cfg}"
                assert_answer(r)
            elif r.status == "NO_EQUILIBRIUM":
                seen["none"] += 1
                assert u < 0, f"no equilibrium reported above the threshold: {cfg}, {r.message}"
                # continuation from the converged neighbour, stepping the strain down, finds nothing here
                prev = neighbour
                for rel in (1e-3, 1e-4, 1e-5, 1e-6):
                    if rel < abs(u):
                        break
                    step = thermoopt.solve(chain_scene(eps_min * (1 + rel), **cfg), guess=prev, on_failure="return")
                    prev = step if step.converged else prev
                last = thermoopt.solve(sc, guess=prev, method="newton", continuation="none", on_failure="return")
                assert not last.converged, cfg
            else:
                seen["failed"] += 1
                assert r.status in ("IMPRECISE", "FAILED", "RESIDUAL", "SPREAD"), r.status
    assert seen["converged"] >= 5 and seen["none"] >= 5, seen
    assert seen["failed"] <= 0.2 * sum(seen.values()), seen  # honest failures (precision), never wrong answers


# ------------------------------------------------------------------ item 7: the batched existence test
def test_sweep_decides_no_equilibrium_in_the_batch_as_a_single_solve_does(monkeypatch):
    """Was: every point without equilibrium went to the per-point fallback (~30 ms each)."""
    from thermoopt.sweeps import chunk, sweep

    retried = []
    original = chunk._solve_alone
    monkeypatch.setattr(chunk, "_solve_alone", lambda plan, flat, j, out, one: (retried.append(flat),
                                                                                 original(plan, flat, j, out, one)))
    strains = [0.002, FOLD * (1 - 1e-6), FOLD * (1 - 1e-9), FOLD * (1 + 1e-6), 0.005]
    rows = sweep(chain_scene(0.004), {"load.strain": strains, "load.t_hot": [800.0, 700.0]}, threads=1)
    table = {(float(a), float(b)): (bool(c), str(m)) for a, b, c, m in
             zip(rows["load.strain"], rows["load.t_hot"], rows["converged"], rows["message"])}
    for (e, t_hot), (ok, msg) in table.items():
        single = thermoopt.solve(chain_scene(e, t_hot=t_hot), on_failure="return")
        assert ok == single.converged, (e, t_hot)
        if not ok:
            assert msg == single.message and single.status == "NO_EQUILIBRIUM"
    assert sum(not ok for ok, _ in table.values()) >= 4
    assert all(bool(rows["converged"][j]) for j in retried)  # no-equilibrium rows: decided in the batch


def test_open_contact_maps_to_contact_lost_without_reading_the_reason(monkeypatch):
    from thermoopt import methods

    sc = chain_scene(0.01, t_cold=300.0, t_hot=600.0, t_ref=300.0)
    r = thermoopt.solve(sc)
    w, T = r.state
    w_open = w.copy()
    w_open[-1] += 2 * r.overlap[-1]  # pull the last sphere off the hot wall
    monkeypatch.setattr(methods, "run", lambda *a, **k: methods.Attempt(w_open, T, 1, "full", "stub"))
    monkeypatch.setattr(methods, "quiet", lambda *a, **k: None)  # the compiled path before run: declined
    with pytest.raises(ContactLost) as err:
        thermoopt.solve(sc)
    assert err.value.info["status"] == "CONTACT_OPEN" and err.value.info["contact"] == sc.n
    v = verify.check(w_open, T, scene_parameters(sc), 1e-10)
    assert v.status == Status.CONTACT_OPEN and v.worst == sc.n and "is open" in v.reason
    nan = verify.check(w * np.nan, T, scene_parameters(sc), 1e-10)
    assert nan.status == Status.NOT_FINITE and not nan.ok


# ------------------------------------------------------------------ one scene and a batch: one verdict
@pytest.mark.parametrize("tol", [1e-10, 1e-300])
def test_one_scene_verdict_is_the_batch_verdict(tol):
    """The single-scene verdict (judged on Python numbers) equals the batched one field by field, for
    every status a state can get (tol = 1e-300 sends the solved state to the double-precision floor)."""
    from thermoopt import chain

    sc = chain_scene(0.01, t_cold=300.0, t_hot=600.0, t_ref=300.0)
    r = thermoopt.solve(sc)
    P = scene_parameters(sc)
    w, T = r.state
    bad_F = w.copy()
    bad_F[2] = math.nan
    states = [(w, T), (w * (1 + 1e-6), T), (w, T + 1e-3), (w + 0.1, T), (bad_F, T), (w, T * 0 + 300.0)]
    W, TT = np.stack([s[0] for s in states], axis=1), np.stack([s[1] for s in states], axis=1)
    Pb = {k: (np.full(len(states), v) if k in chain.SCALARS and np.ndim(v) == 0 and math.isfinite(v) else
              (np.asarray(v)[:, None] if k in chain.ARRAYS else v)) for k, v in P.items() if k != "_materials"}
    batch = verify.check(W, TT, Pb, tol)
    seen = set()
    for j, (wj, Tj) in enumerate(states):
        one, col = verify.check(wj, Tj, P, tol), batch.at(j)
        seen.add(one.status)
        assert one.status == col.status and one.worst == col.worst, j
        if one.status != Status.NOT_FINITE:  # (a NaN state alone: "the solver returned NaN", no contacts)
            assert one.reason == col.reason, j
        for f in ("residual", "spread", "floor", "force_scale", "heat_scale", "overlap"):
            a, b = getattr(one, f), getattr(col, f)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12), (j, f)
    assert {Status.NOT_FINITE, Status.CONTACT_OPEN} <= seen
    assert (Status.CONVERGED if tol > 1e-100 else Status.AT_FLOOR) in seen


def test_the_compiled_answer_is_judged_from_its_own_contact_state():
    """A short chain's answer comes with the contact state the compiled function computed at it; the verdict
    on it is the verdict the verifier reaches from the state alone."""
    sc = chain_scene(0.01, n=8, t_cold=300.0, t_hot=500.0, t_ref=300.0)
    r = thermoopt.solve(sc)
    assert r.method == "auto:newton" and r.status == "CONVERGED"
    v = verify.check(*r.state, scene_parameters(sc), 1e-10)
    assert v.status == Status.CONVERGED and r.residual == pytest.approx(v.residual, rel=1e-3, abs=1e-15)
    assert max(model_residual(sc, r)) <= 1e-10
