"""Many scenes of one structure at once: the batched solver behind sweeps.

A *batch* is B scenes with the same number of particles and the same perfect
(h = inf) walls. Its parameters use the layout of ``chain.parameters`` with a
trailing scene axis: scalars have shape (B,), per-particle arrays (N, B) or
(N, 1) (the same for every scene). The physics is the engine's: contact laws
from ``laws``, the exact chain relations of ``reduced`` and the residual of
``chain``, all of which accept such arrays.

Three tiers, each one verified by the full per-particle residual in numpy:

1. ``fixed_point``: the exact reduced model as an explicit fixed point on the
   temperature profile. At given temperatures the force follows in closed
   form (every overlap is c_j F^(2/3), and they must fill the gap), the heat
   flow is a series of conductances, and marching it from the cold wall gives
   new temperatures. Temperatures enter only through the thermal growth of
   the radii, so the map contracts strongly: 4-9 sweeps over the whole batch
   at once, no Python loop over scenes.
2. ``newton``: CasADi's Newton rootfinder on the full 2N system, mapped over
   the scenes the fixed point did not settle (threads across cores), each
   started from a converged neighbour's state.
3. the caller's per-scene fallback (``thermoopt.solve`` with continuation).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from . import chain, contacts, existence, laws
from .chain import half_sum as _half_sum, linear_profile
from .verify import Status, check

#: Fixed-point sweeps before a scene is handed to Newton.
FIXED_POINT_ITERS = 40
#: Newton iterations (mapped rootfinder calls) before a scene is handed to the per-scene fallback.
NEWTON_ITERS = 30

# CasADi Function objects are shared by every thread of a process; evaluate
# one at a time (the mapped call itself runs its own threads). Re-entrant:
# ``thermoopt.solve`` takes it too, and a sweep's fallback calls solve holding it.
_CASADI_LOCK = threading.RLock()


def casadi_lock() -> threading.RLock:
    """The lock held around every CasADi call made for a batch (and around per-scene fallbacks)."""
    return _CASADI_LOCK


def size(P: dict) -> int:
    """Number of scenes B in a batched parameter mapping."""
    return int(np.shape(P["strain"])[0])


def as_batch(P: dict) -> dict:
    """One scene's parameter mapping as a batch of one (arrays as (N, 1) views, scalars as (1,)),
    so that the single scene uses the batched code itself rather than a copy of it."""
    out = {}
    fields, history = chain.law_arrays(chain.law_of(P))
    for name, v in P.items():
        if name.startswith("_"):
            continue
        if name in chain.ARRAYS + fields + history:
            out[name] = np.asarray(v, dtype=float)[:, None]
        elif isinstance(v, (int, float, np.floating)):
            out[name] = np.array([float(v)])
        else:
            out[name] = v
    return out


def take(P: dict, idx) -> dict:
    """The sub-batch of scenes ``idx`` (an index array or boolean mask)."""
    out = {}
    per_item = chain.ARRAYS + sum(chain.law_arrays(chain.law_of(P)), ())  # arrays with a particle or contact axis
    for name, v in P.items():
        if name.startswith("_"):  # the engine's caches (e.g. material constants) belong to the full batch
            continue
        if name in per_item:
            out[name] = v if v.shape[1] == 1 else v[:, idx]
        elif np.ndim(v) == 0 or name == chain.KNOTS:  # a table's knot corrections: one set for the batch
            out[name] = v
        else:
            out[name] = v[idx]
    return out


# ---------------------------------------------------------------- scales
def scales(P: dict) -> dict:
    """``chain.scales_for`` for every scene of a batch: F_s (N), Q_s (W), ell (m), T_s (K).

    The same estimate, term by term, so that the scaled residual (and hence
    ``tol``) means exactly what it means for a single solve.
    """
    Rr, k, alpha = P["radius"], P["k"], P["alpha"]
    n = Rr.shape[0]
    Rm = np.mean(Rr, axis=0)
    dT = P["t_hot"] - P["t_cold"]
    T_s = np.maximum(np.abs(dT), 1.0)
    theta = 0.5 * (P["t_cold"] + P["t_hot"]) - P["t_ref"]
    eps = P["strain"]
    eps_s = np.maximum(eps + np.mean(alpha, axis=0) * theta, eps)
    gamma_s = 2 * Rm * eps_s
    Eg = np.mean(laws.ghost_modulus(P["E"], P["nu"]), axis=0)
    F_s = laws.hertz_force(Eg, Rm / 2, gamma_s)
    a = np.sqrt(gamma_s * Rr / 2)
    with np.errstate(divide="ignore"):
        resist = _wall_resistance(a[0], k[0], P["h_cold"])
        resist_hot = _wall_resistance(a[-1], k[-1], P["h_hot"])
    if n > 1:
        pairs = laws.pair_conductance(np.sqrt(gamma_s * Rm / 2), laws.harmonic_conductivity(k[:-1], k[1:]))
        r_chain = np.sum(1 / pairs, axis=0)
    else:
        r_chain = np.zeros_like(Rm)
    # an insulated wall carries no heat; scale by the conducting path alone
    one_insulated = np.isinf(np.maximum(resist, resist_hot))
    total = np.where(one_insulated, r_chain + np.minimum(resist, resist_hot), r_chain + resist + resist_hot)
    shape = np.shape(eps)
    bc = lambda v: np.broadcast_to(np.asarray(v, dtype=float), shape).copy()
    return {"F_s": bc(F_s), "Q_s": bc(T_s / total), "ell": bc(Rm * eps_s), "T_s": bc(T_s)}


def _wall_resistance(a, k, h):
    """1 / (wall conductance) (K/W); inf for an insulating wall (h = 0)."""
    if np.ndim(h) == 0 and math.isinf(float(h)):
        return 1 / laws.wall_conductance(a, k, math.inf)
    G = laws.wall_conductance(a, k, h)
    return np.where(h > 0, 1 / np.where(G > 0, G, 1.0), math.inf)


# ---------------------------------------------------------------- fixed point
def moduli(P: dict) -> np.ndarray:
    """E* (Pa) of every contact, (N+1, B or 1): ghost moduli at the walls, pair moduli between."""
    return chain.material_constants(P)["E_star"]


def conductances(P: dict, a: np.ndarray) -> np.ndarray:
    """Conductance (W/K) of every contact at contact radii ``a`` (N+1, B), as in ``chain.contact_state``."""
    return chain.conductances(a, P, chain.material_constants(P)["k_star"])


def _geometry(P, T, E_star):
    """Effective radii (N+1, B), overlap coefficients c_j = gamma_j / F^(2/3), and the gap to fill (m).

    The relations of ``reduced`` (every contact carries F, so gamma_j = c_j F^(2/3);
    the wall overlaps count half, since a wall moves by d while the
    sphere-ghost overlap changes by 2 d), with the thermal growth computed once.
    """
    th = chain.thermal_growth(P, T)
    R_star = chain.effective_radii(P["radius"] + th)
    c = chain.law_of(P).overlap(1.0, {"E_star": E_star, "R_star": R_star})
    need = P["strain"] * 2 * np.sum(P["radius"], axis=0) + 2 * np.sum(th, axis=0)
    return R_star, c, need


def force_at_temperatures(P: dict, T: np.ndarray, E_star=None) -> np.ndarray:
    """The chain force (N) at known temperatures, per scene; NaN where the chain does not span the gap
    (batched ``reduced.force_at_temperatures``)."""
    E_star = moduli(P) if E_star is None else E_star
    _, c, need = _geometry(P, T, E_star)
    with np.errstate(invalid="ignore"):
        F = (need / _half_sum(c)) ** chain.law_of(P).power
    return np.where(need > 0, F, np.nan)


def state_from_force(P: dict, F: np.ndarray, T: np.ndarray, E_star=None) -> np.ndarray:
    """Displacements w (N, B) (m) beyond the affine compression, from F and T (batched ``reduced.state_from_force``).

    As there, the overlaps are scaled by need/total (1 + a few rounding
    units) so that the chain closes on the hot wall exactly.
    """
    E_star = moduli(P) if E_star is None else E_star
    R_star, c, need = _geometry(P, T, E_star)
    gamma = chain.law_of(P).overlap(F, {"E_star": E_star, "R_star": R_star})
    total = _half_sum(gamma)
    with np.errstate(invalid="ignore", divide="ignore"):
        gamma = gamma * np.where(total > 0, need / np.where(total > 0, total, 1.0), 1.0)
    th = chain.thermal_growth(P, T)
    Rr, eps = P["radius"], P["strain"]
    steps = gamma[1:-1] - th[:-1] - th[1:] - eps * (Rr[:-1] + Rr[1:])
    w1 = gamma[0] / 2 - th[0] - eps * Rr[0]
    return w1 + np.concatenate((np.zeros((1,) + np.shape(w1)), np.cumsum(steps, axis=0)), axis=0)


def fixed_point(P: dict, T0: np.ndarray, max_iter: int = FIXED_POINT_ITERS):
    """Temperatures (N, B) at equilibrium by the explicit fixed point; (T, iterations, settled).

    Each scene stops updating once its profile changes by less than
    1e-13 T_s, so a scene's answer never depends on which other scenes share
    its batch. ``settled`` is False where the map did not settle (no closed
    load path, or expansion too strong for a contraction): those scenes go
    to Newton.
    """
    B = size(P)
    E_star = moduli(P)
    law = chain.law_of(P)
    T = np.array(np.broadcast_to(T0, (P["radius"].shape[0], B)), dtype=float)
    it = np.zeros(B, dtype=np.int64)
    settled = np.zeros(B, dtype=bool)
    dead = np.zeros(B, dtype=bool)
    prev = np.full(B, np.inf)
    thresh = 1e-13 * P["T_s"]
    dT = P["t_hot"] - P["t_cold"]
    insulated_cold = np.asarray(P["h_cold"] == 0)
    insulated_hot = np.asarray(P["h_hot"] == 0)
    any_insulated = bool(np.any(insulated_cold) or np.any(insulated_hot))
    active = np.arange(B)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for k in range(1, max_iter + 1):
            # work on the scenes still moving only: a batch whose scenes mostly
            # settled costs as little as the few left
            Pa = P if len(active) == B else take(P, active)
            Ta = T[:, active]
            Ea = E_star if E_star.shape[1] == 1 else E_star[:, active]
            R_star, c, need = _geometry(Pa, Ta, Ea)
            F = (need / _half_sum(c)) ** law.power
            G = conductances(Pa, law.radius_from_force(F, {"E_star": Ea, "R_star": R_star}))
            Q = dT[active] / np.sum(1 / G, axis=0)
            T_new = Pa["t_cold"] + np.cumsum(Q / G[:-1], axis=0)
            if any_insulated:
                # one insulated wall: no heat flows and the chain takes the other wall's temperature
                ic = insulated_cold if insulated_cold.ndim == 0 else insulated_cold[active]
                ih = insulated_hot if insulated_hot.ndim == 0 else insulated_hot[active]
                T_new = np.where(ic, Pa["t_hot"], np.where(ih, Pa["t_cold"], T_new))
            change = np.max(np.abs(T_new - Ta), axis=0)
            T[:, active] = T_new
            it[active] = k
            ok = change <= thresh[active]
            bad = ~np.isfinite(change) | ~(need > 0)
            # a map that stopped contracting will not settle in reasonable time: Newton's job
            stuck = (k > 4) & (change > 0.9 * prev[active])
            prev[active] = change
            settled[active[ok]] = True
            dead[active[(bad | stuck) & ~ok]] = True
            active = active[~(ok | bad | stuck)]
            if len(active) == 0:
                break
    return T, it, settled & ~dead


# ---------------------------------------------------------------- verification
def quantities(w: np.ndarray, T: np.ndarray, P: dict, c: dict | None = None) -> dict:
    """force (N), heat (W), stress (Pa), k_eff (W/(m K)) per scene, as ``chain.chain_quantities``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        q = chain.chain_quantities(w, T, P, c=c)
    return {k: np.asarray(q[k], dtype=float) for k in ("force", "heat", "stress", "k_eff")}


# ---------------------------------------------------------------- CasADi Newton
def parameter_matrix(P: dict) -> np.ndarray:
    """``chain.parameter_vector`` for every scene: shape (n_p, B), perfect walls as 0 (unused)."""
    B = size(P)
    n = P["radius"].shape[0]
    rows = []
    for s in chain.SCALARS:
        v = np.broadcast_to(np.asarray(P[s], dtype=float), (B,))
        rows.append(np.where(np.isinf(v), 0.0, v)[None, :])
    fields, history = chain.law_arrays(chain.law_of(P))
    for a in chain.ARRAYS + fields:
        rows.append(np.broadcast_to(P[a], (n, B)))
    for h in history:  # one value per contact
        rows.append(np.broadcast_to(P[h], (n + 1, B)))
    if P.get("tables"):  # the knot corrections of the tables, shared by the batch
        d = np.asarray(P.get(chain.KNOTS, np.zeros(chain.knot_count(P["tables"]))), dtype=float)
        rows.append(np.broadcast_to(d.reshape(len(d), -1), (len(d), B)))
    return np.ascontiguousarray(np.concatenate(rows, axis=0))


def join(w: np.ndarray, T: np.ndarray, P: dict) -> np.ndarray:
    """Scaled unknowns (2N, B), interleaved as ``chain.join``."""
    z = np.empty((2 * w.shape[0], w.shape[1]))
    z[0::2] = w / P["ell"]
    z[1::2] = (T - P["t_cold"]) / P["T_s"]
    return z


def split(z: np.ndarray, P: dict):
    """(w, T) from scaled unknowns (2N, B), as ``chain.split``."""
    return P["ell"] * z[0::2], P["t_cold"] + P["T_s"] * z[1::2]


_ROOTFINDERS: dict = {}


def _rootfinder(sys, tol: float):
    """One Newton iteration (line search) on the full system, as a CasADi rootfinder, per structure.

    Sparse QR, not the engine's LU: a start with a singular Jacobian then
    returns a useless step for that scene instead of an exception that would
    abort the whole mapped call.
    """
    key = (id(sys), tol)
    if key not in _ROOTFINDERS:
        import casadi as ca

        # NaN steps are expected (a scene wandering off); the numpy check reports them, not CasADi
        opts = {"abstol": tol, "abstolStep": 1e-300, "max_iter": 1, "linear_solver": "qr",
                "error_on_fail": False, "line_search": True, "show_eval_warnings": False}
        _ROOTFINDERS[key] = (sys, ca.rootfinder(f"rf_batch_{sys.n}", "newton", sys.residual, opts))
    return _ROOTFINDERS[key][1]


def _mapped(rf, z: np.ndarray, p: np.ndarray, threads: int) -> np.ndarray:
    """``rf`` on every column, mapped on threads; a column whose evaluation fails comes back NaN."""
    B = z.shape[1]
    try:
        fn = rf.map(B, "thread", max(1, int(threads))) if B > 1 else rf
        return np.asarray(fn(z, p)).reshape(z.shape)
    except RuntimeError:
        if B == 1:
            return np.full(z.shape, np.nan)
        h = B // 2  # find the scene that failed; the others keep their step
        return np.concatenate((_mapped(rf, z[:, :h], p[:, :h], threads), _mapped(rf, z[:, h:], p[:, h:], threads)),
                              axis=1)


def newton(sys, z0: np.ndarray, P: dict, tol: float, threads: int = 1, max_iter: int = NEWTON_ITERS):
    """CasADi Newton on the full system for every scene, mapped over the batch; (z, iterations, ok).

    One mapped rootfinder iteration per round (``rootfinder.map(B, "thread",
    threads)``), then every scene is verified in numpy; verified scenes leave
    the batch, so each row's iteration count is its own.
    """
    B = z0.shape[1]
    with _CASADI_LOCK:
        rf = _rootfinder(sys, tol * 1e-2)
    p = parameter_matrix(P)
    z = np.array(z0, dtype=float)
    it = np.zeros(B, dtype=np.int64)
    ok = np.zeros(B, dtype=bool)
    active = np.arange(B)
    for k in range(1, max_iter + 1):
        with _CASADI_LOCK:
            z_new = _mapped(rf, z[:, active], p[:, active], threads)
        z[:, active] = z_new
        it[active] = k
        Pa = take(P, active)
        good = check(*split(z_new, Pa), Pa, tol).ok
        ok[active[good]] = True
        finite = np.all(np.isfinite(z_new), axis=0)
        active = active[~good & finite]
        if len(active) == 0:
            break
    return z, it, ok


@dataclass
class Solution:
    """Verified states of a batch, per scene: ``ok``, and where ok, ``w`` (m), ``T`` (K), ``iterations``,
    ``residual`` (max per-particle residual relative to the scene's own F and Q) and ``quantities`` (force, heat, stress, k_eff);
    ``tier``: 1 fixed point, 2 Newton, 0 not solved (left to the caller's per-scene fallback);
    ``status``: the verifier's ``verify.Status`` code per scene (NO_EQUILIBRIUM where the existence
    test proves there is none); ``threshold``: the smallest strain with an equilibrium, where tested, and
    ``t_fold`` the mean temperature (K) there."""

    ok: np.ndarray
    w: np.ndarray
    T: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    quantities: dict
    tier: np.ndarray
    status: np.ndarray
    threshold: np.ndarray
    t_fold: np.ndarray


def _settle(P, T0):
    """Tier 1 on a batch: (w, T, iterations); verification follows for the whole batch."""
    T, it, _ = fixed_point(P, T0)
    with np.errstate(invalid="ignore", over="ignore"):
        w = state_from_force(P, force_at_temperatures(P, T), T)
    return w, T, it


def expansion_start(P: dict) -> np.ndarray:
    """Batched ``methods.start``: scaled unknowns (2N, B) with every contact closed.

    Temperatures linear between the walls, radii expanded at them, and the
    force the expanded chain carries in the gap; where that chain does not
    span the gap, the chain at the hotter wall's temperature.
    """
    T = linear_profile(P)
    F = force_at_temperatures(P, T)
    lost = ~np.isfinite(F)
    if lost.any():
        T = np.where(lost, np.maximum(P["t_cold"], P["t_hot"]), T)
        F = force_at_temperatures(P, T)
    with np.errstate(invalid="ignore"):
        return join(state_from_force(P, F, T), T, P)


def solve(P: dict, tol: float, seed: np.ndarray | None = None, sys=None, threads: int = 1) -> Solution:
    """Equilibria of every scene of a batch, each warm-started from its seed, a neighbour along the sweep.

    ``seed[i]``: the index (in this batch) of the scene whose solution starts
    scene i, or -1 (or i itself) for a seed, which starts from temperatures
    linear between its walls. Seeds are solved first; every other scene then
    starts from its seed's temperature profile, rescaled to its own walls.
    Scenes the fixed point does not verify go to the mapped CasADi Newton if
    ``sys`` is given (a ChainSystem, or a function returning one, called only
    if needed), started from the seed's state (or the expansion start).
    Scenes still unverified have ``ok = False``. Each scene's answer depends
    on itself and its seed only, never on the rest of the batch.
    """
    B = size(P)
    if not chain.law_of(P).has(contacts.ELASTIC, contacts.POWER_LAW):
        # the explicit force of the fixed point needs a power law, and a batch has no load history:
        # every scene goes to the caller's per-scene solve, which follows its load path
        n = P["radius"].shape[0]
        nan = np.full((n, B), np.nan)
        return Solution(ok=np.zeros(B, dtype=bool), w=nan, T=nan.copy(), iterations=np.zeros(B, dtype=np.int64),
                        residual=np.full(B, np.nan), quantities={k: np.full(B, np.nan) for k in
                                                                 ("force", "heat", "stress", "k_eff")},
                        tier=np.zeros(B, dtype=np.int64))
    seed = np.full(B, -1, dtype=np.int64) if seed is None else np.asarray(seed, dtype=np.int64)
    cold = (seed < 0) | (seed == np.arange(B))
    w = np.empty((P["radius"].shape[0], B))
    T = np.empty_like(w)
    it = np.zeros(B, dtype=np.int64)
    s = np.flatnonzero(cold)
    Ps = take(P, s)
    w[:, s], T[:, s], it[s] = _settle(Ps, linear_profile(Ps))
    ok_seed = np.zeros(B, dtype=bool)
    if len(s):
        ok_seed[s] = check(w[:, s], T[:, s], Ps, tol).ok
    rest = np.flatnonzero(~cold)
    if len(rest):
        Pr = take(P, rest)
        T0 = linear_profile(Pr)
        src = seed[rest]
        use = ok_seed[src]
        if use.any():
            # the seed's profile, as a fraction of its wall difference, on this scene's walls
            su = src[use]
            dn = (P["t_hot"] - P["t_cold"])[su]
            dr = (Pr["t_hot"] - Pr["t_cold"])[use]
            theta = np.where(dn != 0, (T[:, su] - P["t_cold"][su]) / np.where(dn != 0, dn, 1.0),
                             (T0[:, use] - Pr["t_cold"][use]) / np.where(dr != 0, dr, 1.0))
            T0[:, use] = Pr["t_cold"][use] + dr * theta
        w[:, rest], T[:, rest], it[rest] = _settle(Pr, T0)
    verdict = check(w, T, P, tol)
    ok = verdict.ok
    tier = np.where(ok, 1, 0)
    threshold, t_fold, none = existence_test(P, ~ok)
    if sys is not None and not (ok | none).all():
        idx = np.flatnonzero(~ok & ~none)
        sys = sys() if callable(sys) else sys  # built only when some scene needs it
        Pn = take(P, idx)
        z0 = expansion_start(Pn)
        src = seed[idx]
        warm = ~cold[idx] & ok[np.maximum(src, 0)]
        if warm.any():  # continuation: from the seed's equilibrium, in this scene's scaled unknowns
            z0[:, warm] = join(w[:, src[warm]], T[:, src[warm]], take(P, src[warm]))
        try_ = np.flatnonzero(np.all(np.isfinite(z0), axis=0))
        if len(try_):
            Pt = take(Pn, try_)
            z, it_n, ok_n = newton(sys, z0[:, try_], Pt, tol, threads=threads)
            wn, Tn = split(z, Pt)
            good = idx[try_[ok_n]]
            w[:, good], T[:, good], it[good], tier[good] = wn[:, ok_n], Tn[:, ok_n], it_n[ok_n], 2
            verdict = check(w, T, P, tol)  # every reported state passes the full check as it stands
            ok = verdict.ok
    q = quantities(w, T, P, c=verdict.contacts)
    status = np.where(none & ~ok, Status.NO_EQUILIBRIUM, verdict.status)
    return Solution(ok=ok, w=w, T=T, iterations=it, residual=verdict.residual, quantities=q,
                    tier=np.where(ok, tier, 0), status=status, threshold=threshold,
                    t_fold=t_fold)


def existence_test(P: dict, which: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(threshold, t_fold, none) per scene: the fold threshold of ``existence.threshold`` for the scenes
    ``which`` (NaN elsewhere), the mean temperature (K) there, and True where the scene's strain does not
    exceed it (no equilibrium at all).

    Vectorised over those scenes, and the same criterion as a single solve's ContactLost, so a
    sweep's no-equilibrium rows cost about as much as its solved ones and say the same.
    """
    B = size(P)
    threshold, t_fold = np.full(B, np.nan), np.full(B, np.nan)
    none = np.zeros(B, dtype=bool)
    idx = np.flatnonzero(which)
    if len(idx):
        Pi = take(P, idx)
        eps_min, _, T = existence.threshold(Pi)
        threshold[idx], t_fold[idx] = eps_min, np.mean(T, axis=0)
        none[idx] = ~(np.asarray(Pi["strain"]) > eps_min)
    return threshold, t_fold, none
