"""The one verifier: every state any method returns is judged here, for one scene or a batch.

A state (w, T) is an equilibrium only if every value is finite, every
contact is closed, and the per-particle force and heat residuals and the
spread of the contact forces and heat flows (all equal at equilibrium) are
small *relative to the state's own* largest contact force and heat flow.
A scale estimated before the solve would let a state carrying a millionth
of the expected force pass with forces that differ by 100 %.

Where double-precision rounding of the state alone produces more than
``tol`` (long chains, walls that dominate the heat path), the state is
accepted at that floor (``Status.AT_FLOOR``) only while the floor itself is
at most ``FLOOR_LIMIT`` of F and Q: beyond that no state of this scene is
resolved well enough to be reported (``Status.IMPRECISE``).

Arrays may carry a trailing scene axis (w, T of shape (N, B), parameters
as in ``batch.py``); every field of the verdict then has shape (B,).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import chain

#: The largest residual or spread, relative to the state's own F and Q, ever
#: accepted at the double-precision floor: a reported F or Q is then right to
#: about this (and the result says so). Reached where walls dominate the heat
#: path (a nearly isothermal chain whose pair heat flows are differences of
#: temperatures equal to ~1e-9 K) and near contact loss; a 1e-10 K wall
#: difference, a percent off, is refused.
FLOOR_LIMIT = 1e-4


class Status(enum.IntEnum):
    """What the verifier found; CONVERGED and AT_FLOOR are accepted, everything else is not."""

    CONVERGED = 0       #: residual and spread within tol
    AT_FLOOR = 1        #: above tol, within the double-precision floor of the state (<= FLOOR_LIMIT)
    NOT_FINITE = 2      #: NaN or inf in the state or its residual
    CONTACT_OPEN = 3    #: some contact open (its law carries no force): the false root, or no load path
    RESIDUAL = 4        #: per-particle residual above tol and the floor
    SPREAD = 5          #: contact forces or heat flows differ by more than tol and the floor
    IMPRECISE = 6       #: within the floor, but the floor exceeds FLOOR_LIMIT of F or Q
    NO_EQUILIBRIUM = 7  #: not a state's verdict: the existence test proves the scene has none
    FAILED = 8          #: not a state's verdict: the method stopped without a state to judge
    INCOMPLETE = 9      #: a closed contact touches a particle left out of the solve (packings: a rattler)


def failure_status(error: Exception) -> Status:
    """The status of a Result that records ``error``: the verdict's where there was one."""
    from .errors import ContactLost

    s = getattr(error, "info", {}).get("status")
    if s is not None:
        return Status[s] if isinstance(s, str) else Status(s)
    return Status.NO_EQUILIBRIUM if isinstance(error, ContactLost) else Status.FAILED


@dataclass(frozen=True)
class Verdict:
    """The verifier's judgement of one state (scalars) or of a batch (arrays of shape (B,)).

    ``residual``: max per-particle force residual over max |F| and heat
    residual over the heat scale (max |Q|; where no heat flows, max G times
    max |T|), dimensionless. ``spread``: (max - min) of contact forces and
    heat flows on the same scales. ``floor``: the residual double-precision
    rounding alone can produce at this state on the same scales (NaN where
    it was not needed). ``worst``: the particle (0-based) with the largest
    scaled residual, or for CONTACT_OPEN the open contact (0 = cold wall).
    ``force_scale`` (N), ``heat_scale`` (W): the state's own scales.
    ``contacts``: the contact state computed (a chain: ``chain.contact_state``'s
    dict; a packing: its ``network.Evaluation`` from a fresh search).
    ``detail``: the model's own words for the failing item, used by
    ``reason`` in place of the chain's numbering: for CONTACT_OPEN and
    INCOMPLETE the whole account (a packing's broken load path), otherwise
    the name of ``worst`` (a packing's "sphere 12", 0-based); empty for chains.
    """

    status: Status | np.ndarray
    residual: float | np.ndarray
    spread: float | np.ndarray
    floor: float | np.ndarray
    worst: int | np.ndarray
    force_scale: float | np.ndarray
    heat_scale: float | np.ndarray
    tol: float
    contacts: dict | None
    overlap: float | np.ndarray  # the smallest overlap (m)
    detail: str = ""

    @property
    def ok(self):
        """True (per scene) where the state is accepted."""
        s = self.status
        if isinstance(s, Status):  # one scene (asked on every solve: np.ndim costs more than the test)
            return s <= Status.AT_FLOOR
        return np.asarray(s) <= Status.AT_FLOOR if np.ndim(s) else s <= Status.AT_FLOOR

    @property
    def batched(self) -> bool:
        return np.ndim(self.status) > 0

    def at(self, i: int) -> "Verdict":
        """The verdict of scene ``i`` of a batch (contacts sliced too)."""
        pick = lambda v: v[i] if np.ndim(v) else v
        col = lambda v: v if np.ndim(v) < 2 else v[:, i if v.shape[1] > 1 else 0]  # (N+1, 1): shared by all
        c = None if self.contacts is None else {k: col(v) for k, v in self.contacts.items()}
        return Verdict(status=Status(int(self.status[i])), residual=float(self.residual[i]),
                       spread=float(self.spread[i]), floor=float(self.floor[i]), worst=int(self.worst[i]),
                       force_scale=float(self.force_scale[i]), heat_scale=float(pick(self.heat_scale)),
                       tol=self.tol, contacts=c, overlap=float(self.overlap[i]), detail=self.detail)

    @property
    def reason(self) -> str:
        """One line: why the state fails, or at which floor it was accepted; empty for a plain pass."""
        s, tol = self.status, self.tol
        if s is Status.CONVERGED:  # one scene that passed, asked on every solve: nothing to format
            return ""
        if self.batched:
            raise ValueError("a batch verdict has one reason per scene: use verdict.at(i).reason")
        if s == Status.CONVERGED:  # (a plain int status)
            return ""
        worst = max(self.residual, self.spread)
        what = "residual" if self.residual >= self.spread else "spread of the contact forces and heat flows"
        own = "of the answer's own force and heat flow"
        if s == Status.NOT_FINITE:
            return "the solver returned NaN or inf" if self.contacts is None else "the residual is not finite"
        if s in (Status.CONTACT_OPEN, Status.INCOMPLETE) and self.detail:
            return self.detail
        if s == Status.INCOMPLETE:
            return "a closed contact touches a particle that was not solved"
        if s == Status.CONTACT_OPEN:
            n = len(self.contacts["gamma"]) - 1 if self.contacts is not None else 0
            return (f"contact {contact_name(self.worst, n)} is open (overlap {self.overlap:.3g} m): "
                    "the open-chain false root, not an equilibrium of the loaded chain")
        if s == Status.AT_FLOOR:
            return (f"{what} {worst:.3g} {own} is at the double-precision floor {self.floor:.3g} of this "
                    f"state, above tol {tol:.3g}")
        if s == Status.IMPRECISE:
            return (f"{what} {worst:.3g} {own} is at the double-precision floor {self.floor:.3g} of this "
                    f"state, above the limit {FLOOR_LIMIT:g}: double precision does not resolve this scene")
        return f"{what} {worst:.3g} {own} above tolerance {tol:.3g} ({self.detail or f'particle {self.worst + 1}'})"


def contact_name(j: int, n: int) -> str:
    """Contact j (0 = cold wall - particle 1, n = particle n - hot wall) in words."""
    if j == 0:
        return "wall-1 (cold wall - particle 1)"
    if j == n:
        return f"{n}-wall (particle {n} - hot wall)"
    return f"{j}-{j + 1}"


def heat_scale(c: dict, T, P: dict):
    """The heat flow (W) relative to which heat residuals are judged: the state's max |Q|.

    Where no heat can flow (dT = 0 or an insulated wall) Q is legitimately
    0; there the heat balance says the temperatures are uniform, judged
    relative to the largest conductance times the absolute temperature.
    """
    Q_max = np.abs(c["Q"]).max(0)
    no_heat = (P["t_hot"] == P["t_cold"]) | (P["h_cold"] == 0) | (P["h_hot"] == 0)
    if not (no_heat.any() if np.ndim(no_heat) else no_heat):
        return Q_max
    return _pick(no_heat, c["G"].max(0) * np.abs(T).max(0), Q_max)


def _pick(cond, a, b):
    """a where cond, else b: np.where for arrays, a cheap branch for the scalars of one scene."""
    return np.where(cond, a, b) if np.ndim(cond) else (a if cond else b)


@np.errstate(over="ignore", invalid="ignore", divide="ignore")  # a bad state is judged, not warned about
def check(w, T, P: dict, tol: float, contacts: dict | None = None) -> Verdict:
    """Judge the chain state (w (m), T (K)) of parameters ``P`` at tolerance ``tol`` (relative).

    ``contacts``: the contact state of exactly this (w, T), where the method already evaluated it with the
    same laws (``compiled`` does, with its Newton); the full per-particle residual is then judged from it
    instead of being computed a second time. Without it, ``chain.contact_state`` computes it here."""
    w, T = np.asarray(w, dtype=float), np.asarray(T, dtype=float)
    finite = np.isfinite(w).all(0) & np.isfinite(T).all(0)
    if w.ndim == 1 and not finite:
        return not_finite(tol)
    c = chain.contact_state(w, T, P) if contacts is None else contacts
    F, Q, gamma = c["F"], c["Q"], c["gamma"]
    rF, rQ = chain.residual(w, T, P, c=c)
    F_s = F.max(0)  # forces are >= 0
    Q_s = heat_scale(c, T, P)
    per = np.maximum(np.abs(rF) / F_s, np.abs(rQ) / Q_s)
    spread = np.maximum((F_s - F.min(0)) / F_s, (Q.max(0) - Q.min(0)) / Q_s)
    # the law says when a contact carries nothing (Hertz: overlap <= 0; Thornton-Ning: at or below its plastic set)
    is_open = chain.law_of(P).is_open(gamma, c["law_constants"])
    return judge(per, spread, is_open, finite, tol, lambda: chain.residual_floor(w, T, P, c, F_s=F_s, Q_s=Q_s),
                 F_s, Q_s, c, gamma.min(0))


def not_finite(tol: float, detail: str = "") -> Verdict:
    """The verdict on a state with NaN or inf in it, before anything is computed from it."""
    nan = math.nan
    return Verdict(Status.NOT_FINITE, math.inf, nan, nan, 0, nan, nan, tol, None, nan, detail)


def judge(per: np.ndarray, spread, is_open: np.ndarray, finite, tol: float, floor_of: Callable[[], Any],
          force_scale, heat_scale, contacts: Any, overlap, complete: bool | np.ndarray = True,
          detail: str = "") -> Verdict:
    """The verdict from what a model computed at its state: the acceptance rule, written once.

    ``per``: each particle's residual relative to the state's own force and
    heat scales (axis 0: particles); ``spread``: the scaled spread of
    quantities that must agree at equilibrium (0 where none must);
    ``is_open`` (axis 0: contacts): contacts that break the load path;
    ``finite``: the state was finite; ``floor_of()``: the scaled residual
    rounding alone leaves at this state, called only where the residual is
    above ``tol``; ``complete``: False where a closed contact was left out of
    the solved set (``Status.INCOMPLETE``). ``force_scale`` (N),
    ``heat_scale`` (W), ``contacts`` and ``overlap`` (m) are recorded;
    ``detail`` words the failing item (see ``Verdict``). Trailing axes: a batch.
    """
    res = per.max(0)
    closed = ~is_open.any(0)
    if np.ndim(res) == 0:
        return _judge_one(per, res, spread, is_open, bool(closed), bool(finite), tol, floor_of, force_scale,
                          heat_scale, contacts, overlap, bool(complete), detail)
    finite = finite & np.isfinite(res) & np.isfinite(spread)
    big = np.maximum(res, spread)
    # complete is True for every chain: leave it out of the arithmetic (numpy's bool & a Python bool costs ~1 us)
    judged = finite & closed if complete is True else finite & closed & complete
    passed = judged & (big <= tol)
    above = judged & ~passed
    floor = math.nan if np.ndim(above) == 0 else np.full(np.shape(above), math.nan)
    if above.any() if np.ndim(above) else above:
        floor = _pick(above, floor_of(), floor)
    at_floor = above & (big <= floor)
    # the first that holds, in this order, names the verdict
    status = _pick(res >= spread, Status.RESIDUAL, Status.SPREAD)
    steps = [(at_floor, Status.IMPRECISE), (at_floor & (big <= FLOOR_LIMIT), Status.AT_FLOOR),
             (passed, Status.CONVERGED), (~closed, Status.CONTACT_OPEN)]
    if complete is not True:
        steps.append((np.logical_not(complete), Status.INCOMPLETE))
    steps.append((~finite, Status.NOT_FINITE))
    for cond, name in steps:
        status = _pick(cond, name, status)
    worst = _pick(closed, per.argmax(0), is_open.argmax(0))  # argmax finds a NaN first: the bad particle
    res = _pick(finite, res, math.inf)
    if np.ndim(status) == 0:
        return Verdict(Status(int(status)), float(res), float(spread), float(floor), int(worst),
                       float(force_scale), float(heat_scale), tol, contacts, float(overlap), detail)
    return Verdict(status, res, spread, floor, worst, force_scale, heat_scale, tol, contacts, overlap, detail)


def _judge_one(per: np.ndarray, res, spread, is_open: np.ndarray, closed: bool, finite: bool, tol: float,
               floor_of: Callable[[], Any], force_scale, heat_scale, contacts: Any, overlap, complete: bool,
               detail: str) -> Verdict:
    """``judge`` for one state: the same tests in the same order, on Python numbers (on a short chain
    numpy's scalar machinery costs more than the tests themselves). ``res`` and ``spread`` may be NaN
    (numpy's max and maximum propagate it); the first test that holds names the verdict."""
    res, spread = float(res), float(spread)
    finite = finite and math.isfinite(res) and math.isfinite(spread)
    big = res if res >= spread else spread  # used only where both are finite
    floor = math.nan
    if not finite:
        status = Status.NOT_FINITE
    elif not complete:
        status = Status.INCOMPLETE
    elif not closed:
        status = Status.CONTACT_OPEN
    elif big <= tol:
        status = Status.CONVERGED
    else:
        floor = float(floor_of())
        if big <= floor:
            status = Status.AT_FLOOR if big <= FLOOR_LIMIT else Status.IMPRECISE
        else:
            status = Status.RESIDUAL if res >= spread else Status.SPREAD
    worst = int(per.argmax() if closed else is_open.argmax())  # argmax finds a NaN first: the bad particle
    return Verdict(status, res if finite else math.inf, spread, floor, worst, float(force_scale),
                   float(heat_scale), tol, contacts, float(overlap), detail)
