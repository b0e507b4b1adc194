"""Load paths of packings: the ``[load] path`` entries, and the load history of a law that has one.

A scene is loaded from its reference state (strain 0, every temperature
t_ref) to its ``[load]`` and then along each ``path`` entry in order
(INTERFACE.md, "Contact laws, yield and load paths"); the answer is the last
state. Under an elastic law (Hertz) a state does not depend on how it was
reached, so each state is solved once, warm-started from the one before.

Under Thornton-Ning every contact carries gamma_max, the largest overlap it
has had (``network.ContactHistory``), and the path is followed in steps: a
step solves the packing with the law at the history of the step's start
(at fixed history the force is a monotone function of the overlap, with an
energy, so every solver of the elastic case applies unchanged), and the
converged state then raises each contact's gamma_max to its overlap. Within
a step in which no yielded contact turns from loading to unloading this is
exact whatever the step (the law is rate-independent, MODEL.md). A yielded
contact whose overlap grew over the previous step and shrinks over this one
turned inside the two: the step is halved until it is at most
``MIN_STEP`` of the leg, which bounds where each turn lies; the turns taken
at that size are counted in the leg's summary (``turns``).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .. import contacts
from ..errors import ContactLost, ConvergenceError, NoEquilibrium
from . import network as nw
from .verify import verify_packing

#: Steps of a leg to begin with, under a law with history (halved where a turn or a failure asks).
FIRST_STEPS = 4
#: The smallest step, a fraction of a leg.
MIN_STEP = 1.0 / 64
#: A leg that fails at its smallest step after its force fell below this fraction of the leg's largest
#: has reached where the packing opens (the last states are too loose to resolve), not a solver failure.
FADING = 0.01


def needed(scene, model: nw.Model) -> bool:
    """True when the answer is not the plain solve of the [load] state: a path, or a law with history."""
    return bool(scene.load_path) or bool(model.law.history)


def follow(scene, opts: dict, guess, solve_state) -> tuple:
    """(answer, model, summaries) at the last state of the scene's load path.

    ``solve_state(step_scene, model, guess, continuation)`` solves one state (``solver.run``, with the
    scene's continuation or, ``continuation`` False, none); ``guess`` an (x, T) warm
    start of the first solve or None. ``summaries``: one dict per ``path`` entry (``force``, ``heat``,
    ``converged``, the load reached, ``steps``, ``turns``). Raises the NoEquilibrium of a state that has no
    equilibrium, with the load where it failed in ``info["path_at"]``.
    """
    from .solver import hot_wall_force

    targets = [(scene.strain, scene.t_cold, scene.t_hot)] + list(scene.path_states())
    plastic = bool(contacts.get(scene.contact).history)
    history = nw.ContactHistory() if plastic else None
    state, before = guess, (0.0, scene.t_ref, scene.t_ref)
    answer = model = None
    summaries = []
    for leg, target in enumerate(targets):
        if not plastic:
            step_scene = _at(scene, target, None)
            try:
                model, answer = _solve(step_scene, state, solve_state, target)
            except NoEquilibrium:
                if state is None:
                    raise
                # the state does not depend on the path: a warm start that fails is retried from the
                # scene's own start (Hertz fcc heated to 500 K and cooled back: the coupled Newton from the
                # hot state stalls, the cold solve converges)
                model, answer = _solve(step_scene, None, solve_state, target)
            state, steps, turns = (answer.x, answer.T, model), 1, 0
        else:
            peak = hot_wall_force(model, answer) if answer is not None else 0.0
            answer, model, history, state, steps, turns = _plastic_leg(scene, before, target, history, state,
                                                                       solve_state, opts, peak)
        if leg:
            ev = _closed(model, answer)
            summaries.append({"converged": True, "force": hot_wall_force(model, answer), "heat": _heat(model, ev, answer),
                              "strain": target[0], "t_cold": target[1], "t_hot": target[2], "steps": steps,
                              "turns": turns})
        before = target
    return answer, model, summaries


def _at(scene, load: tuple, history):
    """The scene at another (strain, t_cold, t_hot), starting from ``history``; its path is done."""
    strain, t_cold, t_hot = load
    return dataclasses.replace(scene, strain=float(strain), t_cold=float(t_cold), t_hot=float(t_hot),
                               load_path=(), history=history)


def _solve(step_scene, state, solve_state, load, affine: bool = False, continuation: bool = True):
    from .solver import build_model, start_state

    model = build_model(step_scene)
    if state is None and affine:  # the network from the first step on: its contacts carry the history
        state = start_state(model)
    elif state is not None and len(state) == 3:
        state = _predicted(model, *state)
    try:
        return model, solve_state(step_scene, model, state, continuation)
    except NoEquilibrium as exc:
        exc.info.setdefault("path_at", {"strain": load[0], "t_cold": load[1], "t_hot": load[2]})
        raise


def _predicted(model: nw.Model, x: np.ndarray, T: np.ndarray, before: nw.Model) -> tuple[np.ndarray, np.ndarray]:
    """The warm start at ``model``'s load from the state (x, T) solved at ``before``'s: z scaled to the new
    wall gap, and T moved by the change of the linear profile between the walls. (Left at the old wall
    temperatures, a coupled Newton started at uniform 300 K for a hot wall now at 350 K wandered to a state
    colder than either wall.)"""
    x = np.array(x, dtype=float)
    x[:, 2] *= model.H / before.H
    z = np.clip(x[:, 2] / model.H, 0.0, 1.0)
    T = np.asarray(T, dtype=float) + (model.t_cold - before.t_cold) + (model.dT - before.dT) * z
    return x, T


def _heat(model: nw.Model, ev: nw.Evaluation, answer) -> float:
    from .result import quantities

    return float(quantities(model, ev, answer.active)["heat"])


def _plastic_leg(scene, start: tuple, target: tuple, history, state, solve_state, opts: dict, peak: float):
    """Follow one leg from ``start`` to ``target`` under a law with history; returns (answer, model,
    history, state, accepted steps, turns at the smallest step)."""
    from .solver import grazing_overlap, hot_wall_force

    a, b = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
    lam, step = 0.0, 1.0 / FIRST_STEPS
    rising = None  # codes of the yielded contacts on their loading line whose overlap grew over the last step
    steps = turns = 0
    answer = model = model_at = None
    last_error, opened = None, False
    while lam < 1.0 - 1e-12:
        step = min(step, 1.0 - lam)
        load = tuple(a + (lam + step) * (b - a))
        step_scene = _at(scene, load, history)
        try:
            # once contacts remember overlaps, the step is solved from the last state alone: a path in dT from
            # dT = 0 at the step's frozen history unloads the contacts that heating has pressed (a random packing
            # heated while compressed carried 1e-12 N there, and that path failed after 25-30 s); the leg's own
            # halving is the continuation
            model, trial = _solve(step_scene, state, solve_state, load, affine=True, continuation=not len(history))
        except ContactLost as exc:
            if lam + step < 1.0 - 1e-12 and exc.info.get("loose"):
                lam += step  # nothing carries load yet (a packing with gaps): nothing to remember
                continue
            last_error = exc
            trial = None
        except NoEquilibrium as exc:
            last_error = exc
            trial = None
        if trial is not None:
            verdict = verify_packing(model, trial.x, trial.T, trial.active, opts["tol"],
                                     grazing_overlap(model, opts["tol"]))
            if not verdict.ok or not hot_wall_force(model, trial) > 0:  # a wrong or loose state writes no history
                last_error = ContactLost(f"{trial.method}: at {_show(load)} the packing carries no load",
                                         loose=True) if verdict.ok else ConvergenceError(
                    f"{trial.method}: the state at {_show(load)} fails verification: {verdict.reason}",
                    reason=verdict.reason)
                trial = None
        if trial is None:
            opened = opened or isinstance(last_error, ContactLost)  # loose beyond: the failures nearer are its edge
            if step > MIN_STEP * (1 + 1e-9):
                step /= 2
                continue
            fading = answer is not None and hot_wall_force(model_at, answer) < FADING * peak
            if answer is not None and (opened or fading or isinstance(last_error, ContactLost)):
                here = tuple(a + lam * (b - a))
                raise ContactLost(f"the load path opens between {_show(here)} (F = {hot_wall_force(model_at, answer):.4g} N) "
                                  f"and {_show(load)}: {last_error}", opening={"between": [list(map(float, here)),
                                  list(map(float, load))]}, path_at=dict(zip(("strain", "t_cold", "t_hot"),
                                  map(float, load)))) from None
            raise last_error
        ev = verdict.contacts
        overlaps = _overlaps(model, ev)
        if rising is not None:
            c, g_before = rising
            now = overlaps.lookup(c, missing=-np.inf)  # a contact no longer in the set has opened: it shrank
            turned = int(np.count_nonzero(now < g_before))
            if turned and step > MIN_STEP * (1 + 1e-9):
                step /= 2
                continue
            turns += turned
        rising = _loading(model, ev, history)
        history = history.updated(model, ev)
        answer, model_at, state, lam = trial, model, (trial.x, trial.T, model), lam + step
        opened, peak = False, max(peak, hot_wall_force(model, trial))
        steps += 1
        step = min(2 * step, 1.0 / FIRST_STEPS)
    return answer, model_at, history, state, steps, turns


def _closed(model: nw.Model, answer) -> nw.Evaluation:
    T = model.judged_temperatures(answer.T, answer.active)
    return nw.evaluate(model, nw.search(model, answer.x, T, 0.0), answer.x, T)


def _codes(model: nw.Model, ev: nw.Evaluation) -> np.ndarray:
    """One code per contact of ev, pairs then walls (``network.contact_codes``, walls offset past every pair)."""
    pairs, walls = nw.contact_codes(model, ev.cs)
    return np.concatenate([pairs, np.int64(model.n) * model.n * 27 + walls])


def _overlaps(model: nw.Model, ev: nw.Evaluation) -> nw._Sorted:
    """ev's contacts' overlaps (m) by code."""
    return nw._Sorted(_codes(model, ev), np.concatenate([ev.gamma, ev.w_gamma]))


def _loading(model: nw.Model, ev: nw.Evaluation, history):
    """(codes, overlaps) of the contacts that have yielded and loaded beyond their gamma_max in the step
    just taken: those whose unloading in the next step is a turn."""
    from ..contacts.thornton_ning import yield_overlap

    old_p, old_w = history.at(model, ev.cs)
    old = np.concatenate([old_p, old_w])
    extra_p, extra_w = nw.contact_constants(model, ev.cs)
    E_p, _ = nw.pair_modulus(model, ev.cs.i, ev.cs.j)
    s = ev.cs.wall_i
    g_y = np.concatenate([yield_overlap(E_p, ev.R_star, extra_p["p_y"]),
                          yield_overlap(model.E_g[s], ev.R[s] / 2, extra_w["p_y"])])
    codes = _codes(model, ev)
    gamma = np.concatenate([ev.gamma, ev.w_gamma])
    grew = (gamma > old) & (gamma > g_y)
    return codes[grew], gamma[grew]


def _show(load: tuple) -> str:
    return f"strain = {load[0]:g}, t_cold = {load[1]:g} K, t_hot = {load[2]:g} K"
