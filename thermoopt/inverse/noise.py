"""The noise model of a fit: the weights 1/sigma, sigmas estimated from residuals, residual levels.

Given sigma_u / sigma_T are used as they are; a kind without them starts at a
nominal level and is re-estimated from its residuals (its share of the m - k
degrees of freedom) after the fit, which is then repeated with the new
weights where u and T are both measured.
"""
from __future__ import annotations

import math

import numpy as np

from .data import Measurements
from .minimise import gauss_newton_step_small
from .problem import weigh


def kind_slices(meas) -> list[tuple[str, slice]]:
    """(kind, its slice of the data vector) of each measured kind (``meas.kinds()`` order)."""
    out, off = [], 0
    for kind, vals, _ in meas.kinds():
        out.append((kind, slice(off, off + len(vals))))
        off += len(vals)
    return out


def nominal_sigmas(meas: Measurements):
    """Per-value sigmas: given ones, else a nominal level per kind (re-estimated after the first fit)."""
    parts, est = [], []
    for _, vals, sig in meas.kinds():
        if sig is not None:
            parts.append(sig)
            est.append(np.zeros(len(vals), bool))
        else:
            level = 1e-3 * max(float(np.ptp(vals)), 1e-3 * float(np.max(np.abs(vals))), 1e-300)
            parts.append(np.full(len(vals), level))
            est.append(np.ones(len(vals), bool))
    est = np.concatenate(est)
    return np.concatenate(parts), (est if est.any() else None)


#: Estimated noise is never taken below this fraction of the data's magnitude: the model's own
#: solution (and data printed with ~10 digits) is no more precise, and below it the residuals are
#: rounding, not noise.
SIGMA_FLOOR = 1e-9


def _estimate_sigmas(prob, pt, sigma, estimated, dof):
    """sigma of each estimated kind: sqrt(SSR_kind / its share of the m - k degrees of freedom)."""
    if dof <= 0:
        return None
    m = len(prob.d)
    res = pt.pred - prob.d
    out = sigma.copy()
    for _, sl in kind_slices(prob.meas):
        e = estimated[sl]
        if not len(e) or not e.any():
            continue
        share = dof * len(e) / m
        ssr = float(res[sl] @ res[sl])
        scale = max(float(np.max(np.abs(prob.d[sl]))), 1e-300)
        out[sl] = max(math.sqrt(ssr / share), SIGMA_FLOOR * scale)
    return out


def refit_with_estimated_sigmas(prob, best, sigma, wt, estimated, dof, minimise):
    """(final run, sigma, wt, sigma known, notes) once the estimated sigmas have settled.

    Noise level of kinds without given sigmas: estimated from the residuals; where u and T are
    both measured the relative weights change, so the best start is refitted with the new ones.
    """
    sigma_known, final, notes = True, best, []
    if estimated is not None:
        two_kinds = len(prob.meas.kinds()) > 1
        for _ in range(5):
            new_sigma = _estimate_sigmas(prob, final.point, sigma, estimated, dof)
            if new_sigma is None:
                sigma_known = False
                notes.append("no degrees of freedom left (as many data as free parameters) to estimate the "
                             "noise; give sigma_u / sigma_T for standard errors")
                break
            change = float(np.max(np.abs(new_sigma / sigma - 1)))
            sigma, wt = new_sigma, 1 / new_sigma
            weigh(final.point, prob.d, wt)
            J = final.point.dpred * wt[:, None]
            if change < 1e-6 or not two_kinds or gauss_newton_step_small(J, final.point.r, final.point.s):
                break
            rerun = minimise(final.point.s, wt, final.point)
            rerun.iterations += final.iterations
            rerun.start = final.start
            final = rerun
    return final, sigma, wt, sigma_known, notes


def rms_by_kind(prob, pt) -> dict:
    """Root-mean-square residual (pred - data) of each measured kind, in its unit (``data.UNITS``)."""
    res = pt.pred - prob.d
    return {kind: float(np.sqrt(np.mean(res[sl] ** 2))) for kind, sl in kind_slices(prob.meas)}


def sigma_report(meas, sigma, estimated, known) -> dict:
    """Per kind, where its sigma came from ("given", "estimated", "unknown") and its value (``data.UNITS``)."""
    out = {}
    for (kind, _, given), (_, sl) in zip(meas.kinds(), kind_slices(meas)):
        if given is not None:
            out[kind] = {"source": "given", "value": float(np.median(sigma[sl]))}
        else:
            out[kind] = {"source": "estimated" if known else "unknown",
                         "value": float(sigma[sl][0]) if known else None}
    return out
