"""How a scene is solved: the methods, each selectable by name.

Every method returns unknowns (w, T); ``thermoopt.solve`` then verifies them
against the full per-particle residual in numpy before anything is returned.

- ``newton``: CasADi's Newton rootfinder (line search, sparse LU) on the full 2N system.
- ``kinsol``: SUNDIALS KINSOL through CasADi, line search, sparse direct solves.
- ``ipopt``: the square system as an NLP (zero objective, equality constraints).
- ``staggered``: positions minimise the elastic energy at frozen temperatures
  (Ipopt); at frozen contacts the heat balance is a series chain, solved
  directly; alternate until the full residual holds.
- ``reduced``: the exact two-unknown formulation on (F, Q) (``reduced.py``).
- ``scipy``: ``scipy.optimize.root`` (hybr, finite differences) on the same
  scaled residual, the baseline a user would otherwise write.
- ``auto``: decoupled closed form where exact; chains up to
  ``AUTO_NEWTON_MAX_N`` particles: CasADi Newton from the expansion start;
  else (or on failure) ``reduced``; else ``newton`` with continuation in dT.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import chain, contacts, continuation, reduced
from .errors import ContactLost, ConvergenceError, NoEquilibrium
from .result import ContinuationPath
from .system import structure, system


@dataclass
class Attempt:
    w: np.ndarray
    T: np.ndarray
    iterations: int
    model: str
    method: str
    path: ContinuationPath | None = None
    notes: list = field(default_factory=list)
    verified: tuple | None = None  # verify()'s answer for (w, T), when the method already ran it


def check(w, T, P, tol: float):
    """(ok, residual, reason): the verification every returned answer passes.

    Every value finite, every overlap positive, and both the scaled
    per-particle residual and the spread of the contact forces and heat
    flows (equal at equilibrium) within ``tol`` — or, in very long chains,
    within the double-precision floor (then ``reason`` says so). Otherwise
    ``reason`` says why the state fails; it is empty for a plain pass.
    """
    return verify(w, T, P, tol)[:3]


@np.errstate(over="ignore", invalid="ignore", divide="ignore")  # a bad state is rejected, not warned about
def verify(w, T, P, tol: float):
    """``check`` plus the contact state it computed (None if the state is not finite)."""
    w, T = np.asarray(w, float), np.asarray(T, float)
    if not (np.isfinite(w).all() and np.isfinite(T).all()):
        return False, math.inf, "the solver returned NaN or inf", None
    c = chain.contact_state(w, T, P)
    F, Q = c["F"], c["Q"]
    rF, rQ = chain.residual(w, T, P, c=c)
    res = float(max(np.abs(rF).max() / P["F_s"], np.abs(rQ).max() / P["Q_s"]))
    if not math.isfinite(res):
        return False, math.inf, "the residual is not finite", c
    open_ = np.flatnonzero(chain.law_of(P).is_open(c["gamma"], c["law_constants"]))
    if len(open_):
        return False, res, (f"contact {contact_name(open_[0], len(w))} is open (overlap {c['gamma'][open_[0]]:.3g} m): "
                            "the open-chain false root, not an equilibrium of the loaded chain"), c
    # Small per-particle residuals can still add up along a long chain: the spread of the
    # contact forces and heat flows (all equal at equilibrium) bounds the error of F and Q.
    spread = float(max(np.ptp(F) / P["F_s"], np.ptp(Q) / P["Q_s"]))
    worst = max(res, spread)
    if not worst <= tol:
        floor = chain.residual_floor(w, T, P, c)
        what = "residual" if res >= spread else "spread of the contact forces and heat flows"
        if worst <= floor:
            return True, res, (f"{what} {worst:.3g} is at the double-precision floor {floor:.3g} of this "
                               f"chain, above tol {tol:.3g}"), c
        return False, res, f"{what} {worst:.3g} above tolerance {tol:.3g}", c
    return True, res, "", c


def contact_name(j: int, n: int) -> str:
    if j == 0:
        return "wall-1 (cold wall - particle 1)"
    if j == n:
        return f"{n}-wall (particle {n} - hot wall)"
    return f"{j}-{j + 1}"


def start(P: dict, kind: str = "expansion") -> np.ndarray:
    """Scaled starting unknowns.

    ``expansion``: temperatures linear between the walls, radii expanded at
    them, and the force that the expanded chain carries in the gap; every
    contact then starts closed. ``cold``: the uniform cold state, the
    affine compression at t_cold (the start that finds the false root).
    """
    n = len(P["radius"])
    if kind == "cold":
        return chain.join(np.zeros(n), np.full(n, P["t_cold"]), P)
    T = reduced.linear_profile(P)
    C = reduced.Constants(P)
    if C.closes(T):
        # a power law: any force, since state_from_force scales the overlaps to close the gap exactly;
        # otherwise the force whose overlaps fill the gap, so that every contact starts on its own branch
        F = 1.0 if C.law.has(contacts.POWER_LAW) else C.force_for_length(C.need(T), C.radii(T))
    else:
        # the linear profile leaves the chain loose (near contact loss, or alpha < 0):
        # scan the force up from zero for one at which the chain closes (ContactLost if none)
        F = reduced._bracket_force(P, C)
        _, T = reduced.heat_at_force(F, P, T, C)
    return chain.join(reduced.state_from_force(F, T, P, C), T, P)


# ------------------------------------------------------------------ correctors
def _casadi_call(name: str, fn, *args, **kwargs):
    """Call a CasADi solver; its numerical failures (NaN, singular Jacobian) become ConvergenceError."""
    try:
        return fn(*args, **kwargs)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        why = lines[-1] if lines else "unknown error"
        raise ConvergenceError(f"{name} failed numerically: {why}", method=name, reason=why) from None


def _rootfinder_corrector(plugin: str, sys, tol: float, max_iter: int):
    rf = sys.rootfinder(plugin, tol, max_iter)

    def corrector(z0, P):
        z = np.array(_casadi_call(plugin, rf, z0, chain.parameter_vector(P))).ravel()
        stats = rf.stats()
        return z, int(stats.get("iter_count", stats.get("n_iter", 0)) or 0)

    return corrector


def _ipopt_corrector(sys, tol: float, max_iter: int):
    nlp = sys.ipopt(tol, max_iter)

    def corrector(z0, P):
        sol = _casadi_call("ipopt", nlp, x0=z0, p=chain.parameter_vector(P), lbg=0, ubg=0)
        return np.array(sol["x"]).ravel(), int(nlp.stats().get("iter_count", 0))

    return corrector


def _staggered_corrector(sys, tol: float, max_iter: int):
    """Alternate energy minimisation over positions and the direct heat solve."""
    emin = sys.energy_minimiser(min(tol * 1e-2, 1e-12), 200)

    def corrector(z0, P):
        n = len(P["radius"])
        v, tau = z0[0::2].copy(), z0[1::2].copy()
        p = chain.parameter_vector(P)
        it = 0
        for it in range(1, max_iter + 1):
            sol = emin(x0=v, p=np.concatenate([tau, p]))
            v = np.array(sol["x"]).ravel()
            w, T = P["ell"] * v, P["t_cold"] + P["T_s"] * tau
            G = chain.contact_state(w, T, P)["G"]
            if P["h_cold"] == 0 or P["h_hot"] == 0:
                T_new = np.full(n, P["t_hot"] if P["h_cold"] == 0 else P["t_cold"])
            else:
                Q = (P["t_hot"] - P["t_cold"]) / np.sum(1 / G)
                T_new = P["t_cold"] + np.cumsum(Q / G[:-1])
            tau = (T_new - P["t_cold"]) / P["T_s"]
            if chain.residual_norm(w, T_new, P) <= tol * 0.1:
                break
        z = np.empty(2 * n)
        z[0::2], z[1::2] = v, tau
        return z, it

    return corrector


def _scipy_corrector(tol: float, max_iter: int):
    from scipy.optimize import root

    def corrector(z0, P):
        sol = root(lambda z: chain.scaled_residual(z, P), z0, method="hybr",
                   options={"xtol": 1e-14, "maxfev": max_iter * (len(z0) + 1)})
        return np.asarray(sol.x), int(sol.nfev)

    return corrector


def corrector_for(method: str, scene, tol: float, max_iter: int):
    """The corrector (z0, P) -> (z, iterations) of a full-system method, and its system."""
    sys = system(*structure(scene))
    # ask the backends for no more than double precision can give this chain (see chain.residual_floor)
    inner = min(tol, max(tol * 1e-2, 2 * scene.n * 2.2e-16 * max(scene.t_cold, scene.t_hot) / max(abs(scene.dT), 1.0)))
    if method in ("newton", "kinsol", "fast_newton"):
        return _rootfinder_corrector(method, sys, inner, max_iter), sys
    if method == "ipopt":
        return _ipopt_corrector(sys, inner, max_iter), sys
    if method == "staggered":
        return _staggered_corrector(sys, tol, max_iter), sys
    if method == "scipy":
        return _scipy_corrector(inner, max_iter), sys
    raise ValueError(method)


# ------------------------------------------------------------------ methods
def full(method: str, scene, P: dict, opts: dict) -> Attempt:
    """A full-system method: direct solve from the start, else continuation in dT (or strain)."""
    tol, max_iter = opts["tol"], opts["max_iter"]
    corrector, sys = corrector_for(method, scene, tol, max_iter)
    accept = lambda z, PP: check(*chain.split(z, PP), PP, tol)
    guess = opts.get("guess")
    z0 = chain.join(guess[0], guess[1], P) if guess is not None else start(P, opts.get("start", "expansion"))
    try:
        z, it = corrector(z0, P)
        w, T = chain.split(z, P)
        verdict = verify(w, T, P, tol)
    except ConvergenceError as exc:  # the backend itself failed (e.g. a singular Jacobian)
        it, verdict = exc.info.get("iterations", 0) or 0, (False, math.inf, str(exc), None)
    ok, res, why = verdict[:3]
    if ok:
        return Attempt(w, T, iterations=it, model="full", method=method, verified=verdict)
    mode = opts["continuation"]
    if mode == "none":
        raise ConvergenceError(f"{method} did not converge from the start ({why}) and continuation is off",
                               method=method, iterations=it, residual=res, reason=why, model="full")
    reduced.require_equilibrium(P)  # ContactLost, with the shortfall, where none exists
    notes = [f"{method} from the start failed ({why}); continued in "
             + ("dT" if mode in ("auto", "dT") else "strain")]
    z, path, it2 = continue_from_closed_form(method, scene, P, mode, corrector, sys, accept)
    return Attempt(*chain.split(z, P), iterations=it + it2, model="full", method=f"{method}+continuation",
                   path=path, notes=notes)


def continue_from_closed_form(method, scene, P, mode, corrector, sys, accept):
    """Continuation in dT from dT = 0 (exact), or first in dT at a large strain and then in strain."""
    if mode == "strain":
        alpha = float(np.max(np.abs(P["alpha"])))
        eps_hi = min(0.5, max(P["strain"], 3 * alpha * abs(P["t_hot"] - P["t_cold"]) + P["strain"]))
        P_hi = dict(P, strain=eps_hi)
        z, _, it1 = _dT_path(P_hi, corrector, sys, accept)
        z, path, it2 = continuation.follow(sys, corrector, accept, P, "strain", eps_hi, z)
        return z, path, it1 + it2
    return _dT_path(P, corrector, sys, accept)


def _dT_path(P, corrector, sys, accept):
    P0 = dict(P, t_hot=P["t_cold"])
    F, Q, T = reduced.decoupled(P0)
    z0 = chain.join(reduced.state_from_force(F, T, P0), T, P0)
    return continuation.follow(sys, corrector, accept, P, "t_hot", P["t_cold"], z0)


def reduced_method(scene, P: dict, opts: dict) -> Attempt:
    guess = opts.get("guess")
    T0 = None if guess is None else guess[1]
    F, Q, T, it = reduced.solve(P, opts["tol"], opts["max_iter"], T0=T0)
    model = "decoupled" if reduced.is_decoupled(P) else "reduced"
    return Attempt(reduced.state_from_force(F, T, P), T, iterations=it, model=model, method="reduced")


#: Up to this many particles ``auto`` tries CasADi's Newton first (compiled
#: residual and Jacobian beat the numpy march on short chains).
AUTO_NEWTON_MAX_N = 400


def auto(scene, P: dict, opts: dict) -> Attempt:
    """Decoupled closed form where exact; short chains: Newton from the expansion start;
    then the reduced march; else Newton with continuation in dT."""
    invertible = chain.law_of(P).has(contacts.INVERTIBLE)  # the closed form, the start and the march need it
    if invertible and reduced.is_decoupled(P):
        a = reduced_method(scene, P, opts)
        a.method = "auto:decoupled"
        return a
    loose = invertible and not reduced.Constants(P).closes(reduced.linear_profile(P))
    if len(P["radius"]) <= AUTO_NEWTON_MAX_N and not loose:  # a loose start goes to the scan below, once
        try:
            a = full("fast_newton", scene, P, dict(opts, continuation="none",
                                                   start=opts.get("start", "expansion")))
            a.method = "auto:newton"
            return a
        except NoEquilibrium:
            pass  # not a proof that none exists: the reduced march below decides
    try:
        if not invertible:
            raise ConvergenceError("the reduced march needs an invertible contact law", method="reduced")
        a = reduced_method(scene, P, opts)
        a.verified = verify(a.w, a.T, P, opts["tol"])  # solve() reuses it: verified once
        ok, res, why = a.verified[:3]
        if ok:
            a.method = "auto:reduced"
            return a
        reason = why
    except ConvergenceError as exc:
        reason = str(exc)
    a = full("newton", scene, P, dict(opts, continuation="dT"))
    a.method = "auto:" + a.method
    a.notes.append(f"the reduced march did not verify ({reason}); used newton")
    return a


def run(method: str, scene, P: dict, opts: dict) -> Attempt:
    if method == "auto":
        return auto(scene, P, opts)
    if method == "reduced":
        return reduced_method(scene, P, opts)
    return full(method, scene, P, opts)
