"""Exact smaller models: the decoupled closed form and the two-unknown march on (F, Q).

In a chain every contact carries the same force F and the same heat flow Q
(MODEL.md, "Equilibrium"). Given (F, Q), the contact radii follow from the
force, the temperatures from marching the heat flow from the cold wall, and
the overlaps (hence positions) from the force: two end conditions at the hot
wall (its heat flow and its position) remain. This is exact for any chain,
mixed or not, and costs O(N) per evaluation. Everything here is numpy and
uses the same contact laws as the CasADi models.
"""
from __future__ import annotations

import math

import numpy as np

from . import contacts, existence
from .chain import (at_temperature, conductances, effective_radii, half_sum, law_constants, law_of, linear_profile,
                    material_constants, thermal_growth)
from .errors import ContactLost, ConvergenceError

_FIXED_POINT_ITERS = 200
_EPS = np.finfo(float).eps


class Constants:
    """State-independent per-contact constants of a parameter set (moduli, conductivities) and its law.

    The march needs a law that inverts force to overlap (``contacts.INVERTIBLE``);
    where the law is also a power law the chain force at given temperatures is explicit.
    """

    def __init__(self, P: dict):
        self.P = P
        mc = material_constants(P)
        self.mc = mc
        self.E_star, self.k_star = mc["E_star"], mc["k_star"]
        self.growth = P["radius"] * P["alpha"]  # dR/dT (m/K)
        self.L0 = mc["L0"]
        self.law = law_of(P)

    def radii(self, T):
        """Effective radius R* (m) of every contact at temperatures T (a tabulated alpha integrated)."""
        return effective_radii(self.P["radius"] + thermal_growth(self.P, T))

    def overlaps(self, F, R_star):
        """Overlap (m) of every contact when each carries force F (N)."""
        return self.law.overlap(F, self.constants(R_star))

    def constants(self, R_star, T=None) -> dict:
        """The law's per-contact constants at effective radii ``R_star`` (m): E*, R*, material fields, history.

        ``T`` (K): where the properties are tabulated, E* and the law's fields are taken at these
        temperatures (the march itself uses the constant ones: it only serves constant scenes, but the
        test whether a chain spans the gap at given temperatures serves table scenes too).
        """
        if T is not None and self.P.get("tables"):
            Pt = at_temperature(self.P, T)
            mc = material_constants(Pt)
            return law_constants(Pt, mc, mc["E_star"], R_star)
        return law_constants(self.P, self.mc, self.E_star, R_star)

    def conductances(self, F, T, R_star=None):
        """Conductance (W/K) of every contact when each carries force F (N) (``R_star``: radii(T), if known)."""
        a = self.law.radius_from_force(F, self.constants(self.radii(T) if R_star is None else R_star))
        return conductances(a, self.P, self.k_star)

    def force_for_length(self, need: float, R_star, rel: float = 0.0) -> float:
        """The force (N) at which the overlaps (walls counted half) add up to ``need`` (m) > 0.

        Explicit for a power law (every overlap is c_j F^(1/power)); otherwise
        the total overlap is monotone in F and the root is bracketed in log F,
        to rounding or, with ``rel``, to that relative width (a start needs no more).
        """
        if self.law.has(contacts.POWER_LAW):
            c = self.overlaps(1.0, R_star)
            return float((need / half_sum(c)) ** self.law.power)
        total = lambda F: half_sum(self.overlaps(F, R_star)) - need
        lo, hi = 1e-300, 1.0
        while total(hi) < 0:
            lo, hi = hi, hi * 1e3
        for _ in range(200):  # bisection in log F: a factor 2^-200 of the bracket is far below rounding
            mid = math.sqrt(lo * hi)
            if not lo < mid < hi or hi <= lo * (1 + rel):
                break
            lo, hi = (mid, hi) if total(mid) < 0 else (lo, mid)
        return hi

    def slack(self, R_star, T=None) -> float:
        """Total overlap (m, walls counted half) at which every contact carries no force: 0 for Hertz,
        the plastic overlaps gamma_p of a plastically set chain (at temperatures ``T``, see ``constants``)."""
        if self.law.has(contacts.ELASTIC) or not self.law.has(contacts.INVERTIBLE):
            return 0.0  # an elastic law carries force at every positive overlap
        return float(half_sum(self.law.overlap(0.0 * self.E_star, self.constants(R_star, T))))

    def closes(self, T) -> bool:
        """True if the chain at temperatures T spans the gap with some force: it needs more overlap than its
        slack. Exact for tabulated properties too (radii, E* and p_y at T)."""
        return bool(self.need(T) > self.slack(self.radii(T), T))

    def need(self, T):
        """Total overlap (m, walls counted half) the gap requires at temperatures T."""
        return self.P["strain"] * self.L0 + 2 * float(np.sum(thermal_growth(self.P, T)))


def _constants(P, C):
    return Constants(P) if C is None else C


@np.errstate(over="ignore", invalid="ignore", divide="ignore")  # a diverging march is caught as non-finite
def march(F: float, Q: float, P: dict, T: np.ndarray, C: Constants | None = None):
    """Temperatures (K) of every particle when every contact carries F (N) and Q (W).

    Solved as a fixed point on the whole profile (T enters only through the
    radii, weakly: the contraction factor is about alpha dT / 3), vectorised;
    ``T`` is the starting profile. Returns (T, G, R_star): the N+1 conductances
    (W/K) and effective radii (m) at the returned T.
    """
    C = _constants(P, C)
    t_cold = P["t_cold"]
    # below this, changes are rounding noise of the cumulative sum
    floor = max(1e-15 * max(P["T_s"], 1.0), 4 * _EPS * math.sqrt(len(T)) * float(np.max(np.abs(T))))
    for _ in range(_FIXED_POINT_ITERS):
        G = C.conductances(F, T)
        T_new = t_cold + np.cumsum(Q / G[:-1])
        change = float(np.max(np.abs(T_new - T)))
        T = T_new
        if not math.isfinite(change):
            break
        if change <= floor:
            R_star = C.radii(T)
            return T, C.conductances(F, T, R_star), R_star
    raise ConvergenceError("the temperature march did not settle (expansion too strong for a fixed point)",
                           method="reduced", reason="march")


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def closure(F: float, Q: float, P: dict, T: np.ndarray, C: Constants | None = None):
    """End conditions at the hot wall, scaled: (geometry, heat), and the profile T."""
    C = _constants(P, C)
    T, G, R_star = march(F, Q, P, T, C)
    total = half_sum(C.overlaps(F, R_star))
    c_geom = (total - C.need(T)) / (2 * P["ell"])
    c_heat = (G[-1] * (P["t_hot"] - T[-1]) - Q) / P["Q_s"]
    return np.array([c_geom, c_heat]), T


def state_from_force(F: float, T: np.ndarray, P: dict, C: Constants | None = None) -> np.ndarray:
    """Displacements w (m) beyond the affine compression, from F and T (marched from the cold wall).

    The overlaps are scaled by need/total (a factor 1 + O(N eps)) so that the
    chain closes on the hot wall exactly: F itself is resolved only to one
    rounding unit, which a long chain amplifies N-fold in its total length.
    """
    C = _constants(P, C)
    if C.law.has(contacts.INVERTIBLE):
        gamma = C.overlaps(F, C.radii(T))
    else:  # no inverse to take the overlaps from: equal ones, scaled below to close the gap (a start)
        gamma = np.ones(len(T) + 1)
    total = half_sum(gamma)
    if total > 0:
        gamma = gamma * (C.need(T) / total)
    th = thermal_growth(P, T)
    Rr, eps = P["radius"], P["strain"]
    steps = gamma[1:-1] - th[:-1] - th[1:] - eps * (Rr[:-1] + Rr[1:])
    w1 = gamma[0] / 2 - th[0] - eps * Rr[0]
    w = w1 + np.concatenate(([0.0], np.cumsum(steps)))
    if C.law.has(contacts.ELASTIC):
        return w
    # The overlaps add up to the gap only to the rounding of the total (eps times strain times the chain's
    # length), and all of it lands on the hot wall's overlap, where a plastically set contact's elastic part
    # (gamma - gamma_p) is a small difference: a law with history spreads that remainder evenly over the
    # contacts (at N = 1000 past yield the force spread it left failed verification)
    miss = 2 * (th[-1] + eps * Rr[-1] - w[-1]) - gamma[-1]
    return w + (miss / (2 * len(w))) * np.arange(1, len(w) + 1)


def lost(P: dict, C: Constants, T: np.ndarray) -> ContactLost:
    """ContactLost where the chain at temperatures T (independent of F) cannot span the gap: the strain
    must make up for the thermal contraction and for the plastic set of the contacts (their slack)."""
    return existence.lost(P, P["strain"] + (C.slack(C.radii(T), T) - C.need(T)) / C.L0, T)


def force_at_temperatures(T: np.ndarray, P: dict, C: Constants | None = None, rel: float = 0.0) -> float:
    """The chain force (N) at known temperatures: explicit, since gamma_j = c_j F^(2/3) (else to ``rel``,
    see ``Constants.force_for_length``).

    Raises ContactLost when the chain at these temperatures no longer spans the gap.
    """
    C = _constants(P, C)
    need = C.need(T)
    if not need > C.slack(C.radii(T), T):
        raise lost(P, C, T)
    return C.force_for_length(need, C.radii(T), rel)


def series_heat(F: float, P: dict, T: np.ndarray, C: Constants | None = None):
    """Heat flow (W) and profile of the series chain with conductances frozen at (F, T)."""
    C = _constants(P, C)
    G = C.conductances(F, T)
    Q = (P["t_hot"] - P["t_cold"]) / float(np.sum(1 / G))
    return Q, P["t_cold"] + np.cumsum(Q / G[:-1])


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def series_march(F: float, P: dict, T: np.ndarray, C: Constants | None = None):
    """(Q, T, R_star): the heat flow (W) and profile (K) at force F (N) with the heat end condition met.

    A fixed point of the series chain: Q = dT / sum(1/G) and T = t_cold + Q cumsum(1/G) at the
    conductances of the current profile. T enters only through the radii's expansion, and a uniform
    change of every conductance leaves the profile as it is, so this settles at least as fast as
    ``march``; the hot wall's heat balance holds to rounding (its polish is ``closure``'s).
    """
    C = _constants(P, C)
    t_cold, dT = P["t_cold"], P["t_hot"] - P["t_cold"]
    floor = max(1e-15 * max(P["T_s"], 1.0), 4 * _EPS * math.sqrt(len(T)) * float(np.max(np.abs(T))))
    for _ in range(_FIXED_POINT_ITERS):
        R_star = C.radii(T)
        r = 1 / C.conductances(F, T, R_star)
        Q = dT / float(np.sum(r))
        T_new = t_cold + Q * np.cumsum(r[:-1])
        change = float(np.max(np.abs(T_new - T)))
        T = T_new
        if not math.isfinite(change):
            break
        if change <= floor:
            return Q, T, C.radii(T)
    raise ConvergenceError("the series heat march did not settle (expansion too strong for a fixed point)",
                           method="reduced", reason="march")


def heat_at_force(F: float, P: dict, T: np.ndarray, C: Constants | None = None):
    """The heat flow Q (W) and profile T for a given force F: the heat end condition solved alone."""
    C = _constants(P, C)
    if P["h_cold"] == 0 or P["h_hot"] == 0:
        return 0.0, np.full(len(T), P["t_hot"] if P["h_cold"] == 0 else P["t_cold"])
    Q, T = series_heat(F, P, T, C)
    q = Q / P["Q_s"]
    for _ in range(60):
        c, T = closure(F, q * P["Q_s"], P, T, C)
        h = 1e-7 * max(1.0, abs(q))
        c2, _ = closure(F, (q + h) * P["Q_s"], P, T, C)
        step = -c[1] * h / (c2[1] - c[1])
        q += step
        if not abs(step) > 1e-14 * max(1.0, abs(q)):
            break
    T = march(F, q * P["Q_s"], P, T, C)[0]
    return q * P["Q_s"], T


def decoupled(P: dict) -> tuple[float, float, np.ndarray]:
    """Exact (F, Q, T) when temperatures do not depend on positions.

    That is when no particle expands (alpha = 0), when dT = 0 (T = t_cold
    throughout) or when a wall is insulating (no heat flows; T = the other
    wall's). Heat is then a linear series problem; the force is explicit.
    """
    n = len(P["radius"])
    C = Constants(P)
    if P["t_hot"] == P["t_cold"] or P["h_cold"] == 0 or P["h_hot"] == 0:
        T = np.full(n, P["t_hot"] if P["h_cold"] == 0 else P["t_cold"])
        return force_at_temperatures(T, P, C), 0.0, T
    T = np.full(n, float(P["t_ref"]))  # alpha = 0: radii and force do not depend on T
    F = force_at_temperatures(T, P, C)
    Q, T = series_heat(F, P, T, C)
    return F, float(Q), T


def is_decoupled(P: dict) -> bool:
    """True where temperatures cannot depend on positions: dT = 0, an insulated wall, or every alpha = 0
    (the scalar tests first: they are cheaper than the scan of alpha)."""
    return P["t_hot"] == P["t_cold"] or P["h_cold"] == 0 or P["h_hot"] == 0 or not np.asarray(P["alpha"]).any()


def solve(P: dict, tol: float, max_iter: int = 100, T0: np.ndarray | None = None,
          FQ0: tuple[float, float] | None = None):
    """(F, Q, T, iterations) of the coupled chain.

    Broyden's method on (log F, Q) with a finite-difference first Jacobian
    (refreshed when progress stalls) and backtracking (under a law with history,
    first the search in log F alone, ``_in_force``); F > 0 by construction,
    so the open-chain false root cannot be reached. Raises ContactLost where
    no closed load path exists. ``FQ0``: a starting (F (N), Q (W)).
    """
    if is_decoupled(P):
        F, Q, T = decoupled(P)
        return F, Q, T, 0
    C = Constants(P)
    if T0 is None and C.law.has(contacts.POWER_LAW, contacts.ELASTIC):
        settled = _fixed_point(P, C, tol)
        if settled is not None:
            return settled
    T = linear_profile(P) if T0 is None else np.array(T0, dtype=float)
    if FQ0 is None and not C.law.has(contacts.ELASTIC):
        settled = _in_force(P, C, tol, T, max_iter)
        if settled is not None:
            return settled
    if FQ0 is not None:
        F, Q = FQ0
    else:
        try:
            F = force_at_temperatures(T, P, C)
        except ContactLost:
            F = bracket_force(P, C)
        Q, T = series_heat(F, P, T, C)
    F_s, Q_s = P["F_s"], P["Q_s"]

    def fun(y, T):
        if not abs(y[0]) < 700:  # F beyond double range: no equilibrium lies there
            raise ConvergenceError("the force left the range of double precision", method="reduced",
                                   reason="overflow")
        return closure(F_s * math.exp(y[0]), y[1] * Q_s, P, T, C)

    def fd_jacobian(y, c, T):
        J = np.empty((2, 2))
        for i in range(2):
            h = 1e-7 * max(1.0, abs(y[i]))
            dy = y.copy()
            dy[i] += h
            J[:, i] = (fun(dy, T)[0] - c) / h
        return J

    y = np.array([math.log(F / F_s), Q / Q_s])
    c, T = fun(y, T)
    norm = float(np.max(np.abs(c)))
    J = fd_jacobian(y, c, T)
    fresh, it = True, 0
    for it in range(1, max_iter + 1):
        if norm <= tol * 1e-3:
            break
        try:
            step = -np.linalg.solve(J, c)
        except np.linalg.LinAlgError:
            step = None
        if step is not None and np.all(np.abs(step) <= 4 * _EPS * np.maximum(1.0, np.abs(y))):
            break  # below what double precision resolves in F and Q: at the rounding floor
        if step is not None and abs(step[0]) > 5:
            step = step * (5 / abs(step[0]))  # at most a factor e^5 in F per step
        accepted = False
        if step is not None and np.all(np.isfinite(step)):
            lam = 1.0
            while lam > 1e-4:
                y_try = y + lam * step
                try:
                    c_try, T_try = fun(y_try, T)
                    if np.all(np.isfinite(c_try)) and np.max(np.abs(c_try)) < norm:
                        accepted = True
                        break
                except ConvergenceError:
                    pass
                lam /= 4
        if not accepted:
            if fresh:
                break  # even an exact Jacobian step makes no progress: at the rounding floor
            J, fresh = fd_jacobian(y, c, T), True
            continue
        dy, dc = y_try - y, c_try - c
        J = J + np.outer(dc - J @ dy, dy) / float(dy @ dy)
        fresh = False
        y, c, T, norm = y_try, c_try, T_try, float(np.max(np.abs(c_try)))
    # what double precision resolves in the end conditions of a long chain (see chain.residual_floor)
    if not norm <= max(tol, _resolvable(P, len(T))):
        # Broyden stalled (near a fold of the end conditions, e.g. close to contact loss):
        # bracket the geometric end condition in F, with the heat condition solved inside
        try:
            F, Q, T, extra = _bracketed(P, C, tol)
            return F, Q, T, it + extra
        except (ContactLost, ConvergenceError):
            pass
    F, Q = F_s * math.exp(y[0]), y[1] * Q_s
    if FQ0 is None and F > 0 and Q != 0 and max(F_s / F, Q_s / abs(Q)) > 10:
        # near contact loss F and Q lie far below the pre-solve scales, on which tol says little
        # about the answer's own balance: polish on its own scales (as methods.own_scales does)
        P_own = dict(P, F_s=F, Q_s=abs(Q), ell=P["ell"] * min(1.0, (F / F_s) ** (2 / 3)))
        try:
            F2, Q2, T2, it2 = solve(P_own, tol, max_iter, T0=T, FQ0=(F, Q))
            return F2, Q2, T2, it + it2
        except (ContactLost, ConvergenceError):
            pass
    return F, Q, T, it


def _fixed_point(P: dict, C: Constants, tol: float):
    """(F, Q, T, iterations) by the explicit fixed point of ``batch`` on this scene as a batch of one,
    or None where it does not settle to the end conditions (Broyden takes over).

    At settled temperatures the force closes the gap exactly; the heat flow is then
    corrected once for the rounding of the march's cumulative sum (which a long chain
    amplifies at the hot wall), as the Broyden closure would.
    """
    from . import batch  # batch builds on this module

    Pb = batch.as_batch(P)
    T, it, ok = batch.fixed_point(Pb, batch.linear_profile(Pb))
    if not ok[0]:
        return None
    T = T[:, 0]
    try:
        F = force_at_temperatures(T, P, C)
    except ContactLost:
        return None
    Q, _ = series_heat(F, P, T, C)
    target = max(tol * 1e-3, _resolvable(P, len(T)))
    Q, T, c, count = _heat_polished(F, Q, P, T, C, target, 3)
    return (F, Q, T, int(it[0]) + count) if np.max(np.abs(c)) <= target else None


def _heat_polished(F: float, Q: float, P: dict, T: np.ndarray, C: Constants, target: float, tries: int):
    """(Q, T, c, closures): the hot wall's heat balance at force F corrected for the rounding of the march's
    cumulative sum (which a long chain amplifies there) by Newton on Q alone: T_N = t_cold + Q A in the
    march's own rounded sums, G frozen. Stops once the scaled end conditions ``c`` of (F, Q) are within
    ``target``, or after ``tries`` closures; Q, T are those ``c`` was evaluated at."""
    for k in range(tries):
        c, T = closure(F, Q, P, T, C)
        if np.max(np.abs(c)) <= target or k == tries - 1:
            return Q, T, c, k + 1
        G_N = C.conductances(F, T)[-1]
        A = (T[-1] - P["t_cold"]) / Q
        Q = Q + c[1] * P["Q_s"] / (G_N * A + 1)


def _in_force(P: dict, C: Constants, tol: float, T: np.ndarray, max_iter: int):
    """(F, Q, T, iterations) of a law with history by the geometric end condition alone, in log F, with the
    heat end condition met inside each evaluation (``series_march``); None where that does not settle to
    the end conditions (Broyden on both then takes over).

    At frozen history a yielded contact's force-overlap curve kinks at its largest overlap: the plastic
    loading line above, the stiffer Hertz unloading of R_p below, and the previous state of a path (the
    start) sits on those kinks. A Newton or Broyden step on (F, Q) predicts the unloading step many times
    too short there and, with the heat condition tightly coupled to F, stalls; in one unknown the geometric
    condition is monotone, so a secant search that brackets the root and then narrows it (Illinois)
    crosses the kinks in a few evaluations, each one march.
    """
    F_s = P["F_s"]
    target = tol * 1e-3

    def g(s, T):
        if not abs(s) < 700:
            raise ConvergenceError("the force left the range of double precision", method="reduced",
                                   reason="overflow")
        F = F_s * math.exp(s)
        Q, T, R_star = series_march(F, P, T, C)
        return (half_sum(C.overlaps(F, R_star)) - C.need(T)) / (2 * P["ell"]), Q, T

    try:
        F = force_at_temperatures(T, P, C, rel=1e-3)  # a start: the search below resolves F
    except ContactLost:
        return None
    evals = 0
    try:
        s0 = math.log(F / F_s)
        g0, Q, T = g(s0, T)
        evals += 1
        if abs(g0) > target:
            h = 1e-7 * max(1.0, abs(s0))
            g1, _, _ = g(s0 - math.copysign(h, g0), T)  # the slope on the side the root lies
            evals += 1
            slope = (g0 - g1) / math.copysign(h, g0)
            if not slope > 0:
                return None
            a = b = None  # a bracket: g(a) < 0 < g(b)
            s, gs = s0, g0
            step = -gs / slope
            while evals < max_iter:
                step = max(-5.0, min(5.0, step))
                s_new = s + step
                g_new, Q_new, T_new = g(s_new, T)
                evals += 1
                if not math.isfinite(g_new):
                    step /= 4
                    continue
                if (g_new > 0) != (gs > 0) or g_new == 0:
                    a, ga, b, gb = (s_new, g_new, s, gs) if g_new < 0 else (s, gs, s_new, g_new)
                    if not a < b:
                        return None  # a falling crossing: not the stable root (Broyden and the bracket decide)
                    s, gs, Q, T = s_new, g_new, Q_new, T_new
                    break
                # same side: a secant through the last two points, at least as far again (on a kink the
                # slope falls many times, so the secant alone would crawl)
                secant = -g_new * (s_new - s) / (g_new - gs) if g_new != gs else 2 * step
                step = secant if secant * step > 0 and abs(secant) > abs(step) else 2 * step
                s, gs, Q, T = s_new, g_new, Q_new, T_new
                if abs(gs) <= target:
                    break
            if a is not None and abs(gs) > target:
                state = [T]

                def narrowed(m):
                    gm, Q_m, state[0] = g(m, state[0])
                    return gm, Q_m, state[0]

                _, _, last, count = _illinois(narrowed, a, ga, b, gb, target, max_iter - evals)
                evals += count
                if last is not None:
                    s, gs, Q, T = last
            s0 = s
        F = F_s * math.exp(s0)
        Q, T, c, count = _heat_polished(F, Q, P, T, C, max(target, _resolvable(P, len(T))), 4)
        evals += count
        if not np.max(np.abs(c)) <= max(tol, _resolvable(P, len(T))):
            return None
    except ConvergenceError:
        return None
    return F, Q, T, evals


def _resolvable(P: dict, n: int) -> float:
    """What double precision resolves in the scaled end conditions of a chain of n (see chain.residual_floor)."""
    return 10 * n * _EPS * max(1.0, max(abs(P["t_cold"]), abs(P["t_hot"])) / P["T_s"])


def _geometry_at(F: float, P: dict, T: np.ndarray, C: Constants):
    """The geometric end condition (scaled) at force F with the heat end condition solved; and Q, T."""
    Q, T = heat_at_force(F, P, T, C)
    c, T = closure(F, Q, P, T, C)
    return c[0], Q, T


def _bracketed(P: dict, C: Constants, tol: float):
    """(F, Q, T, evaluations): the stable root (closure rising through zero with F) by Illinois in log F."""
    T = linear_profile(P)
    grid = np.linspace(-30, 12, 43)
    values = []
    for s in grid:
        try:
            g, _, T = _geometry_at(P["F_s"] * math.exp(s), P, T, C)
        except ConvergenceError:
            g = math.nan
        values.append(g)
    rising = [i for i in range(len(grid) - 1) if values[i] < 0 < values[i + 1]]
    if rising:
        i = rising[-1]
        a, b, ga, gb = grid[i], grid[i + 1], values[i], values[i + 1]
    else:  # near a fold the dip of s(F) below the strain can be narrower than the grid
        a, b = (v - math.log(P["F_s"]) for v in _rising_bracket(P))
        ga, gb = (_geometry_at(P["F_s"] * math.exp(v), P, T, C)[0] for v in (a, b))
        if not ga < 0 < gb:
            raise ConvergenceError("no bracket of the geometric end condition", method="reduced", reason="bracket")
    state = [T]

    def geometry(m):
        gm, _, state[0] = _geometry_at(P["F_s"] * math.exp(m), P, state[0], C)
        return (gm,)

    a, b, _, count = _illinois(geometry, a, ga, b, gb, tol * 1e-3, 200)
    F = P["F_s"] * math.exp(0.5 * (a + b))
    Q, T = heat_at_force(F, P, state[0], C)
    return F, Q, T, count + len(grid)


def _illinois(g, a: float, ga: float, b: float, gb: float, target: float, budget: int):
    """The root of g in (a, b), g(a) < 0 < g(b), by the Illinois method (regula falsi that halves the value
    kept at an end chosen twice running). ``g(m)`` returns a tuple whose first item is the value.

    Returns (a, b, last, evaluations): the final bracket (a = b = m where |g(m)| <= target) and
    ``last``, (m, *g(m)) of the last evaluation (None if none was made).
    """
    side, count, last = 0, 0, None
    while b - a > 1e-15 * max(1.0, abs(b)) and count < budget:
        m = (a * gb - b * ga) / (gb - ga)
        if not a < m < b:
            m = 0.5 * (a + b)
        last = (m, *g(m))
        gm = last[1]
        count += 1
        if abs(gm) <= target:
            return m, m, last, count
        if gm < 0:
            a, ga = m, gm
            if side == -1:
                gb /= 2
            side = -1
        else:
            b, gb = m, gm
            if side == 1:
                ga /= 2
            side = 1
    return a, b, last, count


def bracket_force(P: dict, C: Constants) -> float:
    """A force at which the chain closes, scanning upward from F -> 0; ContactLost if none does."""
    T = linear_profile(P)
    # Steady temperatures lie between the wall temperatures, which bounds the overlap the gap
    # can ever need; above the force whose overlaps exceed that bound the chain is surely closed.
    t_lo, t_hi = min(P["t_cold"], P["t_hot"]), max(P["t_cold"], P["t_hot"])
    growth = C.growth
    need_max = P["strain"] * C.L0 + 2 * float(np.sum(np.maximum(growth * (t_lo - P["t_ref"]),
                                                                 growth * (t_hi - P["t_ref"]))))
    if not need_max > 0:
        return _beyond_scan(P)
    T_big = np.where(growth >= 0, t_hi, t_lo)  # each sphere at its largest: the smallest overlap per force
    F_max = C.force_for_length(need_max, C.radii(T_big))
    s_max = math.log(2 * F_max / P["F_s"])
    first, closed_below = None, False
    for s in np.linspace(min(-30.0, s_max - 30), s_max, 43):
        F = P["F_s"] * math.exp(s)
        try:
            Q, T = heat_at_force(F, P, T, C)
            c, T = closure(F, Q, P, T, C)
        except ConvergenceError:
            continue
        if first is None:
            first = T
        if c[0] < 0:
            closed_below = True  # the gap is wider than the overlaps at this force
        elif closed_below:
            return F
    return _beyond_scan(P)


def _rising_bracket(P: dict) -> tuple[float, float]:
    """(log F_lo, log F_hi) around the stable equilibrium force: the fold's force (existence.threshold),
    where s(F) < strain, and a force above which s(F) > strain. ContactLost below the fold."""
    eps_min, F_min, T = existence.threshold(P)
    if not P["strain"] > eps_min:
        raise existence.lost(P, float(eps_min), T)
    return math.log(float(F_min)), math.log(float(existence.force_bound(P, P["strain"])))


def _beyond_scan(P: dict) -> float:
    """Where the upward scan finds no closing force: the fold decides. A force (N) on the rising branch
    at which the chain closes (s(F) >= strain), by bisection in log F; ContactLost below the fold."""
    lo, hi = _rising_bracket(P)
    T = linear_profile(P)
    for _ in range(100):
        if hi - lo <= 1e-13 * max(1.0, abs(hi)):
            break
        mid = 0.5 * (lo + hi)
        s, T = existence.strain_at_force(math.exp(mid), P, T)
        if s < P["strain"]:
            lo = mid
        else:
            hi = mid
    return math.exp(hi)


def require_equilibrium(P: dict) -> None:
    """Raise ContactLost (with the strain shortfall) if no closed load path exists."""
    if is_decoupled(P):
        decoupled(P)
        return
    bracket_force(P, Constants(P))
