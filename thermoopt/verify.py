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
    ``contacts``: the contact state computed (``chain.contact_state``).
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
                       tol=self.tol, contacts=c, overlap=float(self.overlap[i]))

    @property
    def reason(self) -> str:
        """One line: why the state fails, or at which floor it was accepted; empty for a plain pass."""
        if self.batched:
            raise ValueError("a batch verdict has one reason per scene: use verdict.at(i).reason")
        s, tol = self.status, self.tol
        if s == Status.CONVERGED:  # the usual case, asked on every solve: nothing to format
            return ""
        worst = max(self.residual, self.spread)
        what = "residual" if self.residual >= self.spread else "spread of the contact forces and heat flows"
        own = "of the answer's own force and heat flow"
        if s == Status.NOT_FINITE:
            return "the solver returned NaN or inf" if self.contacts is None else "the residual is not finite"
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
        return f"{what} {worst:.3g} {own} above tolerance {tol:.3g} (particle {self.worst + 1})"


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
    """Judge the state (w (m), T (K)) of parameters ``P`` at tolerance ``tol`` (relative).

    ``contacts``: the contact state of exactly this (w, T), where the method already evaluated it with the
    same laws (``compiled`` does, with its Newton); the full per-particle residual is then judged from it
    instead of being computed a second time. Without it, ``chain.contact_state`` computes it here."""
    w, T = np.asarray(w, dtype=float), np.asarray(T, dtype=float)
    finite = np.isfinite(w).all(0) & np.isfinite(T).all(0)
    if w.ndim == 1 and not finite:
        nan = math.nan
        return Verdict(Status.NOT_FINITE, math.inf, nan, nan, 0, nan, nan, tol, None, nan)
    c = chain.contact_state(w, T, P) if contacts is None else contacts
    F, Q, gamma = c["F"], c["Q"], c["gamma"]
    rF, rQ = chain.residual(w, T, P, c=c)
    F_s = F.max(0)  # forces are >= 0
    Q_s = heat_scale(c, T, P)
    per = np.maximum(np.abs(rF) / F_s, np.abs(rQ) / Q_s)
    res = per.max(0)
    spread = np.maximum((F_s - F.min(0)) / F_s, (Q.max(0) - Q.min(0)) / Q_s)
    g_min = gamma.min(0)
    # the law says when a contact carries nothing (Hertz: overlap <= 0; Thornton-Ning: at or below its plastic set)
    is_open = chain.law_of(P).is_open(gamma, c["law_constants"])
    closed = ~is_open.any(0)
    if w.ndim == 1:
        return _judge_one(w, T, P, c, tol, per, res, spread, F_s, Q_s, g_min, bool(closed), is_open)
    finite = finite & np.isfinite(res) & np.isfinite(spread)
    big = np.maximum(res, spread)
    passed = finite & closed & (big <= tol)
    above = finite & closed & ~passed
    floor = np.full(np.shape(above), math.nan)
    if above.any():
        floor = np.where(above, chain.residual_floor(w, T, P, c, F_s=F_s, Q_s=Q_s), floor)
    at_floor = above & (big <= floor)
    # the first that holds, in this order, names the verdict
    status = np.where(res >= spread, Status.RESIDUAL, Status.SPREAD)
    for cond, name in ((at_floor, Status.IMPRECISE), (at_floor & (big <= FLOOR_LIMIT), Status.AT_FLOOR),
                       (passed, Status.CONVERGED), (~closed, Status.CONTACT_OPEN), (~finite, Status.NOT_FINITE)):
        status = np.where(cond, name, status)
    worst = np.where(closed, per.argmax(0), is_open.argmax(0))  # argmax finds a NaN first: the bad particle
    res = np.where(finite, res, math.inf)
    return Verdict(status, res, spread, floor, worst, F_s, Q_s, tol, c, g_min)


def _judge_one(w, T, P: dict, c: dict, tol: float, per, res, spread, F_s, Q_s, g_min, closed: bool,
               is_open) -> Verdict:
    """The verdict of one scene from check's reductions: the batch's tests and order, on Python numbers
    (numpy's scalar machinery costs more than the tests themselves on a short chain).

    (w, T) are finite here; ``res`` and ``spread`` may be NaN (numpy's maximum and max propagate it)."""
    res, spread = float(res), float(spread)
    finite = math.isfinite(res) and math.isfinite(spread)
    big = res if res >= spread else spread  # used only where both are finite
    floor = math.nan
    if not finite:
        status = Status.NOT_FINITE
    elif not closed:
        status = Status.CONTACT_OPEN
    elif big <= tol:
        status = Status.CONVERGED
    else:
        floor = chain.residual_floor(w, T, P, c, F_s=F_s, Q_s=Q_s)
        if big <= floor:
            status = Status.AT_FLOOR if big <= FLOOR_LIMIT else Status.IMPRECISE
        else:
            status = Status.RESIDUAL if res >= spread else Status.SPREAD
    worst = int(per.argmax() if closed else is_open.argmax())  # argmax finds a NaN first: the bad particle
    return Verdict(status, res if finite else math.inf, spread, float(floor), worst, float(F_s), float(Q_s), tol,
                   c, float(g_min))
