"""``solve``: run a method on a scene, verify the answer, and wrap it in a Result."""
from __future__ import annotations

import os
import time

import numpy as np

from . import backend, methods, paths, yielding
from .errors import ContactLost, ConvergenceError, InvalidScene, NoEquilibrium
from .verify import Status, check, contact_name
from .result import Result
from .model import scene_parameters
from .scene import Scene, validate_solve_options


def solve(scene: Scene | str | os.PathLike, **options) -> Result:
    """The verified steady equilibrium of ``scene`` (PMA): a Scene, or the path of a scene file.

    Keyword options override the scene's [solve] table: ``method`` (auto,
    newton, kinsol, ipopt, staggered, reduced, scipy), ``tol`` (on the scaled
    per-particle residual), ``max_iter``, ``continuation`` (auto, none, dT,
    strain), ``start`` (expansion, cold), ``guess`` (a warm start: a converged
    Result of a chain of the same length, e.g. the neighbouring point of a
    sweep), ``validity`` (bound on a/R for the validity warning) and
    ``on_failure`` ("raise" or "return").

    Raises ContactLost where no equilibrium exists, ConvergenceError where a
    method fails; with ``on_failure="return"`` both come back as a Result
    with ``converged = False`` and the reason in ``message``.

    Thread-safe: solves in several threads run one at a time (they share
    CasADi objects). Warnings that KINSOL or Ipopt print are captured into
    ``result.warnings`` (failures: ``exc.info["backend"]``), one line each.
    """
    scene = as_scene(scene)
    with backend.casadi_lock():
        packing = getattr(scene, "is_packing", False)
        if not packing:
            t0 = time.perf_counter()
            opts = _options(scene, options)
            P = scene_parameters(scene)
            # auto's compiled small-chain path runs generated C code, which prints nothing: redirecting
            # fd 2 around it would cost about 5 us, some 7 % of a short chain's solve
            if paths.needed(scene, P):  # a law with history in its elastic range is the elastic law's answer
                found = paths.elastic_answer(scene, P, opts)
            else:
                attempt = methods.quiet(scene, P, opts)
                found = None if attempt is None else (attempt, attempt.verified)
            if found is not None:
                return _result(scene, P, opts, found[0], found[1], [], t0)
        with backend.captured_stderr() as chatter:
            try:
                if packing:  # a [packing] scene: the network solver
                    from .packing.solver import solve_packing

                    result = solve_packing(scene, **options)
                else:
                    result = _solve(scene, P, opts, t0)
            except NoEquilibrium as exc:
                failure = exc
            else:
                failure = None
        if failure is not None:
            failure.info["backend"] = list(chatter)
            raise failure
        result.warnings.extend(chatter)
        return result


def as_scene(scene) -> Scene:
    """``scene`` itself (a chain or a packing scene), or the scene read from a path; TypeError naming
    what is expected otherwise."""
    if isinstance(scene, Scene) or getattr(scene, "is_packing", False):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        return Scene.from_toml(scene)
    raise TypeError(f"solve() needs a thermoopt.Scene or the path of a scene file (str or os.PathLike), "
                    f"not {type(scene).__name__}")


def _options(scene: Scene, options: dict) -> dict:
    """The solve options: the scene's [solve] table with the keyword ``options`` of ``solve`` over it
    (validated), ``start`` and ``guess`` (as a (w, T) pair) included."""
    start = options.pop("start", None)
    guess = options.pop("guess", None)
    if options:
        opts = dict(scene.solve_options)
        opts.update(options)
        opts.setdefault("on_failure", "raise")
        opts = validate_solve_options(opts)
    else:
        opts = dict(scene.solve_options)  # a copy: the scene's options are frozen
        opts.setdefault("on_failure", "raise")
    if start is not None:
        if start not in ("expansion", "cold"):
            raise InvalidScene(f"start = {start!r}; allowed: expansion, cold", key="start")
        opts["start"] = start
    if guess is not None:
        opts["guess"] = _guess_state(guess, scene)
    return opts


def _solve(scene: Scene, P: dict, opts: dict, t0: float) -> Result:
    """Solve a chain scene (parameters ``P``, options from ``_options``; ``t0``: when the solve began (s))."""
    method = opts["method"]
    entries = []
    try:
        if paths.needed(scene, P):
            attempt, verdict, P, entries = paths.follow(scene, P, opts)
        else:
            attempt = methods.run(method, scene, P, opts)
            verdict = attempt.verified or check(attempt.w, attempt.T, P, opts["tol"])
        if not verdict.ok:
            why = verdict.reason
            info = dict(method=attempt.method, residual=verdict.residual, iterations=attempt.iterations,
                        model=attempt.model, status=verdict.status.name)
            if verdict.status == Status.CONTACT_OPEN:
                raise ContactLost(f"{attempt.method}: {why}", contact=verdict.worst, **info)
            raise ConvergenceError(f"{attempt.method} returned a state that fails verification: {why}",
                                   reason=why, **info)
    except NoEquilibrium as exc:
        exc.info.setdefault("method", method)
        if opts["on_failure"] == "return":
            out = Result.failure(scene, exc, method, time.perf_counter() - t0)
            out.path = [e.to_dict() if hasattr(e, "to_dict") else e for e in exc.info.get("path", [])]
            last = exc.info.get("state")
            if last is not None:  # the last state the load path reached: (w, T) and its parameters
                out.state, out.params = (last[0].w, last[0].T), last[1]
            return out
        raise
    return _result(scene, P, opts, attempt, verdict, entries, t0)


def _result(scene: Scene, P: dict, opts: dict, attempt, verdict, entries: list, t0: float) -> Result:
    """The Result of an accepted attempt (its ``verdict``; ``entries``: the load path's, if any)."""
    why, c = verdict.reason, verdict.contacts
    warnings = list(attempt.notes) + ([why] if why else []) + validity_warnings(scene, c, opts["validity"]) \
        + yielding.warnings(scene, P, c, attempt.T) + path_validity_warnings(entries, opts["validity"])
    q = Result.pending_quantities(attempt.w, attempt.T, P, c)  # computed when first read
    result = Result(scene=scene, converged=True, method=attempt.method, model=attempt.model,
                    iterations=attempt.iterations, residual=verdict.residual, wall_time=0.0, warnings=warnings,
                    quantities=q, continuation=attempt.path, state=(attempt.w, attempt.T), params=P,
                    path=[e.to_dict() for e in entries], status=verdict.status.name)
    result.wall_time = time.perf_counter() - t0
    return result


def _guess_state(guess, scene) -> tuple:
    """(w, T) of a warm start: a converged Result of a chain with the same N, or a (w, T) pair."""
    if isinstance(guess, Result):
        if not guess.converged:
            raise InvalidScene("guess: a warm start must be a converged result", key="guess")
        w, T = guess.state
    else:
        try:
            w, T = (np.asarray(v, dtype=float) for v in guess)
        except (TypeError, ValueError):
            raise InvalidScene("guess must be a Result or a pair (w, T) of arrays", key="guess") from None
    if w.shape != (scene.n,) or T.shape != (scene.n,) or not (np.all(np.isfinite(w)) and np.all(np.isfinite(T))):
        raise InvalidScene(f"guess must hold {scene.n} finite displacements and temperatures "
                           f"(the scene's chain.n), not shapes {w.shape}, {T.shape}", key="guess")
    return w, T


def validity_warnings(scene, c: dict, bound: float) -> list[str]:
    """One line when a contact leaves the small-strain / low-Biot range of MODEL.md (a/R above ``bound``)."""
    R = c["R"]
    # (slices, not [R[0]]: building arrays from Python scalars costs more than the test on a short chain)
    smaller = np.concatenate((R[:1], np.minimum(R[:-1], R[1:]), R[-1:]))
    ratio = c["a"] / smaller
    j = int(ratio.argmax())
    if ratio[j] > bound:
        n_out = int(np.count_nonzero(ratio > bound))
        return [f"outside the model's validity range: a/R up to {ratio[j]:.3g} (contact "
                f"{contact_name(j, scene.n)}; {n_out} of {len(ratio)} contacts above the bound "
                f"{bound:g}, set by solve.validity); small strain and low Biot number (2a/(pi R) << 1) are assumed"]
    return []


def path_validity_warnings(entries, bound: float) -> list[str]:
    """One line when a state along the load path (not only the last) has a contact beyond a/R = ``bound``."""
    out = [(e.a_over_R, k) for k, e in enumerate(entries, start=1) if e.a_over_R is not None and e.a_over_R > bound]
    if not out:
        return []
    worst, k = max(out)
    return [f"the load path leaves the model's validity range: a/R up to {worst:.3g} at path entry {k} "
            f"({len(out)} of {len(entries)} entries above the bound {bound:g}, set by solve.validity)"]
