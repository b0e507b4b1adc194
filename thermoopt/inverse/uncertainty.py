"""How well the data determine the fitted parameters: covariance, standard errors, correlations.

The Gauss-Newton covariance at the minimum, with the parameters the data
cannot identify taken out and the reason said: zero sensitivity,
proportional effects, a bound, a relative error above the limit, a cost far
from quadratic over the 1-sigma interval, or (log parameters) search bounds
the data cannot exclude. Also the physical reasons (a contact-limited wall,
no thermal expansion) and the 1-sigma bands of the fitted profiles.
"""
from __future__ import annotations

import math

import numpy as np

from .. import chain
from ..errors import InvalidScene, NoEquilibrium
from .minimise import limit_step
from .problem import weigh

#: A parameter is identified only if the profile cost at each of its (log) search bounds exceeds the
#: minimum by this much (2 = two sigma).
BOUND_DCOST = 2.0


def estimate_uncertainty(prob, pt, wt, max_rel, sigma_known) -> dict:
    """Gauss-Newton covariance, with parameters the data cannot identify taken out and flagged."""
    free = prob.free
    k = len(free)
    J = pt.dpred * wt[:, None]  # weighted, per internal unit
    names = [p.name for p in free]
    reasons: dict[int, str] = {}
    span = prob.hi - prob.lo
    for j in range(k):
        if pt.s[j] <= prob.lo[j] + 1e-9 * span[j] or pt.s[j] >= prob.hi[j] - 1e-9 * span[j]:
            side = "lower" if pt.s[j] <= prob.lo[j] + 1e-9 * span[j] else "upper"
            reasons[j] = (f"{names[j]} stopped at its {side} bound {free[j].to_natural(pt.s[j]):.6g}: the data "
                          "do not locate it inside the bounds")
    norms = np.linalg.norm(J, axis=0)
    top = float(np.max(norms)) if k else 0.0
    for j in range(k):
        if j not in reasons and norms[j] <= 1e-12 * max(top, 1e-300):
            reasons[j] = f"the data do not depend on {names[j]} (zero sensitivity)"
    keep = [j for j in range(k) if j not in reasons]
    while len(keep) > 1:
        Jn = J[:, keep] / norms[keep]
        _, sv, vt = np.linalg.svd(Jn, full_matrices=False)
        if sv[-1] > 1e-8 * sv[0]:
            break
        v = np.abs(vt[-1])
        group = [keep[i] for i in np.flatnonzero(v > 0.3 * v.max())]
        for j in group:
            others = [names[i] for i in group if i != j]
            reasons[j] = (f"{names[j]} cannot be separated from {', '.join(others)} by the data (their effects on "
                          "the data are proportional)") if others else f"{names[j]} is not determined by the data"
        keep = [j for j in keep if j not in group]
    cov_s = np.full((k, k), np.nan)
    if keep and sigma_known:
        # inverted on unit columns: the parameters' sensitivities may differ by many decades
        Jn = J[:, keep] / norms[keep]
        cov_s[np.ix_(keep, keep)] = np.linalg.inv(Jn.T @ Jn) / np.outer(norms[keep], norms[keep])
    warns = []
    stderr, ident = {}, {}
    for j, p in enumerate(free):
        se_s = math.sqrt(cov_s[j, j]) if np.isfinite(cov_s[j, j]) and cov_s[j, j] >= 0 else None
        value = p.to_natural(pt.s[j])
        if j not in reasons and se_s is not None:
            rel = se_s if p.log else se_s * p.unit_scale / max(abs(value), p.floor)
            if rel > max_rel:
                what = "ln(value)" if p.log else "value"
                reasons[j] = (f"{names[j]} is not identified by the data: the 1-sigma error of its {what} is "
                              f"{rel:.3g} ({100 * rel:.3g} %), above the limit {max_rel:g}")
            else:
                why = _nonlinear(prob, pt, wt, cov_s, keep, j) or _bound_not_excluded(prob, pt, wt, j)
                if why:
                    reasons[j] = f"{names[j]} is not identified by the data: {why}"
        ident[p.name] = j not in reasons
        stderr[p.name] = (se_s * p.dnatural(pt.s[j])) if (j not in reasons and se_s is not None) else None
    for j in sorted(reasons):
        warns.append(reasons[j] + "; its stderr is null")
    fixed = [names[j] for j in range(k) if j not in keep]
    conditional = [names[j] for j in keep if ident[names[j]]]
    if fixed and conditional and sigma_known:
        warns.append(f"the stderr of {', '.join(conditional)} holds {', '.join(fixed)} fixed at the fitted "
                     "value (a conditional error)")
    corr = {}
    for a, pa in enumerate(free):
        if not ident[pa.name]:
            corr[pa.name] = None
            continue
        row = {}
        for b, pb in enumerate(free):
            c = cov_s[a, b] / math.sqrt(cov_s[a, a] * cov_s[b, b]) if ident[pb.name] else math.nan
            row[pb.name] = float(c) if math.isfinite(c) else None
        corr[pa.name] = row if any(v is not None for v in row.values()) else None
    d = np.array([p.dnatural(v) for p, v in zip(free, pt.s)])
    cov_nat = cov_s * np.outer(d, d)
    return {"stderr": stderr, "identifiable": ident, "correlation": corr, "warnings": warns,
            "cov_s": cov_s, "covariance": cov_nat, "keep": keep}


def _nonlinear(prob, pt, wt, cov_s, keep, j) -> str:
    """Why the linearised stderr of parameter j cannot be trusted, or '' if it can.

    Along the direction in which j moves by +-1 sigma and the others follow
    their conditional optimum, a quadratic cost rises by exactly 0.5. Where the
    real cost rises by less than half or more than twice that (a plateau, as for
    h far above 4k/(pi a), or a wall), the interval means nothing.
    """
    C = cov_s[np.ix_(keep, keep)]
    jj = keep.index(j)
    step = np.zeros(len(pt.s))
    step[keep] = C[:, jj] / math.sqrt(C[jj, jj])
    rises = []
    for sign in (1.0, -1.0):
        s = np.clip(pt.s + sign * step, prob.lo, prob.hi)
        if not np.allclose(s, pt.s + sign * step, rtol=0, atol=1e-12):
            return f"its 1-sigma interval reaches the {'upper' if sign > 0 else 'lower'} search bound"
        try:
            other = prob.point(s, pt)
        except (NoEquilibrium, InvalidScene):
            return f"the model has no equilibrium {'above' if sign > 0 else 'below'} it within one sigma"
        weigh(other, prob.d, wt)
        rises.append(other.cost - pt.cost)
    lo, hi = min(rises), max(rises)
    if lo < 0.25 or hi > 1.0:
        return (f"the cost is far from quadratic over its 1-sigma interval (it rises by {rises[0]:.3g} and "
                f"{rises[1]:.3g} at +-1 sigma, 0.5 if it were), so the linearised stderr would mislead")
    return ""


def _bound_not_excluded(prob, pt, wt, j) -> str:
    """Why the data cannot rule out parameter j's search bounds, or '' if they can.

    A saturating effect (h far above 4k/(pi a): the wall conductance stops
    depending on h) leaves a plateau on which a locally sharp minimum may sit.
    The cost at each bound, after one Gauss-Newton step of the others (a
    short profile; skipped where the cost with the others held already rises
    by more than 50 times the threshold), must exceed the minimum by
    BOUND_DCOST (2: two sigma) for the estimate to mean anything.
    """
    if not prob.free[j].log:
        return ""  # linear parameters have no saturating plateau; their bounds are only a box
    held = np.zeros(len(pt.s), bool)
    held[j] = True
    for side, bound in (("upper", prob.hi[j]), ("lower", prob.lo[j])):
        s = pt.s.copy()
        s[j] = bound
        try:  # the bound is far: its equilibrium by the reduced march, then one Gauss-Newton step of the others
            other = prob.point(s)
            weigh(other, prob.d, wt)
            # the others need to be refitted only where they might bring the cost back near the
            # minimum; a rise 50 times the threshold with them held is beyond any compensation seen
            if len(s) > 1 and pt.cost + BOUND_DCOST <= other.cost <= pt.cost + 50 * BOUND_DCOST:
                prob.differentiate(other)
                J = (other.dpred * wt[:, None])[:, ~held]
                step = np.zeros(len(s))
                step[~held] = np.linalg.lstsq(J, -other.r, rcond=None)[0]
                limit_step(step)
                try:
                    moved = prob.point(np.clip(s + step, prob.lo, prob.hi), other)
                    weigh(moved, prob.d, wt)
                    other = moved if moved.cost < other.cost else other
                except (NoEquilibrium, InvalidScene):
                    pass
        except (NoEquilibrium, InvalidScene):
            continue  # no equilibrium at the bound: the model itself excludes it
        rise = other.cost - pt.cost
        if rise < BOUND_DCOST:
            value = prob.free[j].to_natural(bound)
            return (f"the data cannot exclude its {side} search bound {value:.3g} at two sigma (the cost, the "
                    f"others refitted, rises by only {rise:.3g} there), so the minimum sits on a plateau")
    return ""


def physics_warnings(prob, pt, ident) -> list[str]:
    """Say why, in the model's terms, where a wall is contact-limited or the chain does not expand."""
    out = []
    c = chain.contact_state(pt.w, pt.T, pt.P)
    for p in prob.free:
        if p.kind == "h":
            for wall in p.targets:
                j = 0 if wall == "h_cold" else prob.n
                msg = contact_limited(p.name, wall, pt.P[wall], float(c["a"][j]),
                                      float(pt.P["k"][0 if wall == "h_cold" else -1]))
                out += [msg] if msg else []
        if p.kind == "alpha" and not ident[p.name]:
            if pt.P["t_hot"] == pt.P["t_cold"] and pt.P["t_ref"] == pt.P["t_cold"]:
                out.append(no_expansion(p.name))
    return out


def contact_limited(name: str, wall: str, h: float, a: float, k: float) -> str:
    """The warning for a wall whose conductance h barely changes (h pi a/(4k) > 100; a in m, k in W/(m K)),
    or ''."""
    bi = h * math.pi * a / (4 * k)
    if not bi > 100:
        return ""
    return (f"{name}: the {wall[2:]} wall is contact-limited (h pi a/(4k) = {bi:.3g} >> 1; h >> 4k/(pi a) = "
            f"{4 * k / (math.pi * a):.3g} W/(m^2 K)): h changes the wall conductance only by a fraction "
            f"{1 / (1 + bi):.2g}")


def no_expansion(name: str) -> str:
    return f"{name}: with dT = 0 and t_ref = t_cold no particle changes size, so alpha has no effect on u or T"


def profile_likelihoods(pt, u, T, unc) -> dict:
    """Fitted u (m), T (K) at every particle (the engine's verified state) with 1-sigma prediction bands."""
    keep = unc["keep"]
    out = {"u": np.asarray(u, float), "T": np.asarray(T, float), "u_stderr": None, "T_stderr": None}
    C = unc["cov_s"]
    if keep and np.all(np.isfinite(C[np.ix_(keep, keep)])):
        Ck = C[np.ix_(keep, keep)]
        for name, D in (("u", pt.du), ("T", pt.dT)):
            Dk = D[:, keep]
            out[f"{name}_stderr"] = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", Dk, Ck, Dk), 0.0))
    return out
