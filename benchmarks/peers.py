"""Peer table: thermoopt's methods against ``scipy.optimize.root`` on the same scene and tolerance.

The baseline is what a user would otherwise write: ``scipy.optimize.root``
(``hybr``, MINPACK's Powell hybrid, and ``lm``, Levenberg-Marquardt) with a
finite-difference Jacobian, on thermoopt's own scaled per-particle residual
(``thermoopt.chain.scaled_residual``), from thermoopt's own starting guess, so
the comparison isolates the solver. Both sides are timed end to end from
Python (scene -> force and heat), with the garbage collector off while timing
(as ``timeit`` does), and both answers pass the same verifier
(``thermoopt.verify.check``) at the same tolerance; the scipy tolerance
``xtol`` starts at ``tol`` and is tightened (x 1e-3, once) when the first
answer does not verify.
"""
from __future__ import annotations

import math
import time

import numpy as np

import thermoopt
from thermoopt import chain, methods, verify

from .common import (METHODS, STEEL, Config, Context, Section, fmt_num, fmt_time, md_table, quiet_native, scene,
                     scene_key, timed)

#: The methods of the peer table (reduced is the O(N) path auto uses).
PEER_METHODS = METHODS + ("reduced",)
SCIPY = ("hybr", "lm")


def scipy_root(sc: thermoopt.Scene, method: str = "hybr", xtol: float = 1e-10, tol: float = 1e-10) -> dict:
    """One end-to-end ``scipy.optimize.root`` solve: time (s), force (N), heat (W), residual, verification."""
    from scipy.optimize import root

    t0 = time.perf_counter()
    P = chain.parameters(sc, chain.scales_for(sc))
    z0 = methods.start(P, "expansion")
    options = {"xtol": xtol} if method == "hybr" else {"xtol": xtol, "ftol": xtol}
    sol = root(lambda z: chain.scaled_residual(z, P), z0, method=method, options=options)
    w, T = chain.split(np.asarray(sol.x), P)
    q = chain.chain_quantities(w, T, P)
    elapsed = time.perf_counter() - t0
    v = verify.check(w, T, P, tol)
    ok, res, why = v.ok, v.residual, v.reason
    return {"time": elapsed, "force": float(q["force"]), "heat": float(q["heat"]), "residual": float(res),
            "verified": bool(ok), "why": why, "nfev": int(sol.nfev), "xtol": xtol}


def scipy_cached(ctx: Context, sc: thermoopt.Scene, method: str, xtol: float, tol: float, budget: float) -> dict:
    """``scipy_root`` timed (median over ``budget`` s, at least one call), cached per run."""
    key = (scene_key(sc), method, xtol, tol)
    if key not in ctx.scipy_runs:
        with quiet_native():
            one = scipy_root(sc, method, xtol, tol)
        if one["time"] < budget / 3:
            t, n, one = timed(lambda: scipy_root(sc, method, xtol, tol), budget=budget, min_repeat=3)
            one = dict(one, time=t, repeats=n)
        else:
            one["repeats"] = 1
        ctx.scipy_runs[key] = one
    return ctx.scipy_runs[key]


def scipy_at_tolerance(ctx: Context, sc, method: str, tol: float, budget: float) -> dict:
    """The scipy solve that meets ``tol`` on the verifier: xtol = tol, else tol * 1e-3."""
    run = scipy_cached(ctx, sc, method, tol, tol, budget)
    if not run["verified"] and tol * 1e-3 >= 1e-16:
        run = scipy_cached(ctx, sc, method, tol * 1e-3, tol, budget)
    return run


def thermoopt_timed(sc: thermoopt.Scene, method: str, tol: float, budget: float) -> dict:
    """A thermoopt method's median end-to-end solve time (after one warm-up that builds its structure)."""
    def once():
        # scene -> force and heat, as scipy_root is timed: a Result computes its quantities on first access
        r = thermoopt.solve(sc, method=method, tol=tol, on_failure="return")
        if r.converged:
            r.force, r.heat
        return r

    with quiet_native():
        t0 = time.perf_counter()
        once()
        first_time = time.perf_counter() - t0
        t, n, r = timed(once, budget=budget)
    return {"time": t, "repeats": n, "first": first_time, "converged": bool(r.converged), "method": r.method,
            "force": float(r.force) if r.converged else None, "heat": float(r.heat) if r.converged else None,
            "residual": float(r.residual) if math.isfinite(r.residual) else None,
            "iterations": int(r.iterations), "message": r.message}


def sizes(cfg: Config) -> tuple[int, ...]:
    return (10, 30) if cfg.quick else (10, 100, 1000)


def measure(cfg: Config, ctx: Context, n: int, tol: float = 1e-10) -> dict:
    """Every peer-table entry at one N (cached in the context)."""
    if n in ctx.peers:
        return ctx.peers[n]
    sc = scene(n, **STEEL)
    ref = ctx.reference(sc)
    budget = 0.1 if cfg.quick else 0.5
    rows = {}
    for m in PEER_METHODS:
        cfg.log(f"  peers N={n}: {m}")
        r = thermoopt_timed(sc, m, tol, budget)
        r["error"] = ref.error(r["force"], r["heat"]) if r["converged"] else None
        rows[m] = r
    for m in SCIPY:
        cfg.log(f"  peers N={n}: scipy {m}")
        r = dict(scipy_at_tolerance(ctx, sc, m, tol, budget))
        r["error"] = ref.error(r["force"], r["heat"])
        r["converged"] = r["verified"]
        rows["scipy-" + m] = r
    ctx.peers[n] = {"n": n, "tol": tol, "rows": rows}
    return ctx.peers[n]


TARGETS = {100: 30.0, 1000: 1000.0}


def run(cfg: Config, ctx: Context) -> Section:
    """The peer table at each N: time, error against the reference, ratio to scipy hybr."""
    t_start = time.perf_counter()
    parts, data = [], {}
    for n in sizes(cfg):
        res = measure(cfg, ctx, n)
        hybr = res["rows"]["scipy-hybr"]["time"]
        table = []
        for name, r in res["rows"].items():
            ratio = hybr / r["time"] if r["converged"] and r["time"] > 0 else None
            r["ratio_vs_hybr"] = ratio
            note = "" if r["converged"] else (r.get("message") or r.get("why") or "not verified")[:80]
            table.append([name if not name.startswith("scipy") else f"scipy.optimize.root({name[6:]})",
                          r.get("method", name) if not name.startswith("scipy") else f"xtol={r['xtol']:g}",
                          fmt_time(r["time"]), r["repeats"], fmt_num(r.get("residual"), ".1e"),
                          fmt_num(r.get("error"), ".1e"), fmt_num(ratio, ".3g") + ("x" if ratio else ""),
                          "yes" if r["converged"] else f"no: {note}"])
        target = TARGETS.get(n)
        head = f"**N = {n}**, SS304, eps = 0.025, dT = 300 K, h_wall = 1e7, tol = {res['tol']:g}"
        if target:
            best = res["rows"]["auto"]
            ok = best["converged"] and hybr / best["time"] >= target
            head += (f" — auto is **{hybr / best['time']:.3g}x** faster than hybr "
                     f"(target >= {target:g}x: {'met' if ok else 'not met'})")
        parts.append(head + "\n\n" + md_table(
            ["method", "ran as", "time / solve", "repeats", "residual", "error vs reference", "hybr / method",
             "verified"], table))
        data[str(n)] = {k: {kk: vv for kk, vv in v.items() if isinstance(vv, (int, float)) and not isinstance(vv, bool)}
                        for k, v in res["rows"].items()}
    md = ("Same scene, same tolerance, one run. Times are medians of repeated end-to-end solves from Python "
          "(scene -> verified force and heat) after one warm-up solve that builds the method's cached "
          "structure; scipy is timed over its own repeats, or once when a solve takes longer than the budget. "
          "The scipy baseline is `scipy.optimize.root` with a finite-difference Jacobian on thermoopt's scaled "
          "residual from thermoopt's starting guess; its `xtol` is the tolerance, tightened once when the "
          "answer misses the tolerance on thermoopt's verifier. Errors are max(|dF|/F, |dQ|/Q) against the "
          "extended-precision reference.\n\n" + "\n\n".join(parts))
    return Section("Peer table: thermoopt against scipy.optimize.root", md, data=data,
                   seconds=time.perf_counter() - t_start)
