"""Cooled and barely loaded packings: where the load path lets go, the solver says ContactLost or solves.

The issue's check: every packing over strain x dT either solves or gives a correct ContactLost. Relaxed
random packings cooled at small strains were where it did not: a rattler judged at t_cold (its largest
radius in a cooled packing) flipped in and out of the contact set; a packing reaching the hot wall by
grazing overlaps only was neither loose nor solvable; a network letting go as a whole was reported as a
failure to follow contacts opening one by one.
"""
from __future__ import annotations

import numpy as np
import pytest

import thermoopt
from thermoopt.errors import ContactLost, ConvergenceError
from thermoopt.packing import network as nw
from thermoopt.packing import solver as sv
from thermoopt.packing.random import random_packing
from thermoopt.packing.scene import PackingScene

from packing_helpers import brute_force_residual

SS304 = "SS304"


def _fcc(load):
    return thermoopt.Scene.from_dict(
        {"packing": {"lattice": "fcc", "cells": [1, 1, 2], "radius": 1e-3, "material": SS304}, "load": load})


@pytest.mark.parametrize("t_hot", [200.0, 400.0])
def test_an_unsolved_sphere_is_judged_at_its_smallest_radius_between_the_wall_temperatures(t_hot):
    model = sv.build_model(_fcc({"strain": 0.002, "t_cold": 300.0, "t_hot": t_hot, "h_wall": 1e6}))
    lo, hi = min(300.0, t_hot), max(300.0, t_hot)
    assert np.all(model.unsolved_temperatures() == lo)  # SS304 expands: smallest at the cooler wall
    assert np.all(model.radius_extreme_temperatures(largest=True) == hi)
    T = np.full(model.n, 250.0)
    active = np.arange(model.n) % 2 == 0
    Tm = sv.mechanical_temperatures(model, T, active)
    assert np.all(Tm[active] == 250.0) and np.all(Tm[~active] == lo)
    # the radius a rattler is given is the smallest any steady temperature gives it
    assert np.all(model.radii(Tm)[~active] <= model.radii(np.full(model.n, hi))[~active])


def test_a_rattler_that_touches_only_at_the_warmer_wall_temperature_passes_completeness():
    # a cooled fcc cell with one sphere left unsolved and moved until it overlaps a neighbour by less than its
    # thermal shrinkage: judged at its smallest radius (t_hot here) it touches nothing, so the contact set is
    # complete; judged at t_cold (the old convention) the same state was incomplete
    from thermoopt.packing.verify import verify_packing

    scene = _fcc({"strain": 0.002, "t_cold": 300.0, "t_hot": 200.0, "h_wall": 1e6})
    r = thermoopt.solve(scene)
    model = sv.build_model(scene)
    x, T = (np.array(v, dtype=float) for v in r.state)
    active = np.ones(model.n, bool)
    k = 0
    active[k] = False
    Tl = sv.mechanical_temperatures(model, T, active)
    ev = nw.evaluate(model, nw.search(model, x, Tl, 2e-4), x, Tl)  # neighbours within 0.2 R
    mine = (ev.cs.i == k) | (ev.cs.j == k)
    shrink = float(model.radii(np.full(model.n, 300.0))[k] - model.radii(Tl)[k])
    # move the sphere so that its largest overlap at its smallest radius is -shrink / 2
    c = int(np.flatnonzero(mine)[np.argmax(ev.gamma[mine])])
    towards = ev.n[c] if ev.cs.i[c] == k else -ev.n[c]
    x[k] -= towards * (ev.gamma[c] + 0.5 * shrink)
    gmin = sv.grazing_overlap(model, 1e-10)
    v = verify_packing(model, x, T, active, 1e-10, gmin)
    assert "not solved" not in v.detail
    Tc = np.where(active, T, 300.0)
    evc = nw.evaluate(model, nw.search(model, x, Tc, 0.0), x, Tc)
    touching = ((evc.cs.i == k) | (evc.cs.j == k)) & (evc.gamma > gmin)
    assert touching.any()  # at t_cold it would overlap: the convention is what decides


def test_a_packing_loose_at_dT_0_that_heating_closes_is_followed_in_strain():
    # 120 relaxed spheres at strain 0.005: the direct solve's minimisation creeps to its budget at 300-500 K,
    # and the dT path cannot start, the packing being loose at dT = 0 (that ContactLost was the answer, for a
    # scene whose heating closes it). The strain path at the scene's temperatures solves it
    p = random_packing(120, 1e-3, spread=0.2, seed=1, method="relax")
    scene = PackingScene.from_packing(p, {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6})
    r = thermoopt.solve(scene)
    assert r.converged and r.force > 0 and r.method.endswith("continuation-strain")
    assert any("loose at dT = 0" in w for w in r.warnings)
    active = np.ones(scene.n, bool)
    active[r.rattlers] = False
    rF, rQ, _ = brute_force_residual(scene, r.x, r.T, active)
    assert rF < 1e-8 and rQ < 1e-8


def test_a_cooled_random_packing_that_lets_go_as_a_whole_is_contact_lost_at_a_located_opening():
    # the stability map's random packing cooled at strain 5e-4: the continuation comes within a fraction of a
    # kelvin of the opening its force extrapolates, and beyond it the minimisation frees every sphere, while
    # the contacts' own extrapolations still saw some joining the walls; that was a ConvergenceError
    p = random_packing(30, 1e-3, spread=0.2, seed=1, method="relax")
    load = {"strain": 0.0005, "t_cold": 300.0, "t_hot": 100.0, "h_wall": 1e6}
    make = lambda t_hot: PackingScene.from_packing(p, {**load, "t_hot": t_hot})  # noqa: E731
    with pytest.raises(ContactLost) as err:
        thermoopt.solve(make(100.0))
    opening = err.value.info["opening"]
    assert opening["load_path_lost"] and opening["parameter"] == "t_hot"
    t_star = opening["value"]
    assert 100.0 < t_star < 300.0
    back = thermoopt.solve(make(t_star + 0.1 * (300.0 - t_star)))
    full = thermoopt.solve(make(300.0))
    assert back.converged and 0 < back.force < 0.1 * full.force


def _stalling(real):
    """A stand-in ``_attempt`` for an fcc cell: below 290 K every solve fails (the direct one at the target
    too) until one from the affine start elsewhere has succeeded, as where a followed equilibrium ends."""
    seen = {"fresh": None}

    def attempt(scene_, model, x, T, opts, order):
        affine = np.array_equal(x, sv.start_state(model)[0])
        if model.t_hot < 290.0 and seen["fresh"] is None:
            if not affine or model.t_hot == 250.0:
                raise ConvergenceError("stand-in: the followed equilibrium ends here", reason="test")
            seen["fresh"] = model.t_hot
        return real(scene_, model, x, T, opts, order)

    return attempt, seen


def test_a_continuation_that_cannot_follow_its_equilibrium_goes_on_from_the_affine_start(monkeypatch):
    # a disordered packing has many equilibria; where the one followed ends (every solve from its predictor
    # fails) but a solve from the affine start succeeds, the path goes on from that one and says so. Stood in
    # for here by an fcc cell whose solves are made to fail below 290 K
    scene = _fcc({"strain": 0.002, "t_cold": 300.0, "t_hot": 250.0, "h_wall": 1e6})
    plain = thermoopt.solve(scene)
    real = sv._attempt
    attempt, seen = _stalling(real)
    monkeypatch.setattr(sv, "_attempt", attempt)
    r = thermoopt.solve(scene)
    assert r.converged and 250.0 < seen["fresh"] < 290.0
    assert any("went on from another one" in w for w in r.warnings)
    assert r.force == pytest.approx(plain.force, rel=1e-8)  # an fcc cell has one equilibrium here
    # with no equilibrium from the affine start either, the path is given up, and the error says that the
    # solve from there let go
    monkeypatch.setattr(sv, "_attempt", _stalling(real)[0])
    monkeypatch.setattr(sv, "_fresh_attempt", lambda *a: (None, ContactLost("stand-in: it lets go")))
    with pytest.raises(ConvergenceError, match="continuation in dT stops") as err:
        thermoopt.solve(scene)
    assert "from the affine start at t_hot" in str(err.value) and "may collapse there" in str(err.value)


def test_a_barely_jammed_packing_that_lets_go_of_its_loaded_minimum_is_contact_lost():
    # 120 relaxed spheres at strain 0.002, dT = 0: the solve let go, the packing at its largest radii (the same
    # here) minimised to a loaded state, the solve let go of that again, and so on for 12 passes ("the contact
    # set did not settle"). A second let-go from the loaded minimum now ends it
    p = random_packing(120, 1e-3, spread=0.2, seed=3, method="relax")
    scene = PackingScene.from_packing(p, {"strain": 0.002, "t_cold": 300.0, "t_hot": 300.0, "h_wall": 1e6})
    with pytest.raises(ContactLost, match="no closed load path"):
        thermoopt.solve(scene, continuation="none")


def test_a_saddle_lattice_between_side_walls_cooled_near_its_opening_is_solved_not_called_loose():
    # frictionless bcc carries load only on saddles; the loose proof must count a loaded saddle as load (leaving
    # it downhill there, tried once, called this lattice loose at 227.6 K, where it carries 0.5 N)
    scene = thermoopt.Scene.from_dict(
        {"packing": {"lattice": "bcc", "cells": [2, 2, 2], "radius": 1e-3, "material": SS304, "sides": "walls"},
         "load": {"strain": 0.002, "t_cold": 300.0, "t_hot": 227.6, "h_wall": 1e6}})
    r = thermoopt.solve(scene)
    assert r.converged and 0 < r.force < 1.0
    assert any(w.startswith("unstable equilibrium") for w in r.warnings)


def test_a_saddle_lattice_cooled_past_where_its_saddles_end_is_contact_lost():
    # the same lattice cooled to 200 K: minimising the energy at the scene's temperatures lets every sphere go,
    # and the loaded states the dT path follows are saddles that end near 227.5 K: no stable state carries
    # load, a verdict (ContactLost) rather than the solver's failure to follow the saddles further. Which of two
    # routes to it a run takes is not fixed (trust-krylov's subproblem, at these saddles in its hard case,
    # starts an inverse iteration from a clock-seeded vector: docs/packings.md, "Run to run"): the path of
    # saddles (run()), or the let-go opening that the path locates (_follow)
    scene = thermoopt.Scene.from_dict(
        {"packing": {"lattice": "bcc", "cells": [2, 2, 2], "radius": 1e-3, "material": SS304, "sides": "walls"},
         "load": {"strain": 0.002, "t_cold": 300.0, "t_hot": 200.0, "h_wall": 1e6}})
    with pytest.raises(thermoopt.ContactLost) as err:
        thermoopt.solve(scene)
    info = err.value.info
    if info.get("unstable_path"):
        assert "no stable loaded equilibrium found" in str(err.value) and "saddles of the energy" in str(err.value)
        stop = float(info["stopped_at"].split("=")[1].split()[0])
    else:
        assert info["opening"]["load_path_lost"] and "lets go as a whole" in str(err.value)
        stop = info["opening"]["value"]
    assert 200.0 < stop < 240.0  # the saddles carry load well below t_cold, and end before the scene's t_hot


def test_a_saddle_path_is_contact_lost_when_the_minimisations_that_end_in_a_failed_line_search_are_not_the_last(
        monkeypatch):
    # the same scene on another machine (CI, OpenBLAS's other kernels): the direct solve at 200 K and the path's
    # last failure beyond 227.52 K ended in failed line searches, not in letting go, and the saddle path was
    # called the solver's failure. Minimisations from the followed saddles let go just before (227.49 K): with
    # the saddles, that is evidence enough that no stable state carries load. The stand-in turns exactly those
    # two let-go verdicts into failed line searches
    real = sv._attempt
    replaced = []

    def attempt(scene_, model, *args):
        try:
            return real(scene_, model, *args)
        except ContactLost:
            if model.t_hot == 200.0 or model.t_hot > 227.5:
                replaced.append(model.t_hot)
                raise ConvergenceError("stand-in: no step lowers the residual", reason="line search") from None
            raise

    monkeypatch.setattr(sv, "_attempt", attempt)
    scene = thermoopt.Scene.from_dict(
        {"packing": {"lattice": "bcc", "cells": [2, 2, 2], "radius": 1e-3, "material": SS304, "sides": "walls"},
         "load": {"strain": 0.002, "t_cold": 300.0, "t_hot": 200.0, "h_wall": 1e6}})
    with pytest.raises(thermoopt.ContactLost, match="no stable loaded equilibrium found: minimising") as err:
        thermoopt.solve(scene)
    assert err.value.info["unstable_path"] and "saddles of the energy" in str(err.value)
    assert 200.0 in replaced  # the direct solve's let-go verdict was hidden: the path's own one decided


def _snapping(real, t_snap):
    """A stand-in ``_attempt`` for an fcc cell that snaps loose below ``t_snap``: every solve there lets every
    sphere go, as minimising a barely jammed packing does once its loaded minimum has ended."""

    def attempt(scene_, model, x, T, opts, order):
        if model.t_hot < t_snap:
            raise ContactLost("stand-in: minimising lets every sphere go", lets_go=True)
        return real(scene_, model, x, T, opts, order)

    return attempt


def test_a_packing_that_snaps_loose_with_load_on_it_is_contact_lost_where_the_path_locates_it(monkeypatch):
    # the followed equilibrium carries most of its load up to where it ends, and minimising from it just beyond
    # frees every sphere (120 relaxed random spheres: 70 N at 259.13 K, nothing from 259.11 K); the path
    # refines its steps below MIN_STEP to bracket the snap, tries the affine start there, and reports a collapse
    scene = _fcc({"strain": 0.005, "t_cold": 300.0, "t_hot": 270.0, "h_wall": 1e6})
    t_snap = 287.3
    fresh = []
    real_fresh = sv._fresh_attempt
    monkeypatch.setattr(sv, "_attempt", _snapping(sv._attempt, t_snap))
    monkeypatch.setattr(sv, "_fresh_attempt", lambda *a: fresh.append(a[1].t_hot) or real_fresh(*a))
    with pytest.raises(ContactLost, match="the packing collapses between") as err:
        thermoopt.solve(scene)
    opening = err.value.info["opening"]
    assert opening["collapse"] and opening["load_path_lost"] and opening["contacts"] == []
    assert opening["value"] < t_snap <= opening["held"]
    assert opening["held"] - opening["value"] <= 2 * 30.0 * sv.COLLAPSE_STEP  # finer than MIN_STEP's 0.47 K
    assert fresh and all(t < t_snap for t in fresh)  # another equilibrium was looked for before the verdict
    assert "of its start" in str(err.value)


def test_a_path_that_stalls_without_letting_go_keeps_its_step_floor(monkeypatch):
    # the finer steps are for a branch that lets go; a stall from ConvergenceErrors alone still stops at MIN_STEP
    scene = _fcc({"strain": 0.002, "t_cold": 300.0, "t_hot": 250.0, "h_wall": 1e6})
    tried, solved = [], []
    real = sv._attempt

    def attempt(scene_, model, x, T, opts, order):
        if model.t_hot < 290.0:
            tried.append(model.t_hot)
            raise ConvergenceError("stand-in: the followed equilibrium ends here", reason="test")
        a = real(scene_, model, x, T, opts, order)
        solved.append(model.t_hot)
        return a

    monkeypatch.setattr(sv, "_attempt", attempt)
    monkeypatch.setattr(sv, "_fresh_attempt", lambda *a: (None, ConvergenceError("stand-in", reason="test")))
    with pytest.raises(ConvergenceError, match="continuation in dT stops"):
        thermoopt.solve(scene)
    last = min(solved)  # the path runs down from 300 K: its last solved state
    assert tried and min(last - t for t in tried if t != 250.0) >= 50.0 * sv.MIN_STEP * (1 - 1e-9)


def test_a_path_that_lets_go_from_far_closes_in_and_goes_on_from_nearer(monkeypatch):
    # failures are not monotone: a solve that lets go from a state far back can hold from a nearer one (120
    # relaxed random spheres: 1.6 K steps failing at 260.9 K with 73 N, where closing in follows the load down
    # to 0.6 N). Stood in for by an fcc cell whose solves below 290 K let go unless started within 0.2 K, less
    # than the path's smallest step (MIN_STEP, 0.22 K on this 14 K path), and fail from the affine start
    scene = _fcc({"strain": 0.005, "t_cold": 300.0, "t_hot": 286.0, "h_wall": 1e6})
    plain = thermoopt.solve(scene)
    real = sv._attempt
    followed = {"t": None}
    failed = []

    def attempt(scene_, model, x, T, opts, order):
        if model.t_hot < 290.0 and (followed["t"] is None or followed["t"] - model.t_hot > 0.2):
            failed.append(model.t_hot)
            raise ContactLost("stand-in: minimising lets every sphere go", lets_go=True)
        a = real(scene_, model, x, T, opts, order)
        followed["t"] = model.t_hot
        return a

    monkeypatch.setattr(sv, "_attempt", attempt)
    monkeypatch.setattr(sv, "_fresh_attempt", lambda *a: (None, ContactLost("stand-in: it lets go")))
    r = thermoopt.solve(scene, continuation="dT")
    assert failed and r.converged
    assert r.force == pytest.approx(plain.force, rel=1e-8)
