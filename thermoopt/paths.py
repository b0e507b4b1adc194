"""Load paths: equilibria of a history-dependent chain, followed from its reference state.

A contact law with history (Thornton-Ning's ``gamma_max``) makes the state
depend on how the load got there. A scene is loaded from the reference state
(strain 0, every temperature t_ref) to its ``[load]`` state along a straight
leg, then along a straight leg to each ``load.path`` entry in turn; a leg
moves (strain, t_cold, t_hot) linearly in a fraction lam from 0 to 1.

At frozen history the law is an ordinary, invertible force-overlap curve,
so every state is solved by the engine's methods with the history held
fixed. The law is rate-independent, so the frozen solution is the true one
along a step as long as no contact turns from plastic loading to unloading
inside it: a contact that passes its largest overlap so far and then comes
back would leave a larger gamma_max behind than the step's end shows. Each
step is therefore checked at its midpoint and just before its end; where an
interior sample lies above both the step's end and the contact's history,
the turn is located by golden-section search on that contact's overlap, the
step is cut there, and the history is updated from the state at the turn.
Steps grow from the whole leg; where a solve fails the step is bisected
towards the failure, and a leg
on which the chain comes loose ends in ContactLost naming the entry, the
load where it happened and the contact. The loss is found by a span test at
the last state's temperature profile (``precheck``, exact for tabulated
properties too); where the solves between the last state and a load that
test rejects all fail (near loss the force tends to 0 and the systems
degenerate), that is the contact loss, located between the two loads.

An elastic law (Hertz) has no history: each entry is solved directly, and
the answer is the last entry's, whatever the path.

Assumption, for speed: a first leg whose end state has no yielded contact
is taken in one step (the proportional load from the reference state makes
the overlaps grow monotonically), and solved with the law's elastic range
(``ContactLaw.elastic_range``: Hertz for Thornton-Ning) and its fast paths,
then verified under the law itself; so an elastic scene costs about what it
costs under the elastic law. So is every later state (a step's end or an
interior sample) while no contact has yielded: where the elastic law's state
at that load keeps every contact in the law's elastic range with the history
so far, it is this law's state; else the law itself is solved there. A step
every state of which is provably in the elastic range (``step_elastic``: a
force bound of the step's load envelope below each contact's
``ContactLaw.elastic_force_limit``) is not sampled inside: there the law has no
history to get wrong, so a path that stays elastic solves one state per entry,
as under the elastic law.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import chain, contacts, existence, methods, reduced
from .errors import ContactLost, ConvergenceError, NoEquilibrium
from .verify import Status, Verdict, check, contact_name

#: The load keys a leg moves (INTERFACE.md: a path entry changes some of them).
KEYS = ("strain", "t_cold", "t_hot")
#: Precision (fraction of a leg) to which a turn from loading to unloading is located.
TURN_TOL = 1e-6
#: A contact counts as turning inside a step when an interior sample lies this much
#: (relative) above both the step's end and its history: above the solver's noise in overlaps.
TURN_THRESHOLD = 1e-9
#: Smallest step (fraction of a leg) before a leg that cannot be followed is given up.
MIN_STEP = 1e-3
_GOLD = (math.sqrt(5) - 1) / 2
#: Below this fraction of the force a leg started with, and with a load proven loose just ahead, a leg's solves
#: skip the methods' continuation (each failing one near contact loss costs seconds and finds nothing).
NEARLY_LOOSE = 0.05


@dataclass
class PathEntry:
    """The summary of one leg of a load path: the load reached (strain, K, K), the state there
    (force N, heat W), whether it was reached, how (accepted steps, located turns), and the work
    dissipated in plastic deformation so far (J, summed over contacts; 0 for an elastic law)."""

    index: int
    strain: float
    t_cold: float
    t_hot: float
    converged: bool = False
    force: float | None = None
    heat: float | None = None
    steps: int = 0
    turns: int = 0
    dissipated: float | None = None
    energy: float | None = None
    a_over_R: float | None = None
    message: str = ""

    def to_dict(self) -> dict:
        out = {"force": self.force, "heat": self.heat, "converged": self.converged, "strain": self.strain,
               "t_cold": self.t_cold, "t_hot": self.t_hot, "steps": self.steps, "turns": self.turns,
               "dissipated": self.dissipated, "energy": self.energy, "a_over_R": self.a_over_R}
        if self.message:
            out["message"] = self.message
        return out


@dataclass
class _State:
    lam: float
    P: dict
    attempt: methods.Attempt
    verdict: Verdict
    c: dict = field(repr=False, default=None)

    @property
    def gamma(self) -> np.ndarray:
        return self.c["gamma"]

    @property
    def guess(self) -> tuple:
        return (self.attempt.w, self.attempt.T)


def needed(scene, P: dict) -> bool:
    """True if the scene's answer depends on a load path (a law with history, or path entries)."""
    return bool(scene.load_path) or not chain.law_of(P).has(contacts.ELASTIC)


def elastic_answer(scene, P: dict, opts: dict) -> tuple | None:
    """(Attempt, Verdict) of a scene with a history law and no path entries whose [load] state stays in the
    law's elastic range, solved by the elastic law's generated-C path (which prints nothing, so ``solve``
    needs no stderr capture around it); None otherwise (``follow`` then decides, under the capture)."""
    if scene.load_path or opts["method"] != "auto" or opts.get("guess") is not None:
        return None
    f = _Follower(scene, P, opts)
    if not f.law.history:
        return None
    s = f.elastic_first_load((scene.strain, scene.t_cold, scene.t_hot), native_only=True)
    return None if s is None else (s.attempt, s.verdict)


def follow(scene, P: dict, opts: dict):
    """Follow the scene's load path: (last Attempt, its verdict, its parameters, [PathEntry per entry]).

    Raises NoEquilibrium (ContactLost where the chain comes loose) with
    ``info["path"]``: the entries so far (the failed one last) and
    ``info["state"]``: the last state reached, as (Attempt, params).
    """
    return _Follower(scene, P, opts).run()


class _Follower:
    def __init__(self, scene, P: dict, opts: dict):
        self.scene, self.P0, self.opts = scene, P, dict(opts)
        self.opts.pop("guess", None)
        self.law = chain.law_of(P)
        self.method, self.tol = opts["method"], opts["tol"]
        self.history = {h: np.array(P[h], dtype=float) for h in self.law.history}
        self.entries: list[PathEntry] = []
        self.last: _State | None = None
        self.guess = opts.get("guess")
        self.declined = None  # a load whose state the law's elastic range is known not to hold

    # ------------------------------------------------------------ one frozen state
    def params(self, load: tuple) -> dict:
        P = dict(self.P0, **dict(zip(KEYS, load)))
        P.update({h: v.copy() for h, v in self.history.items()})
        return P

    def solve_at(self, load: tuple, lam: float, guess, direct: bool = False) -> _State:
        """The verified state at ``load`` (fraction ``lam`` of the leg) at frozen history, from ``guess``.

        ``direct``: no continuation inside the method (where the chain is known to come loose just ahead,
        the methods' continuation from the closed form at dT = 0 knows nothing of the history and only
        stalls, for seconds per solve; the follower itself halves the step instead).
        """
        P = self.params(load)
        self.precheck(P)
        if load != self.declined and self.history_elastic():
            s = self.elastic_state(load, lam, P)
            if s is not None:
                return s
        opts = dict(self.opts) if guess is None else dict(self.opts, guess=guess)
        if direct and guess is not None:
            opts["continuation"] = "none"
        a = methods.run(self.method, self.scene, P, opts)
        verdict = a.verified or check(a.w, a.T, P, self.tol)
        if not verdict.ok:
            why = verdict.reason
            info = dict(method=a.method, residual=verdict.residual, iterations=a.iterations, model=a.model,
                        status=verdict.status.name)
            if verdict.status == Status.CONTACT_OPEN:
                raise ContactLost(f"{a.method}: {why}", contact=verdict.worst, **info)
            raise ConvergenceError(f"{a.method} returned a state that fails verification: {why}", reason=why, **info)
        return _State(lam, P, a, verdict, verdict.contacts)

    def precheck(self, P: dict) -> None:
        """ContactLost at once where a plastically set chain clearly no longer spans the gap.

        The test takes the last state's temperature profile, mapped onto this
        load's walls: failing solves near contact loss are the expensive ones,
        and only the located position of the loss (to MIN_STEP) depends on it.
        """
        if self.last is None or not self.law.history or not self.law.has(contacts.INVERTIBLE):
            return
        T, Pl = self.last.attempt.T, self.last.P
        d_old, d_new = Pl["t_hot"] - Pl["t_cold"], P["t_hot"] - P["t_cold"]
        theta = (T - Pl["t_cold"]) / d_old if d_old != 0 else reduced.linear_profile(P) * 0 + 0.5
        T0 = P["t_cold"] + d_new * theta
        C = reduced.Constants(P)
        if not C.closes(T0):
            raise reduced.lost(P, C, T0)

    def yielded_anywhere(self, s: _State) -> bool:
        return bool(np.any(self.law.yielded(s.gamma, s.c["law_constants"])))

    def dissipated(self, s: _State) -> float:
        if not self.law.history or self.history_elastic(s):
            return 0.0  # exactly what the law gives below yield (loading work = elastic energy)
        mc = chain.material_constants(s.P)
        c = s.c["law_constants"]  # the history accepted from s, not the one s was solved with
        return float(np.sum(mc["half"] * self.law.dissipation(self.history[self.law.history[0]], c)))

    def accept(self, s: _State) -> None:
        new = self.law.update_history(s.gamma, dict(s.c["law_constants"], **self.history))
        self.history = {h: np.asarray(v, dtype=float) for h, v in new.items()}
        self.last = s

    # ------------------------------------------------------------ the path
    def run(self):
        sc = self.scene
        loads = [(sc.strain, sc.t_cold, sc.t_hot)] + list(sc.path_states())
        try:
            if self.law.history:
                start, first = (0.0, sc.t_ref, sc.t_ref), 0
                elastic = self.elastic_first_load(loads[0])
                if elastic is None:
                    self.declined = loads[0]  # the first leg's end is past yield: no second elastic try there
                if elastic is not None and len(loads) == 1:
                    # no path entries: the [load] state is the answer, and its own summary is not reported
                    # (result.path lists path entries only), so the history and entry bookkeeping is skipped
                    return elastic.attempt, elastic.verdict, elastic.P, []
                if elastic is not None:
                    self.entry_begin(0, loads[0])
                    self.accept(elastic)
                    self.entry_end(elastic, steps=1, turns=0)
                    start, first = loads[0], 1
                for i, load in enumerate(loads[first:], start=first):
                    self.leg(i, start, load)
                    start = load
            else:
                for i, load in enumerate(loads):
                    self.entry_begin(i, load)
                    s = self.solve_at(load, 1.0, self.guess if self.last is None else self.last.guess)
                    self.accept(s)
                    self.entry_end(s, steps=1, turns=0)
        except NoEquilibrium as exc:
            e = self.entries[-1]
            e.converged, e.message = False, str(exc)
            exc.info["path"] = [x.to_dict() for x in self.entries[1:]]
            exc.info["state"] = None if self.last is None else (self.last.attempt, self.last.P)
            raise
        s = self.last
        return s.attempt, s.verdict, s.P, self.entries[1:]

    def elastic_first_load(self, load: tuple, native_only: bool = False) -> _State | None:
        """The [load] state solved with the law's elastic range (Hertz) and its fast paths, if every contact
        of it is in that range (``ContactLaw.in_elastic_range``); else None (the plastic path is followed).
        ``native_only``: only by auto's generated-C small-chain path (``methods.quiet``), None without it.
        The reference state's history, at the scene's load: the scene's own parameters (whose cached
        material constants are then reused from solve to solve)."""
        return self.elastic_state(load, 1.0, self.P0, native_only)

    def elastic_state(self, load: tuple, lam: float, P: dict, native_only: bool = False) -> _State | None:
        """The state at ``load`` (parameters ``P``, with the current history) solved with the law's elastic
        range and its fast paths, if every contact of it is in that range with this history; else None.

        Along a path that has not yielded anywhere, every step's end and its interior samples take this
        route; a sample that does yield is then solved under the law itself (its turn is located as ever)."""
        if self.law.elastic_range is None:
            return None
        el, P_el, fields = self.elastic_scene()
        if load != (self.scene.strain, self.scene.t_cold, self.scene.t_hot):
            P_el = dict(P_el, **dict(zip(KEYS, load)))  # as ``params``: the scene's, at another load
        try:
            # auto's generated-C small-chain path first, as ``solve`` takes it for the elastic law itself
            a = methods.quiet(el, P_el, self.opts)
            if a is None:
                if native_only:
                    return None
                a = methods.run(self.method, el, P_el, dict(self.opts))
        except NoEquilibrium:
            return None
        v = a.verified or check(a.w, a.T, P_el, self.tol)
        if not v.ok:
            return None
        ce = v.contacts
        # the law's constants at this state: E*, R* as the elastic law had them, its fields (at each
        # particle's temperature where tabulated; else the scene's, kept with its elastic parameters) and
        # the history in P
        c = chain.law_constants(P, fields or chain.fields_at(P, a.T), ce["E_star"], ce["R_star"])
        if not self.law.in_elastic_range(ce["gamma"], c).all():
            return None
        # In its elastic range the law's force, radius, energy and open test are the elastic law's bit for
        # bit, so the elastic verdict is this law's verdict of the same state: only the law's constants (which
        # the history update and the yield report read) are this law's. No second verification is needed.
        # The attempt and its contact state are this solve's own: the constants are put in place.
        ce["law_constants"] = c
        a.verified = v
        return _State(lam, P, a, v, ce)

    def elastic_scene(self):
        """(scene, parameters) of this scene under its law's elastic range, and the law's per-contact
        material fields where they do not depend on temperature (else None), made once per scene object.

        Both are derived, not rebuilt (rebuilding cost a third of a short chain's solve):
        ``dataclasses.replace`` of the frozen Scene skips the re-validation of ``Scene.replace``, and
        ``chain.for_law`` drops the law's fields and history from the parameters and shares their
        material constants. The copy only goes to ``methods.run``, which reads ``contact`` (through
        ``model_of``) and the arrays; its path is dropped (the first load is one state). They are kept
        on the scene for its own cached parameters only (``scene_parameters``: a scene whose arrays were
        unfrozen by hand gets new parameters at every solve, and so new copies here).
        """
        sc = self.scene
        cached = sc.__dict__.get("_elastic_range")
        if cached is None or cached[3] is not self.P0:
            law = contacts.get(self.law.elastic_range)
            el = dataclasses.replace(sc, contact=law.name, load_path=())
            P_el = chain.for_law(self.P0, law, chain.force_scale(sc, law))
            # the copy's own cached parameters (as ``scene_parameters`` keeps them), so that its parameter
            # vector is flattened once, not at every solve
            object.__setattr__(el, "_parameters", P_el)
            fields = None if self.P0.get("tables") else chain.fields_at(self.P0, None)
            cached = (el, P_el, fields, self.P0)
            if self.P0 is sc.__dict__.get("_parameters"):
                object.__setattr__(sc, "_elastic_range", cached)
        return cached[:3]

    def entry_begin(self, i: int, load: tuple) -> None:
        self.entries.append(PathEntry(index=i, strain=load[0], t_cold=load[1], t_hot=load[2]))

    def entry_end(self, s: _State, steps: int, turns: int) -> None:
        q = chain.chain_quantities(s.attempt.w, s.attempt.T, s.P, s.c)
        e = self.entries[-1]
        e.converged, e.force, e.heat = True, float(q["force"]), float(q["heat"])
        e.steps, e.turns, e.dissipated = steps, turns, self.dissipated(s)
        # the energy the contacts would give back: the law's potential under the updated history
        c = dict(s.c["law_constants"], **self.history)
        e.energy = float(np.sum(chain.material_constants(s.P)["half"] * self.law.energy(s.gamma, c)))
        R = s.c["R"]  # the largest contact radius over the smaller sphere: the validity measure of MODEL.md
        e.a_over_R = float(np.max(s.c["a"] / np.concatenate(([R[0]], np.minimum(R[:-1], R[1:]), [R[-1]]))))

    def where(self, i: int, a: tuple, b: tuple, lam: float) -> str:
        load = tuple(x + lam * (y - x) for x, y in zip(a, b))
        moved = [k for k, x, y in zip(KEYS, a, b) if x != y] or list(KEYS)
        what = "the load from the reference state" if i == 0 else f"path entry {i}"
        at = ", ".join(f"{k} = {v:.6g}" for k, v in zip(KEYS, load) if k in moved)
        return (f"on {what} ({', '.join(f'{k} {x:.6g} -> {y:.6g}' for k, x, y in zip(KEYS, a, b) if k in moved)}), "
                f"at {at} ({100 * lam:.3g} % of the way)")

    def leg(self, i: int, a: tuple, b: tuple) -> None:
        """Follow one straight leg from load ``a`` (the current state) to load ``b``."""
        self.entry_begin(i, b)
        at = lambda lam: tuple(x + lam * (y - x) for x, y in zip(a, b))
        lam, step, steps, turns = 0.0, 1.0, 0, 0
        rechecks, bad, failure = 0, math.inf, None  # bad: the smallest fraction of the leg known to fail
        loose = None  # (fraction, ContactLost): the nearest load at which the chain provably no longer spans the gap
        F0 = None if self.last is None else self.force(self.last)  # the chain force at the leg's start (N)
        while lam < 1.0:
            if bad - lam <= MIN_STEP:
                if loose is not None and not isinstance(failure, ContactLost):
                    # every solve between the last state and a load where the chain is proven loose failed (to
                    # MIN_STEP): near contact loss the force tends to 0 and the systems degenerate, so a solver
                    # failing there is the contact loss itself, located between the two
                    raise self.lost(i, a, b, lam, loose[1], loose=(loose[0], failure)) from None
                raise self.lost(i, a, b, lam, failure)
            end_lam = min(1.0, lam + step)
            if end_lam >= bad:  # bisect towards where the leg stops being followable
                end_lam = 0.5 * (lam + bad)
            guess = self.guess if self.last is None else self.last.guess
            try:
                end = self.solve_at(at(end_lam), end_lam, guess, direct=loose is not None and self.nearly_loose(F0))
                if i == 0 and lam == 0.0 and end_lam == 1.0 and not self.yielded_anywhere(end):
                    samples = []  # the elastic first load: path-independent (module docstring)
                elif self.step_elastic(at(lam), at(end_lam)):
                    samples = []  # no state of the step can yield: the elastic law's sampling (its end)
                else:
                    samples = self.samples(at, lam, end_lam, end)
            except NoEquilibrium as exc:
                if isinstance(exc, ContactLost) and self.history_elastic():
                    # a loose chain that has never yielded remembers nothing: go on past it
                    if end_lam >= 1.0:
                        raise self.lost(i, a, b, 1.0, exc) from None
                    lam = end_lam
                    continue
                if isinstance(exc, ContactLost):
                    # tighten at once with the cheap span test, so that only the loads it cannot decide are solved
                    loose = (self.loose_from(at, lam, end_lam), exc)
                    bad, failure = loose[0], exc
                else:
                    bad, failure = end_lam, exc
                continue
            turn = self.turn(at, lam, end_lam, samples, end) if samples and rechecks < 3 else None
            if turn is not None:
                # cut the step at the turn and check the shorter step again (another contact may turn earlier)
                step, rechecks = turn - lam, rechecks + 1
                turns += 1
                continue
            self.accept(end)
            steps += 1
            rechecks = 0
            step = min(1.0, 2 * (end_lam - lam))
            lam = end_lam
        self.entry_end(self.last, steps, turns)

    @staticmethod
    def force(s: _State) -> float:
        """The chain force (N) of a state: the mean over its contacts (all equal at equilibrium)."""
        return float(np.mean(s.c["F"]))

    def nearly_loose(self, F0: float | None) -> bool:
        """True once the last state carries less than NEARLY_LOOSE of the force the leg started with: with a
        load known to be loose just ahead, the solves are then direct (see ``solve_at``)."""
        return F0 is not None and self.last is not None and self.force(self.last) < NEARLY_LOOSE * F0

    def loose_from(self, at, lo: float, hi: float) -> float:
        """The smallest fraction of the leg in (lo, hi] (to MIN_STEP) at which the set chain provably no longer
        spans the gap (``precheck``: no solve, so cheap); ``hi`` is known to be one."""
        while hi - lo > MIN_STEP:
            mid = 0.5 * (lo + hi)
            try:
                self.precheck(self.params(at(mid)))
            except ContactLost:
                hi = mid
            else:
                lo = mid
        return hi

    def step_elastic(self, a: tuple, b: tuple) -> bool:
        """True if every state on the straight step from load ``a`` to load ``b`` is provably in the law's
        elastic range with the history so far. There the law is its elastic range's law, which has no
        history, so no contact can turn inside the step and its end alone is the answer, as for an elastic
        law (the interior samples would only be compared with it: skipping them changes no state or history).

        The proof, for constant properties (else False: the step is sampled): at every load of the step the
        particles lie between the lowest and the highest wall temperature of its two ends (steady conduction)
        and the strain is at most the larger end's, so ``existence.force_bound`` of that envelope bounds the
        chain force of every equilibrium of the elastic law on the step; the law's ``elastic_force_limit`` at
        the smallest radii the particles can have there (it does not fall as R* grows) must exceed it at
        every contact.
        """
        law, P = self.law, self.P0
        if law.elastic_range is None or P.get("tables") or not self.history_elastic():
            return False
        t_lo, t_hi = min(a[1], a[2], b[1], b[2]), max(a[1], a[2], b[1], b[2])
        s_max = max(a[0], b[0])
        P_el = self.elastic_scene()[1]
        F_top = existence.force_bound(dict(P_el, strain=s_max, t_cold=t_lo, t_hot=t_hi), s_max)
        growth = P["radius"] * P["alpha"]
        R_small = P["radius"] + np.minimum(growth * (t_lo - P["t_ref"]), growth * (t_hi - P["t_ref"]))
        mc = chain.material_constants(P)
        c = chain.law_constants(dict(P, **self.history), mc, mc["E_star"], chain.effective_radii(R_small))
        return bool(np.all(F_top < law.elastic_force_limit(c)))

    def samples(self, at, lam: float, end_lam: float, end: _State) -> list[_State]:
        """Frozen-history states inside the step: its midpoint and just before its end."""
        out = []
        for t in (lam + 0.5 * (end_lam - lam), end_lam - 0.02 * (end_lam - lam)):
            try:
                out.append(self.solve_at(at(t), t, end.guess))
            except ContactLost:
                if not self.history_elastic():
                    raise
                # loose there, and nothing yielded before: no history to get wrong
        return out

    def history_elastic(self, s: _State | None = None) -> bool:
        """True while no contact's largest overlap so far is beyond its yield overlap (judged with the
        constants of state ``s``, default the last accepted one)."""
        s = self.last if s is None else s
        if s is None or not self.law.history:
            return True
        H = self.history[self.law.history[0]]
        return not bool(np.any(self.law.yielded(H, s.c["law_constants"])))

    def turn(self, at, lam: float, end_lam: float, samples: list[_State], end: _State) -> float | None:
        """The fraction of the leg where a contact turns from plastic loading to unloading inside the
        step, located to TURN_TOL; None if none does."""
        H = self.history[self.law.history[0]]
        inner = np.max([s.gamma for s in samples], axis=0)
        top = np.maximum(end.gamma, H)
        excess = (inner - top) / np.maximum(np.abs(end.gamma), 1e-300)
        yielded = np.zeros(len(H), dtype=bool)
        for s in samples:
            yielded |= np.asarray(self.law.yielded(s.gamma, s.c["law_constants"]), dtype=bool)
        excess = np.where(yielded, excess, -np.inf)
        j = int(np.argmax(excess))
        if not excess[j] > TURN_THRESHOLD:
            return None
        pts = sorted([(lam, self.last)] + [(s.lam, s) for s in samples] + [(end_lam, end)], key=lambda p: p[0])
        vals = [p[1].gamma[j] if p[1] is not None else -np.inf for p in pts]
        k = int(np.argmax(vals[1:-1])) + 1
        lo, mid, hi = pts[k - 1][0], pts[k], pts[k + 1][0]
        return self.peak(at, j, lo, mid, hi)

    def peak(self, at, j: int, lo: float, mid: tuple, hi: float) -> float:
        """Golden-section search for the largest overlap of contact ``j`` on (lo, hi), frozen history."""
        x, s = mid
        best = (x, s)
        while hi - lo > TURN_TOL:
            # probe the larger side
            if hi - x > x - lo:
                y = x + (1 - _GOLD) * (hi - x)
                sy = self.solve_at(at(y), y, best[1].guess)
                if sy.gamma[j] > s.gamma[j]:
                    lo, x, s = x, y, sy
                else:
                    hi = y
            else:
                y = x - (1 - _GOLD) * (x - lo)
                sy = self.solve_at(at(y), y, best[1].guess)
                if sy.gamma[j] > s.gamma[j]:
                    hi, x, s = x, y, sy
                else:
                    lo = y
            best = (x, s)
        return x

    def lost(self, i: int, a: tuple, b: tuple, lam: float, exc: NoEquilibrium, loose: tuple | None = None
             ) -> NoEquilibrium:
        """The error for a leg that cannot be followed past ``lam``: where, and (if the chain came loose) which contact.

        ``loose``: (fraction, error) where the chain came loose between ``lam`` and a load at that fraction
        of the leg where it provably no longer spans the gap, the solves in between having failed with
        ``error``; the message says so, and ``info["loose_at"]`` holds that load.
        """
        where = self.where(i, a, b, lam)
        info = dict(exc.info)
        info["lam"] = lam
        tail = f" ({exc})"
        if loose is not None:
            at = tuple(x + loose[0] * (y - x) for x, y in zip(a, b))
            bound = ", ".join(f"{k} = {v:.6g}" for k, x, y, v in zip(KEYS, a, b, at) if x != y)
            info["loose_at"] = dict(zip(KEYS, at))
            force = "" if self.last is None else f", carrying {self.force(self.last):.3g} N"
            where = where.replace(", at ", ", between the last state solved at ", 1) + \
                f"{force}, and {bound}, where the set chain no longer spans the gap"
            tail = f" ({exc}; the solves in between fail: {loose[1]})"
        if isinstance(exc, ContactLost):
            first = ""
            if self.last is not None:
                c = self.last.c
                slack = self.law.overlap(0 * c["F"], c["law_constants"]) if self.law.has(contacts.INVERTIBLE) \
                    else np.zeros_like(c["gamma"])
                margin = (c["gamma"] - slack) / np.maximum(np.abs(c["gamma"]), 1e-300)
                j = int(np.argmin(margin))
                first = (f"; contact {contact_name(j, self.scene.n)} is the first to open (every contact "
                         f"carries the one chain force, which falls to 0)")
                info["contact"] = j
            return ContactLost(f"contact lost {where}: the chain comes loose from the walls{first}{tail}", **info)
        return ConvergenceError(f"the load path could not be followed {where}: {exc}", **info)
