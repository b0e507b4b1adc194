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

from . import chain, compiled, contacts, continuation, existence, fastpaths, reduced
from .errors import ContactLost, ConvergenceError, InvalidScene, NoEquilibrium
from .batch import casadi_lock
from .model import model_of, scene_parameter_vector, scene_parameters
from .result import ContinuationPath
from .verify import Status, Verdict, check


@dataclass
class Attempt:
    w: np.ndarray
    T: np.ndarray
    iterations: int
    model: str
    method: str
    path: ContinuationPath | None = None
    notes: list = field(default_factory=list)
    verified: Verdict | None = None  # verify.check's verdict on (w, T), when the method already ran it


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
        general = C.law.has(contacts.INVERTIBLE) and not C.law.has(contacts.POWER_LAW)
        F = C.force_for_length(C.need(T), C.radii(T)) if general else 1.0
    else:
        # the linear profile leaves the chain loose (near contact loss, or alpha < 0):
        # scan the force up from zero for one at which the chain closes (ContactLost if none)
        F = reduced.bracket_force(P, C)
        T, _ = existence.heat_at_force(F, P, T)  # the series fixed point: robust at any force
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


def _inner_tol(P: dict, tol: float) -> float:
    """What to ask of a backend: no more than double precision can give this chain (see chain.residual_floor)."""
    n = len(P["radius"])
    dT = abs(P["t_hot"] - P["t_cold"])
    inner = max(tol * 1e-2, 2 * n * 2.2e-16 * max(P["t_cold"], P["t_hot"]) / max(dT, 1.0))
    # Rounded up to a quarter decade: each tolerance is a CasADi rootfinder built for it (0.6 s at
    # N = 1000), and along a path or a continuation dT changes at every step; a grid keeps the cache small.
    return min(tol, 10.0 ** (math.ceil(4.0 * math.log10(inner)) / 4.0))


def corrector_for(method: str, scene, tol: float, max_iter: int, P: dict | None = None):
    """The corrector (z0, P) -> (z, iterations) of a full-system method, and its system."""
    sys = model_of(scene).casadi
    inner = _inner_tol(chain.parameters(scene, chain.scales_for(scene)) if P is None else P, tol)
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
def own_scales(corrector, tol: float):
    """``corrector`` followed, where its answer misses ``tol`` only on P's pre-solve scales, by a
    second pass on the answer's own F and Q (near contact loss F can be 1e-7 of the estimate, so an
    absolute tolerance in F_s units says nothing about the answer's own balance).

    Returns (corrector, verdict_of): the latter gives the verdict already computed for a state.
    """
    last: dict = {}

    def polished(z0, P):
        z, it = corrector(z0, P)
        v = check(*chain.split(z, P), P, tol)
        if v.status in (Status.RESIDUAL, Status.SPREAD):
            ratio = max(P["F_s"] / v.force_scale, P["Q_s"] / v.heat_scale)
            if math.isfinite(ratio) and ratio > 10:
                P_own = dict(P, F_s=v.force_scale, Q_s=v.heat_scale)
                z2, it2 = corrector(z, P_own)
                v2 = check(*chain.split(z2, P), P, tol)
                if v2.ok or v2.residual < v.residual:
                    z, v, it = z2, v2, it + it2
        last["z"], last["v"] = z, v
        return z, it

    def verdict_of(z, P):
        return last["v"] if last.get("z") is z else check(*chain.split(z, P), P, tol)

    return polished, verdict_of


def full(method: str, scene, P: dict, opts: dict) -> Attempt:
    """A full-system method: direct solve from the start, else continuation in dT (or strain)."""
    tol, max_iter = opts["tol"], opts["max_iter"]
    corrector, sys = corrector_for(method, scene, tol, max_iter, P)
    corrector, accept = own_scales(corrector, tol)
    guess = opts.get("guess")
    z0 = chain.join(guess[0], guess[1], P) if guess is not None else start(P, opts.get("start", "expansion"))
    try:
        z, it = corrector(z0, P)
        w, T = chain.split(z, P)
        verdict = accept(z, P)
        why = verdict.reason
    except ConvergenceError as exc:  # the backend itself failed (e.g. a singular Jacobian)
        it, verdict, why = exc.info.get("iterations", 0) or 0, None, str(exc)
    if verdict is not None and verdict.ok:
        return Attempt(w, T, iterations=it, model="full", method=method, verified=verdict)
    res = math.inf if verdict is None else verdict.residual
    mode = opts["continuation"]
    if mode == "none":
        raise ConvergenceError(f"{method} did not converge from the start ({why}) and continuation is off",
                               method=method, iterations=it, residual=res, reason=why, model="full")
    reduced.require_equilibrium(P)  # ContactLost, with the shortfall, where none exists
    notes = [f"{method} from the start failed ({why}); continued in "
             + ("dT" if mode in ("auto", "dT") else "strain")]
    z, path, it2 = continue_from_closed_form(method, scene, P, mode, corrector, sys, accept)
    w, T = chain.split(z, P)
    return Attempt(w, T, iterations=it + it2, model="full", method=f"{method}+continuation",
                   path=path, notes=notes, verified=accept(z, P))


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
    """From the closed form at dT = 0, at the cold wall's temperature or, where the chain is loose
    there (cooled below t_ref), at the hot wall's; then the other wall moves to its target."""
    closed_form = chain.law_of(P).has(contacts.INVERTIBLE, contacts.ELASTIC)
    for fixed, moving in (("t_cold", "t_hot"), ("t_hot", "t_cold")):
        P0 = dict(P, **{moving: P[fixed]})
        try:
            if closed_form:
                F, Q, T = reduced.decoupled(P0)
                z0 = chain.join(reduced.state_from_force(F, T, P0), T, P0)
            else:  # no closed form for this law: the uniform state at dT = 0, corrected there first
                z0, _ = corrector(start(P0), P0)
        except ContactLost:
            continue
        return continuation.follow(sys, corrector, accept, P, moving, P[fixed], z0)
    raise ConvergenceError("continuation in dT has no closed start: the isothermal chain is loose at both "
                           "wall temperatures", reason="no closed start", model="full")


def reduced_method(scene, P: dict, opts: dict) -> Attempt:
    model = model_of(scene)
    if not fastpaths.REDUCED.applies(model):
        raise InvalidScene(f"method 'reduced' needs {', '.join(fastpaths.REDUCED.missing(model))}, which the "
                           f"{model.law.name} law of this scene does not offer; use auto or newton",
                           key="solve.method")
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
    model = model_of(scene)
    if fastpaths.DECOUPLED.applies(model) and reduced.is_decoupled(P):
        a = reduced_method(scene, P, opts)
        a.method = "auto:decoupled"
        return a
    if _compiled_applies(model):
        a = _compiled(model, scene_parameter_vector(scene, P), P, opts)
        if a is not None:
            return a
    if not fastpaths.REDUCED.applies(model):  # the full system, with continuation where a direct solve fails
        mode = opts.get("continuation", "auto")  # an explicit choice (e.g. "none" on a load path) is kept
        a = full("newton", scene, P, dict(opts, continuation="dT" if mode == "auto" else mode))
        a.method = "auto:" + a.method
        return a
    loose = not reduced.Constants(P).closes(reduced.linear_profile(P))
    if len(P["radius"]) <= AUTO_NEWTON_MAX_N and not loose:  # a loose start goes to the scan below, once
        try:
            a = full("fast_newton", scene, P, dict(opts, continuation="none",
                                                   start=opts.get("start", "expansion")))
            a.method = "auto:newton"
            return a
        except NoEquilibrium:
            pass  # not a proof that none exists: the reduced march below decides
    try:
        a = reduced_method(scene, P, opts)
        a.verified = check(a.w, a.T, P, opts["tol"])  # solve() reuses it: verified once
        if a.verified.ok:
            a.method = "auto:reduced"
            return a
        reason = a.verified.reason
    except ConvergenceError as exc:
        reason = str(exc)
    a = full("newton", scene, P, dict(opts, continuation="dT"))
    a.method = "auto:" + a.method
    a.notes.append(f"the reduced march did not verify ({reason}); used newton")
    return a


def _compiled_applies(model) -> bool:
    """True where ``auto`` tries the compiled small-chain path (after the decoupled closed form)."""
    return model.n <= compiled.MAX_N and fastpaths.COMPILED.applies(model)


def build_native(scene, timeout: float = compiled.COMPILE_TIMEOUT) -> bool:
    """Build (or load) the generated C code of ``scene``'s compiled small-chain path now, waiting up to
    ``timeout`` s; True if its solves run it from now on. (Otherwise a structure's code is built in the
    background after ``compiled.NATIVE_AFTER`` solves.) Benchmarks call it, so that a repeated solve is
    timed on what it settles to."""
    model = model_of(scene)
    if not _compiled_applies(model):
        return False
    P = scene_parameters(scene)
    opts = scene.solve_options
    with casadi_lock():
        return compiled.compiled(model, _inner_tol(P, opts["tol"]), opts["max_iter"]).use_native(timeout)


def quiet(scene, P: dict, opts: dict) -> Attempt | None:
    """``auto``'s answer where its first choice is the compiled small-chain path running generated C code,
    which prints nothing (``solve`` then needs no capture of the backends' stderr); None where that is not
    ``auto``'s first choice, runs in CasADi's virtual machine, or fails (``auto`` then decides, as always)."""
    if opts["method"] != "auto":
        return None
    model = model_of(scene)
    if not _compiled_applies(model) or (fastpaths.DECOUPLED.applies(model) and reduced.is_decoupled(P)):
        return None
    return _compiled(model, scene_parameter_vector(scene, P), P, opts, native_only=True)


def _compiled(model, p: np.ndarray, P: dict, opts: dict, native_only: bool = False) -> Attempt | None:
    """The compiled small-chain path (``p``: P as a parameter vector); None where its answer does not verify
    (auto goes on), or with ``native_only`` where no generated C code runs it."""
    if opts.get("guess") is not None or opts.get("start", "expansion") != "expansion":
        return None
    tol = opts["tol"]
    try:
        fn = compiled.compiled(model, _inner_tol(P, tol), opts["max_iter"])
        if native_only and not fn.native:
            return None
        z, it, w, T, c = fn(p)
    except RuntimeError:  # a numerical failure inside CasADi: the general path decides
        return None
    verdict = check(w, T, P, tol, contacts=c)  # the contact state at (w, T), evaluated with the solve
    if not verdict.ok:
        return None
    return Attempt(w, T, iterations=it, model="full", method="auto:newton", verified=verdict)


def run(method: str, scene, P: dict, opts: dict) -> Attempt:
    if method == "auto":
        return auto(scene, P, opts)
    if method == "reduced":
        return reduced_method(scene, P, opts)
    return full(method, scene, P, opts)
