"""Whether a chain has an equilibrium at all: the fold of the equilibrium curve strain(F).

When every contact carries the force F (N), the contact radii follow from F
and the temperatures from the heat condition alone (a series chain whose
conductances depend on T only through the radii): neither depends on the
strain. The strain at which F is the equilibrium force is therefore

    s(F) = (overlaps at F, walls counted half  -  2 sum_m R_ref_m alpha_m (T_m(F) - t_ref)) / L0

and a scene has an equilibrium if and only if its strain exceeds
min over F > 0 of s(F). Where T does not depend on F (perfect walls,
alpha = 0, dT = 0, an insulated wall) s rises from its F -> 0 limit, which
is then the threshold. With a finite h the wall conductance (h pi a^2 in
series with 4 k a) changes the temperature profile with F, and s can dip
below that limit (a fold): between the fold and the limit a scene has two
equilibria, the stable one on the rising branch (F above the fold's), and
the F -> 0 limit overstates the threshold.

Written once with reductions over axis 0: one scene (arrays (N,), scalars)
or a batch (arrays (N, B) or (N, 1), scalars (B,)) as in ``batch.py``.
"""
from __future__ import annotations

import math

import numpy as np

from . import chain, contacts
from .errors import ContactLost

#: log-spaced forces of the coarse scan for the fold, and golden-section steps refining it
GRID = 28
GOLDEN_STEPS = 26
#: the scan spans this many e-folds of F below the largest force at which the fold can lie
SPAN = 46.0
_HEAT_ITERS = 60


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def heat_at_force(F, P: dict, T):
    """Temperatures (K) and heat flow Q (W) when every contact carries F (N): the series chain's fixed point.

    T enters the conductances only through the radii (contraction factor
    about alpha dT / 3); ``T`` is the starting profile. An insulated wall
    carries no heat: the chain takes the other wall's temperature.
    """
    mc = chain.material_constants(P)
    growth = P["radius"] * P["alpha"]
    t_cold, t_hot = P["t_cold"], P["t_hot"]
    h_cold, h_hot = np.asarray(P["h_cold"]), np.asarray(P["h_hot"])
    insulated = (h_cold == 0) | (h_hot == 0)
    T = np.array(T, dtype=float)
    # s(F) needs T to alpha * dT_err relative: 1e-13 of T is far below what it resolves
    tiny = 1e-13 * np.maximum(np.abs(t_hot), np.abs(t_cold))
    Q = 0 * t_cold
    for _ in range(_HEAT_ITERS):
        R_star = chain.effective_radii(P["radius"] + growth * (T - P["t_ref"]))
        a = chain.law_of(P).radius_from_force(F, chain.law_constants(P, mc, mc["E_star"], R_star))
        G = chain.conductances(a, P, mc["k_star"])
        Q = np.where(insulated, 0.0, (t_hot - t_cold) / np.sum(1 / G, axis=0))
        T_new = t_cold + np.cumsum(Q / G[:-1], axis=0)
        T_new = np.where(h_cold == 0, t_hot, np.where(h_hot == 0, t_cold, T_new))
        change = np.max(np.abs(T_new - T), axis=0)
        T = T_new
        if not np.any(change > tiny):
            break
    return T, Q


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def strain_at_force(F, P: dict, T):
    """s(F): the strain at which F (N) is the equilibrium force; and the temperatures (K) there."""
    T, _ = heat_at_force(F, P, T)
    mc = chain.material_constants(P)
    growth = P["radius"] * P["alpha"]
    R_star = chain.effective_radii(P["radius"] + growth * (T - P["t_ref"]))
    total = chain.half_sum(chain.law_of(P).overlap(F, chain.law_constants(P, mc, mc["E_star"], R_star)))
    return (total - 2 * np.sum(growth * (T - P["t_ref"]), axis=0)) / mc["L0"], T


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def force_bound(P: dict, s0):
    """A force (N) above which s(F) exceeds ``s0`` at any temperatures between the walls.

    Overlaps at least c_min F^(2/3) (every sphere at its largest) and the
    thermal term at most its value with every sphere at the hotter (for
    alpha < 0 the colder) wall bound s(F) from below.
    """
    mc = chain.material_constants(P)
    growth = P["radius"] * P["alpha"]
    t_lo, t_hi = np.minimum(P["t_cold"], P["t_hot"]), np.maximum(P["t_cold"], P["t_hot"])
    th_max = 2 * np.sum(np.maximum(growth * (t_lo - P["t_ref"]), growth * (t_hi - P["t_ref"])), axis=0)
    T_big = np.where(growth >= 0, t_hi, t_lo)
    c = chain.law_constants(P, mc, mc["E_star"], chain.effective_radii(P["radius"] + growth * (T_big - P["t_ref"])))
    gap = np.maximum(mc["L0"] * s0 + th_max, 0.0)
    # where no dip is possible (gap 0), a bound of the size of the overlaps at the F -> 0 end is enough
    law = chain.law_of(P)
    return 2 * _force_for_length(law, c, np.maximum(gap, 1e-30 * mc["L0"] * chain.half_sum(law.overlap(1.0, c))))


def _force_for_length(law, c: dict, length):
    """The force (N, per scene) at which the overlaps, walls counted half, add up to ``length`` (m):
    explicit for a power law, else by doubling (the total overlap rises with F for an invertible law)."""
    if law.has(contacts.POWER_LAW):
        return (length / chain.half_sum(law.overlap(1.0, c))) ** law.power
    F = np.full(np.shape(length), 1e-30)
    for _ in range(2100):  # 1e-30 N * 2^2100 exceeds any force a double can hold
        short = chain.half_sum(law.overlap(F, c)) < length
        if not np.any(short):
            break
        F = np.where(short, 2 * F, F)
    return F


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def threshold(P: dict):
    """(eps_min, F_min, T): the smallest strain with an equilibrium, the force (N) and temperatures (K) there.

    A coarse log-spaced scan of s(F) below ``force_bound`` and a golden
    section around its smallest value; F_min is the scan's lowest force
    where s rises from its F -> 0 limit (no fold).
    """
    T = chain.linear_profile(P)
    F_top = force_bound(P, strain_at_force(1e-30 * P["F_s"], P, T)[0])
    F_top = force_bound(P, strain_at_force(F_top * math.exp(-SPAN), P, T)[0])
    lo, hi = np.log(F_top) - SPAN, np.log(F_top)
    best_s = np.full(np.shape(lo), np.inf)
    best_k = np.zeros(np.shape(lo), dtype=np.int64)
    best_T = T
    step = (hi - lo) / (GRID - 1)
    for k in range(GRID):
        s, T = strain_at_force(np.exp(lo + k * step), P, T)
        better = s < best_s
        best_s, best_k, best_T = np.where(better, s, best_s), np.where(better, k, best_k), np.where(better, T, best_T)
    # golden section on [k-1, k+1] around the scan's minimum (unimodal there at this resolution)
    a = lo + np.maximum(best_k - 1, 0) * step
    b = lo + np.minimum(best_k + 1, GRID - 1) * step
    g = (math.sqrt(5) - 1) / 2
    x1, x2 = b - g * (b - a), a + g * (b - a)
    s1, T1 = strain_at_force(np.exp(x1), P, best_T)
    s2, T2 = strain_at_force(np.exp(x2), P, best_T)
    for _ in range(GOLDEN_STEPS):
        left = s1 <= s2  # the minimum lies in [a, x2]; else in [x1, b]
        b, a = np.where(left, x2, b), np.where(left, a, x1)
        x1, x2 = np.where(left, x1, x2), np.where(left, x1, x2)
        s1, s2 = np.where(left, s1, s2), np.where(left, s1, s2)
        T1, T2 = np.where(left, T1, T2), np.where(left, T1, T2)
        xn = np.where(left, b - g * (b - a), a + g * (b - a))
        sn, Tn = strain_at_force(np.exp(xn), P, T1)
        x1, s1, T1 = np.where(left, xn, x1), np.where(left, sn, s1), np.where(left, Tn, T1)
        x2, s2, T2 = np.where(left, x2, xn), np.where(left, s2, sn), np.where(left, T2, Tn)
    eps_min = np.minimum(np.minimum(s1, s2), best_s)
    F_min = np.exp(np.where(s1 <= s2, x1, x2))
    return eps_min, F_min, np.where(s1 <= s2, T1, T2)


def message(strain: float, eps_min: float, T_mean: float, t_ref: float) -> str:
    """The one-line reason of a scene without equilibrium (the same for single solves and sweeps)."""
    short = eps_min - strain
    return (f"no equilibrium: thermal contraction frees the chain from the walls (mean {T_mean:.6g} K, t_ref "
            f"{t_ref:.6g} K); the strain {strain:.10g} falls short by {short:.3g} "
            f"(contact needs strain > {eps_min:.10g})")


def lost(P: dict, eps_min: float, T) -> ContactLost:
    """ContactLost for a single scene below its threshold ``eps_min``; ``info["shortfall"]`` = eps_min - strain."""
    return ContactLost(message(P["strain"], eps_min, float(np.mean(T)), P["t_ref"]),
                       shortfall=eps_min - P["strain"], threshold=eps_min, contact=None, status="NO_EQUILIBRIUM")
