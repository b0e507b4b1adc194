"""The two formulations that minimise a fit's cost 0.5 |(pred - data)/sigma|^2 from one start.

- ``_levenberg_marquardt`` (formulation "reduced"): bounded
  Levenberg-Marquardt over the free parameters only; every trial point is a
  verified equilibrium (``Problem.point``) with exact derivatives.
- ``_FullSpace`` (formulation "full"): one CasADi NLP for Ipopt over (state,
  parameters) with the per-particle equilibrium equations as equality
  constraints; its answer is re-verified by the engine's check.

Both judge optimality the same way (``_optimal``) and return a ``_Run``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import chain
from ..model import chain_model
from ..errors import InvalidScene, NoEquilibrium
from .problem import Point, Problem, weigh
from .parameters import knot_values

#: Largest change of the internal parameters in one Levenberg-Marquardt step.
MAX_STEP = 3.0


@dataclass
class _Run:
    """One start's outcome."""

    start: np.ndarray
    point: Point | None
    converged: bool
    iterations: int
    message: str = ""


def minimiser(prob: Problem, formulation: str, max_iter: int):
    """The minimisation of ``formulation`` ("reduced" or "full") from one start: (s0, wt, guess=None) -> _Run."""
    solver = _FullSpace(prob) if formulation == "full" else None

    def minimise(s0, wt_, guess=None):
        if solver is not None:
            return solver.run(s0, wt_, max_iter, guess)
        return _levenberg_marquardt(prob, s0, wt_, max_iter, guess)

    return minimise


def _levenberg_marquardt(prob: Problem, s0, wt, max_iter: int, guess: Point | None = None) -> _Run:
    """Bounded Levenberg-Marquardt in internal units; every trial point is a verified equilibrium."""
    s0 = np.clip(np.asarray(s0, float), prob.lo, prob.hi)
    pt = prob.point(s0, guess)
    weigh(pt, prob.d, wt)
    prob.differentiate(pt)
    # damping in Marquardt's scaling, updated from the gain ratio (Nielsen 1999): it relaxes fast
    # after good steps, which matters in the narrow curved valleys that correlated parameters make
    lam, nu, it, converged, msg = 1e-3, 2.0, 0, False, ""
    for it in range(1, max_iter + 1):
        J = pt.dpred * wt[:, None]
        g = J.T @ pt.r
        A = J.T @ J
        act = _free_set(prob, pt.s, g)
        if _stationary(J[:, act], pt.r, pt.s[act]):
            converged, msg = True, "at a minimum (Gauss-Newton step below 1e-8)"
            break
        diag = np.maximum(np.diag(A), 1e-12 * max(float(np.max(np.diag(A))), 1e-300))
        accepted = False
        while lam <= 1e12:
            step = np.zeros_like(pt.s)
            Af = A[np.ix_(act, act)] + lam * np.diag(diag[act])
            step[act] = np.linalg.solve(Af, -g[act])
            limit_step(step)
            s_try = np.clip(pt.s + step, prob.lo, prob.hi)
            d = s_try - pt.s
            if np.max(np.abs(d)) <= 1e-13 * (1 + np.max(np.abs(pt.s))):
                break
            predicted = -(g @ d + 0.5 * d @ A @ d)  # the cost decrease the Gauss-Newton model expects
            try:
                new = prob.point(s_try, pt)
            except (NoEquilibrium, InvalidScene) as exc:
                lam, nu = lam * nu, nu * 2  # no equilibrium there: a shorter step
                msg = str(exc)
                continue
            weigh(new, prob.d, wt)
            if new.cost < pt.cost:
                rho = (pt.cost - new.cost) / predicted if predicted > 0 else 1.0
                prob.differentiate(new)
                small = np.max(np.abs(d)) <= 1e-10 * (1 + np.max(np.abs(pt.s)))
                pt, accepted = new, True
                lam, nu = max(lam * max(1 / 3, 1 - (2 * min(rho, 1.0) - 1) ** 3), 1e-12), 2.0
                if small:
                    converged, msg = True, "step below 1e-10"
                break
            lam, nu = lam * nu, nu * 2
        if converged:
            break
        if not accepted:
            # no step lowers the cost: at a (bounded) minimum up to round-off, or stuck
            converged = gauss_newton_step_small(J[:, act], pt.r, pt.s[act])
            msg = "at the minimum to round-off" if converged else f"no step lowers the cost ({msg or 'stalled'})"
            break
    else:
        msg = f"iteration limit {max_iter} reached"
    return _Run(start=s0, point=pt, converged=converged, iterations=it, message=msg)


def limit_step(step: np.ndarray) -> np.ndarray:
    """``step`` scaled down in place to at most MAX_STEP internal units in every component.

    A trust region of MAX_STEP (a factor e^3 for log parameters) keeps every
    trial close enough to the last equilibrium for the predictor-corrector to follow it.
    """
    big = np.max(np.abs(step))
    if big > MAX_STEP:
        step *= MAX_STEP / big
    return step


def _free_set(prob: Problem, s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Mask of the parameters free to move: all but those at a bound that the gradient g pushes them against."""
    return ~(((s <= prob.lo) & (g > 0)) | ((s >= prob.hi) & (g < 0)))


def _stationary(J: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    """At a minimum on the free set (J's columns, s): the gradient vanishes, or the Gauss-Newton step is below 1e-8."""
    return _first_order_ok(J, r) or gauss_newton_step_small(J, r, s)


def _optimal(prob: Problem, pt: Point, wt) -> bool:
    """A (bounded) minimum: the Gauss-Newton step on the free set is below 1e-8, or the gradient vanishes."""
    J = pt.dpred * wt[:, None]
    g = J.T @ pt.r
    act = _free_set(prob, pt.s, g)
    return _stationary(J[:, act], pt.r, pt.s[act])


def gauss_newton_step_small(J: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    """The undamped Gauss-Newton step is below 1e-8 (internal units): nothing left to gain but round-off."""
    if J.shape[1] == 0:
        return True
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    return bool(np.max(np.abs(step)) <= 1e-8 * (1 + np.max(np.abs(s))))


def _first_order_ok(J: np.ndarray, r: np.ndarray) -> bool:
    """Every gradient component small against |J_j| |r| (the cosine test of MINPACK)."""
    rn = float(np.linalg.norm(r))
    if J.shape[1] == 0 or rn <= 1e-300:
        return True
    cn = np.linalg.norm(J, axis=0)
    cos = np.abs(J.T @ r) / np.maximum(cn * rn, 1e-300)
    return bool(np.all((cos <= 1e-10) | (cn <= 1e-300)))


class _FullSpace:
    """The fit as one NLP over (scaled state z, internal parameters s) for Ipopt: equilibrium as constraints."""

    def __init__(self, prob: Problem):
        self.prob = prob
        key = (prob.n, prob.perfect, prob.law, prob.tables, tuple((p.field, p.targets, p.log) for p in prob.free),
               tuple(prob.iu.tolist()), tuple(prob.iT.tolist()), prob.S.tobytes())
        self.solvers = [_full_space_solver(key, prob.S.shape, "exact"),
                        _full_space_solver(key, prob.S.shape, "limited-memory")]

    def run(self, s0, wt, max_iter: int, guess: Point | None = None) -> _Run:
        prob = self.prob
        s0 = np.clip(np.asarray(s0, float), prob.lo, prob.hi)
        pt0 = prob.point(s0, guess)
        z0 = chain.join(pt0.w, pt0.T, pt0.P)
        units = np.array([p.unit_scale for p in prob.free])
        logs = np.array([1.0 if p.log else 0.0 for p in prob.free])
        par = np.concatenate([chain.parameter_vector(pt0.P), units, logs, prob.d, wt])
        bounds = dict(lbx=np.concatenate([np.full(2 * prob.n, -np.inf), prob.lo]),
                      ubx=np.concatenate([np.full(2 * prob.n, np.inf), prob.hi]), lbg=0, ubg=0)
        iters, status, best = 0, "", None
        for solver in self.solvers:
            # exact Hessian first; where an iterate leaves the closed-contact region (the Hessian of
            # the contact laws is not finite at an open contact), the limited-memory one instead
            sol = solver(x0=np.concatenate([z0, s0]), p=par, **bounds)
            stats = solver.stats()
            x = np.array(sol["x"]).ravel()
            iters += int(stats.get("iter_count", 0))
            status += ("; then " if status else "") + str(stats.get("return_status", ""))
            if not np.all(np.isfinite(x)):
                continue
            # Ipopt's state is only a guess until the engine's check accepts it at the fitted
            # parameters; optimality is judged as for the reduced formulation (Gauss-Newton step)
            s = np.clip(x[2 * prob.n:], prob.lo, prob.hi)
            P = prob.params_at(s)
            w, T = chain.split(x[: 2 * prob.n], pt0.P)
            try:
                state = prob.newton_state(P, w, T) or prob.reduced_state(P, T)
            except NoEquilibrium:
                continue
            pt = prob.at_state(s, P, state)
            weigh(pt, prob.d, wt)
            prob.differentiate(pt)
            if best is None or pt.cost < best.cost:
                best = pt
            if _optimal(prob, pt, wt):
                return _Run(start=s0, point=pt, converged=True, iterations=iters, message=f"Ipopt: {status}")
        if best is None or best.cost > pt0.cost:
            weigh(pt0, prob.d, wt)
            prob.differentiate(pt0)
            best = pt0
        return _Run(start=s0, point=best, converged=False, iterations=iters, message=f"Ipopt: {status}")


@functools.lru_cache(maxsize=8)
def _full_space_solver(key, shape, hessian: str):
    n, perfect, law, tables, free_sig, iu, iT, S_bytes = key
    S = np.frombuffer(S_bytes, dtype=float).reshape(shape)
    k = shape[1]
    sys = chain_model(n, perfect, law, tables).casadi
    m = len(iu) + len(iT)
    z = ca.SX.sym("z", 2 * n)
    s = ca.SX.sym("s", k)
    pb = ca.SX.sym("pb", sys.n_p)
    units = ca.SX.sym("units", k)
    logs = ca.SX.sym("logs", k)
    d = ca.SX.sym("d", m)
    wt = ca.SX.sym("wt", m)
    theta = logs * ca.exp(s) + (1 - logs) * units * s
    mask = (S.sum(axis=1) > 0).astype(float)
    # a table entry's slot holds its correction from the scene's value, not the value (chain.KNOTS)
    offset = np.zeros(sys.n_p)
    n_k = chain.knot_count(tables)
    for field, targets, _ in free_sig:
        if field == chain.KNOTS:
            offset[sys.n_p - n_k + targets[0]] = knot_values(tables)[targets[0]]
    p = pb * ca.DM(1 - mask) + ca.mtimes(ca.DM(S), theta) - ca.DM(offset)
    r = sys.residual(z, p)
    P = chain.unpack(p, n, perfect, law, tables)
    w, T = chain.split(z, P)
    u = P["strain"] * chain.reference_centres(P["radius"]) + w
    pred = ca.vertcat(u[list(iu)], T[list(iT)]) if iu and iT else (u[list(iu)] if iu else T[list(iT)])
    f = 0.5 * ca.sumsqr((pred - d) * wt)
    nlp = {"x": ca.vertcat(z, s), "p": ca.vertcat(pb, units, logs, d, wt), "f": f, "g": r}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 300, "ipopt.mu_strategy": "adaptive",
            "ipopt.hessian_approximation": hessian, "error_on_fail": False}
    return ca.nlpsol("fit_full_space", "ipopt", nlp, opts)
