"""Multi-start: the start vectors of a fit, one minimisation from each, and whether they agree.

The first start is the scene's own values; further ones alternate offsets of
growing size around it (or are given as {name: value}). Later starts follow
the first start's equilibrium. Starts agree when they reach the same cost and
the same identified parameter values.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..errors import ConvergenceError, InvalidScene, NoEquilibrium


def start_points(params, prob, starts):
    """Internal start vectors: the scene's values (``prob.start_values()``), then alternating offsets of
    growing size."""
    notes = []
    s0 = np.array([p.to_internal(v) for p, v in zip(params, prob.start_values())])
    clipped = np.clip(s0, prob.lo, prob.hi)
    for p, a, b in zip(params, s0, clipped):
        if a != b:
            notes.append(f"{p.name}: the scene's value {p.to_natural(a):.6g} is outside the bounds "
                         f"[{p.lo:g}, {p.hi:g}]; started at {p.to_natural(b):.6g}")
    if not isinstance(starts, (int, np.integer)) or isinstance(starts, bool):
        out = []
        for i, st in enumerate(starts):
            if not isinstance(st, Mapping):
                raise InvalidScene(f"starts[{i}] must be a mapping {{name: value}}", key="starts")
            vec = clipped.copy()
            for name, v in st.items():
                j = [p.name for p in params].index(name) if name in [p.name for p in params] else None
                if j is None:
                    raise InvalidScene(f"starts[{i}]: {name!r} is not a free parameter", key="starts")
                if not (isinstance(v, (int, float)) and math.isfinite(v)) or (params[j].log and v <= 0):
                    raise InvalidScene(f"starts[{i}]: {name} = {v!r} is not a valid start", key="starts")
                vec[j] = np.clip(params[j].to_internal(float(v)), prob.lo[j], prob.hi[j])
            out.append(vec)
        if not out:
            raise InvalidScene("starts is empty; give a number >= 1 or a list of starts", key="starts")
        return out, notes
    if starts < 1:
        raise InvalidScene(f"starts = {starts}; allowed: an integer >= 1 or a list of starts", key="starts")
    spread = np.array([p.spread for p in params])
    out = [clipped]
    for i in range(1, starts):
        size = (i + 1) // 2
        signs = np.array([1.0 if (j + i) % 2 else -1.0 for j in range(len(params))])
        out.append(np.clip(clipped + size * signs * spread, prob.lo, prob.hi))
    return out, notes


def run_starts(prob, start_list, minimise, wt) -> tuple[list, list[str]]:
    """(runs, notes): ``minimise(s0, wt, anchor)`` from every start; a start without an equilibrium is
    skipped with a note, and ConvergenceError is raised when no start has one."""
    runs, failures, anchor = [], [], None
    for s0 in start_list:
        try:
            if anchor is None:  # later starts are followed from the first start's equilibrium
                anchor = prob.point(np.clip(s0, prob.lo, prob.hi))
                prob.differentiate(anchor)
            runs.append(minimise(s0, wt, anchor))
        except (NoEquilibrium, InvalidScene) as exc:
            failures.append((s0, str(exc)))
    if not runs:
        why = failures[0][1] if failures else "no start"
        raise ConvergenceError(f"no start of the fit has an equilibrium (first: {why})", reason="fit starts")
    notes = [f"start {_describe(prob.free, s0)} has no equilibrium and was skipped: {why}" for s0, why in failures]
    return runs, notes


def _describe(params, s) -> str:
    """The natural values of internal vector ``s``, e.g. (h_wall=5e+04, alpha=1.73e-05)."""
    return "(" + ", ".join(f"{p.name}={p.to_natural(v):.4g}" for p, v in zip(params, s)) + ")"


def agreement(prob, runs, best, unc):
    """(all starts agree, per-start rows): same cost, and the same identified parameter values."""
    rows, agreed = [], True
    cov = unc["cov_s"]
    for run in runs:
        pt = run.point
        same_cost = abs(pt.cost - best.point.cost) <= 1e-6 * max(best.point.cost, 1.0) + 1e-12
        close = True
        for j, p in enumerate(prob.free):
            if unc["identifiable"][p.name]:
                se = math.sqrt(cov[j, j]) if np.isfinite(cov[j, j]) else 0.0
                close &= abs(pt.s[j] - best.point.s[j]) <= 1e-6 * (1 + abs(best.point.s[j])) + 1e-2 * se
        agrees = bool(run.converged and same_cost and close)
        agreed &= agrees
        rows.append({"start": {p.name: float(p.to_natural(v)) for p, v in zip(prob.free, run.start)},
                     "params": {p.name: float(p.to_natural(v)) for p, v in zip(prob.free, pt.s)},
                     "cost": float(pt.cost), "converged": bool(run.converged), "iterations": int(run.iterations),
                     "agrees": agrees, "message": run.message})
    return bool(agreed), rows
