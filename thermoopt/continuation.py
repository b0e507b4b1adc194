"""Continuation: follow an equilibrium along one load parameter with adaptive steps.

A step predicts the next state from the sensitivity dz/dlambda (implicit
function theorem on the CasADi Jacobians), corrects it with the chosen
method, and grows on easy steps or halves on failure, down to a floor.
"""
from __future__ import annotations

import numpy as np

from . import chain, registry, system as casadi_system
from .errors import ConvergenceError
from .result import ContinuationPath

_KEYS = registry.followable()


def follow(sys, corrector, accept, P_target: dict, name: str, start: float, z: np.ndarray,
           min_step: float = 1e-5, max_steps: int = 2000, first_step: float = 0.25):
    """Move parameter ``name`` of ``P_target`` from ``start`` to its target value, starting from state ``z``.

    ``corrector(z0, P) -> (z, iterations)`` solves at fixed parameters;
    ``accept(z, P) -> Verdict`` verifies (``verify.check``). Returns (z, path,
    iterations). Raises ConvergenceError when the step falls below
    ``min_step`` (a fraction of the whole path).
    """
    if name not in _KEYS:
        raise ValueError(f"continuation cannot follow {name!r}; the registry allows {', '.join(_KEYS)}")
    target = float(P_target[name])
    idx = chain.SCALARS.index(name)
    path = ContinuationPath(key=_KEYS[name])

    def at(lam):
        P = dict(P_target)
        P[name] = start + lam * (target - start)
        return P

    def record(lam, z_):
        P = at(lam)
        w, T = chain.split(z_, P)
        q = chain.chain_quantities(w, T, P)
        path.values.append(P[name])
        path.force.append(float(q["force"]))
        path.heat.append(float(q["heat"]))
        path.states.append(np.array(z_))

    lam, step, total_iter, verdict = 0.0, first_step, 0, None
    record(0.0, z)
    for _ in range(max_steps):
        if lam >= 1.0:
            return z, path, total_iter
        step = min(step, 1.0 - lam)
        P0 = at(lam)
        p0 = chain.parameter_vector(P0)
        try:
            dz = casadi_system.sensitivities_column(sys, z, p0, idx) * (target - start)
            z_pred = z + step * dz
        except Exception:  # a singular Jacobian: fall back to the previous state
            z_pred = z
        P1 = at(lam + step)
        try:
            z_new, it = corrector(z_pred, P1)
            total_iter += it
            verdict = accept(z_new, P1)
            ok, why = verdict.ok, verdict.reason
        except ConvergenceError as exc:
            ok, why, verdict = False, str(exc), None
            it = 99
        if ok:
            lam += step
            z = z_new
            record(lam, z)
            step *= 2.0 if it <= 4 else (1.25 if it <= 8 else 1.0)
        else:
            path.rejected += 1
            step /= 2
            if step < min_step:
                raise ConvergenceError(
                    f"continuation in {path.key} stalled at {P0[name]:.6g} (target {target:.6g}): "
                    f"the step fell below {min_step:g} of the path; last failure: {why}",
                    reason="continuation step floor", iterations=total_iter, continuation=path,
                    status=None if verdict is None else verdict.status.name)
    raise ConvergenceError(f"continuation in {path.key} took more than {max_steps} steps",
                           reason="continuation step limit", iterations=total_iter, continuation=path)
