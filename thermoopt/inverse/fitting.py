"""``fit``: the whole identification, from scene and data to a verified ``FitResult``.

Validates the arguments, minimises from every start, settles estimated
noise levels, judges identifiability and agreement of the starts, and
reports the engine's own verified solve of the fitted scene.
"""
from __future__ import annotations

import os
import time
from typing import Mapping, Sequence

import numpy as np

from ..errors import InvalidData, InvalidScene
from ..scene import Scene
from .data import as_measurements, enough_data
from .minimise import minimiser
from .noise import nominal_sigmas, refit_with_estimated_sigmas, rms_by_kind, sigma_report
from .parameters import parse_free
from .problem import Problem, weigh
from .result import FitResult
from .starts import agreement, run_starts, start_points
from .uncertainty import profile_likelihoods, estimate_uncertainty


def fit(scene: Scene | str | os.PathLike, data, free: Sequence[str], *,
        bounds: Mapping[str, Sequence[float]] | None = None, starts: int | Sequence[Mapping[str, float]] = 3,
        formulation: str = "reduced", max_iter: int = 100, max_rel_stderr: float = 1.0,
        tol: float | None = None) -> FitResult:
    """Fit the ``free`` parameters of ``scene`` so that its equilibrium matches ``data``.

    ``data``: a CSV path (``load_data``), a column mapping or ``Measurements``:
    u (m) and/or T (K) at 1-based particles, with optional sigma_u/sigma_T.
    Without sigmas, each kind's noise is estimated from its residuals.
    ``free``: names as in the docstring of ``thermoopt.inverse``. ``bounds``:
    {name: (lo, hi)} in natural units (defaults e.g. h in [1e-2, 1e12], alpha
    in [-1e-3, 1e-3]).
    ``starts``: how many starts (the scene's values, then spread around them),
    or a list of {name: value}. ``formulation``: "reduced" or "full".
    A parameter is reported unidentified (stderr None, a warning says why)
    when the data do not depend on it, cannot separate it from another, it
    stops at a bound, its relative 1-sigma error exceeds ``max_rel_stderr``
    (1.0 = 100 %; for log parameters the stderr of ln(value)), the cost is far
    from quadratic over its 1-sigma interval, or (log parameters) the data
    cannot exclude its search bounds at two sigma (a plateau, as for h far
    above 4k/(pi a)). ``tol``: of the equilibria (default the scene's).

    Raises InvalidData for bad data (indices, NaN, negative sigmas, too few
    values), InvalidScene for bad names or bounds, NoEquilibrium when no start
    has an equilibrium.
    """
    t0 = time.perf_counter()
    if not isinstance(scene, Scene) and not getattr(scene, "is_packing", False):
        scene = Scene.from_toml(scene)
    if formulation not in ("reduced", "full"):
        raise InvalidScene(f"formulation = {formulation!r}; allowed: reduced, full", key="formulation")
    if not (isinstance(max_rel_stderr, (int, float)) and max_rel_stderr > 0):
        raise InvalidScene(f"max_rel_stderr = {max_rel_stderr!r}; allowed: a number > 0", key="max_rel_stderr")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise InvalidScene(f"max_iter = {max_iter!r}; allowed: an integer >= 1", key="max_iter")
    warns = []
    if getattr(scene, "is_packing", False):
        from .packing import PackingProblem

        if formulation != "reduced":
            raise InvalidScene("formulation = 'full' is built for chains; a packing is fitted by the reduced "
                               "formulation (every trial point a verified packing equilibrium)", key="formulation")
        prob = PackingProblem.create(scene, data, free, bounds, tol)
        params, meas = prob.free, prob.meas
        k, m = len(params), len(meas)
    else:
        meas = as_measurements(data)
        meas.check_particles(scene.n)
        params = parse_free(scene, free, bounds)
        k, m = len(params), len(meas)
        enough_data(params, m)
        prob = Problem(scene, params, meas, tol or scene.solve_options["tol"])
        warns += [f"{p.name}: one value is fitted for every particle of a mixed chain (use '{p.field}:NAME' per "
                  "material)" for p in params if p.field and p.name == p.field and len(set(scene.material_names)) > 1
                  and len(set(np.asarray(getattr(scene, p.field))[list(p.targets)])) > 1]
    start_list, start_notes = start_points(params, prob, starts)
    warns += start_notes

    sigma, estimated = nominal_sigmas(meas)
    wt = wt0 = 1 / sigma
    minimise = minimiser(prob, formulation, max_iter)

    runs, notes = run_starts(prob, start_list, minimise, wt)
    warns += notes
    best = min(runs, key=lambda r: (not r.converged, r.point.cost))

    # kinds without given sigmas: their noise is estimated from the residuals, then the best start refitted
    dof = m - k
    final, sigma, wt, sigma_known, notes = refit_with_estimated_sigmas(prob, best, sigma, wt, estimated, dof,
                                                                        minimise)
    warns += notes
    pt = final.point
    weigh(pt, prob.d, wt)

    unc = estimate_uncertainty(prob, pt, wt, max_rel_stderr, sigma_known)
    warns += unc["warnings"]
    warns += prob.physics_warnings(pt, unc["identifiable"])
    for run in runs:  # judged with the weights the starts ran with
        weigh(run.point, prob.d, wt0)
    agreed, start_rows = agreement(prob, runs, best, unc)
    for run, row in zip(runs, start_rows):
        weigh(run.point, prob.d, wt)
        row["cost"] = float(run.point.cost)  # reported with the final weights, comparable with 'cost'
    if not agreed:
        warns.append("the starts did not all reach the same minimum (see 'starts'): the cost has several minima "
                     "or a flat valley; trust the best one only with care")
    if not final.converged:
        warns.append(f"the fit did not converge: {final.message}")

    fitted_scene = prob.fitted_scene(prob.natural(pt.s))
    result, note = prob.engine_result(fitted_scene, pt)
    if note:
        warns.append(note)
    fitted = profile_likelihoods(pt, *prob.profiles(result), unc)
    warns += [w for w in result.warnings if w not in warns]
    names = [p.name for p in params]
    return FitResult(
        params=dict(zip(names, map(float, prob.natural(pt.s)))), stderr=unc["stderr"],
        correlation=unc["correlation"], converged=bool(final.converged), cost=float(pt.cost),
        starts_agreed=agreed, warnings=warns, iterations=int(final.iterations), identifiable=unc["identifiable"],
        formulation=formulation, n_data=m, dof=dof, sigma=sigma_report(meas, sigma, estimated, sigma_known),
        rms=rms_by_kind(prob, pt), starts=start_rows, fitted=fitted, wall_time=time.perf_counter() - t0,
        scene=fitted_scene, result=result, covariance=unc["covariance"])
