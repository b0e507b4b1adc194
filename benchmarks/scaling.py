"""Scaling: time per solve, build time and peak memory against N, 10 .. 1e6.

Every (method, N) runs in a fresh Python process, so its peak resident
memory (VmHWM: interpreter, libraries and all) is its own, and its
"build" is everything a first solve costs: the scene, the CasADi structure
(for the full-system methods) and one solve. "Per solve" is the median of
repeated solves of the same scene afterwards (the structure cached).

Besides thermoopt's methods the table carries ``banded``: a prototype made
here, not an engine method — Newton on the full 2N system with the
unknowns interleaved per particle, so the Jacobian is banded (3 sub- and 3
super-diagonals); it is formed by 7 coloured finite-difference evaluations
of the engine's numpy residual (``thermoopt.chain.scaled_residual``) and
factorised with LAPACK's banded solver, and the answer passes the engine's
verifier. It measures an O(N) full-system path against CasADi's general
sparse one (``newton``: csparse LU) and the two-unknown march (``reduced``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

from .common import STEEL, Config, Context, Section, fmt_time, md_table, verdict

SIZES = (10, 100, 1000, 10_000, 100_000, 1_000_000)
#: (method, largest N attempted): the general methods stop where one solve takes many seconds
LIMITS = {"auto": 1_000_000, "reduced": 1000, "banded": 100_000, "newton": 10_000, "kinsol": 10_000,
          "ipopt": 1000, "staggered": 1000}
TARGETS = {100_000: {"solve": 0.1}, 1_000_000: {"solve": 1.0, "build": 5.0, "memory_mb": 1024.0}}


# ------------------------------------------------------------------ the banded prototype
def banded_newton(sc, tol: float = 1e-10, max_iter: int = 40):
    """(w, T, iterations, verified, residual) by banded Newton on the full system (see the module doc)."""
    from scipy.linalg import solve_banded

    from thermoopt import chain, methods, verify

    P = chain.parameters(sc, chain.scales_for(sc))
    z = methods.start(P, "expansion")
    f = lambda zz: chain.scaled_residual(zz, P)
    r = f(z)
    m = len(z)
    bw = 3
    it = 0
    for it in range(1, max_iter + 1):
        norm = np.max(np.abs(r))
        if norm <= tol * 1e-2:
            break
        ab = np.zeros((2 * bw + 1, m))
        h = 1e-7 * np.maximum(1.0, np.abs(z))
        for colour in range(2 * bw + 1):
            cols = np.arange(colour, m, 2 * bw + 1)
            zp = z.copy()
            zp[cols] += h[cols]
            d = f(zp) - r
            for k in range(-bw, bw + 1):
                rows = cols + k
                ok = (rows >= 0) & (rows < m)
                ab[bw + k, cols[ok]] = d[rows[ok]] / h[cols[ok]]
        step = solve_banded((bw, bw), ab, -r, check_finite=False)
        lam = 1.0
        while True:
            z_try = z + lam * step
            r_try = f(z_try)
            if np.max(np.abs(r_try)) < norm:
                break
            lam /= 2
            if lam < 1e-4:
                break
        if not np.max(np.abs(r_try)) < norm:
            break  # no more progress: the residual sits at its rounding floor
        z, r = z_try, r_try
    w, T = chain.split(z, P)
    v = verify.check(w, T, P, tol)
    ok, res = v.ok, v.residual
    return w, T, it, ok, res


# ------------------------------------------------------------------ the worker (a fresh process)
def peak_mb() -> float:
    """Peak resident memory of this process (MB): VmHWM of its current address space.

    Not ``ru_maxrss``: on Linux that survives exec, so a child forked from a
    large parent would report the parent's size.
    """
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _worker(method: str, sizes: list[int], tol: float, budget: float) -> None:
    import statistics

    import thermoopt
    from thermoopt import chain

    from .common import no_gc, scene

    base_mb = peak_mb()
    for n in sizes:
        t0 = time.perf_counter()
        sc = scene(n, **STEEL, tol=tol)
        t_scene = time.perf_counter() - t0

        if method == "banded":
            def once():
                w, T, it, ok, res = banded_newton(sc, tol)
                P = chain.parameters(sc, chain.scales_for(sc))
                q = chain.chain_quantities(w, T, P)
                return {"converged": bool(ok), "force": float(q["force"]), "heat": float(q["heat"]),
                        "residual": float(res), "iterations": it, "ran_as": "banded prototype"}
        else:
            def once():
                r = thermoopt.solve(sc, method=method, on_failure="return")
                return {"converged": bool(r.converged), "force": float(r.force) if r.converged else None,
                        "heat": float(r.heat) if r.converged else None,
                        "residual": float(r.residual) if math.isfinite(r.residual) else None,
                        "iterations": int(r.iterations), "ran_as": r.method, "message": r.message[:160]}
        t1 = time.perf_counter()
        out = once()
        t_first = time.perf_counter() - t1
        times = []
        min_rep = 3 if t_first < 2 else 1
        with no_gc():
            t_rep = time.perf_counter()
            while len(times) < min_rep or (time.perf_counter() - t_rep < budget and len(times) < 200):
                a = time.perf_counter()
                out = once()
                times.append(time.perf_counter() - a)
        rec = dict(out, method=method, n=n, scene_s=t_scene, first_s=t_first, build_s=t_scene + t_first,
                   solve_s=statistics.median(times), repeats=len(times),
                   peak_mb=peak_mb(), base_mb=base_mb)
        print(json.dumps(rec), flush=True)


def measure(cfg: Config, ctx: Context, method: str, sizes: list[int], timeout: float) -> list[dict]:
    """Run the worker for ``method`` on ``sizes`` in one fresh process; records (cached in the context)."""
    want = [n for n in sizes if (method, n) not in ctx.scaling]
    if want:
        cmd = [sys.executable, "-m", "benchmarks.scaling", "--worker", method, ",".join(map(str, want)),
               "--budget", str(0.2 if cfg.quick else 1.0)]
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=root)
            lines, err = proc.stdout, (proc.stderr.strip().splitlines() or [""])[-1]
        except subprocess.TimeoutExpired as exc:  # subprocess.run has killed exactly its own child
            lines = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            err = f"timed out after {timeout:g} s"
        got = {}
        for line in lines.splitlines():
            if line.startswith("{"):
                rec = json.loads(line)
                got[rec["n"]] = rec
        for n in want:
            ctx.scaling[(method, n)] = got.get(n, {"method": method, "n": n, "failed": err or "no output",
                                                   "wall_s": time.perf_counter() - t0})
    return [ctx.scaling[(method, n)] for n in sizes]


def _double_reference(ctx: Context, n: int) -> tuple[float, float]:
    """(F, Q) of the steel chain at N by the reference's double-precision shooting (cached)."""
    from .common import scene
    from .reference import ChainData, equilibria

    key = ("double", n)
    if key not in ctx.references:
        eq = equilibria([ChainData.from_scene(scene(n, **STEEL))])
        ctx.references[key] = (float(eq.force[0]), float(eq.heat[0]))
    return ctx.references[key]


def plan(cfg: Config) -> list[tuple[str, list[list[int]]]]:
    """(method, groups of N run per process): small N share a process, large N get their own."""
    if cfg.quick:
        return [("auto", [[10, 100, 1000]]), ("newton", [[10, 100]])]
    out = []
    for m, top in LIMITS.items():
        ns = [n for n in SIZES if n <= top]
        small = [n for n in ns if n <= 1000]
        out.append((m, [small] + [[n] for n in ns if n > 1000]))
    return out


def run(cfg: Config, ctx: Context) -> Section:
    t_start = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from thermoopt.io import atomic_savefig

    records: dict[str, list[dict]] = {}
    for method, groups in plan(cfg):
        recs, stop = [], None
        for group in groups:
            if stop:
                recs += [{"method": method, "n": n, "failed": stop} for n in group]
                continue
            timeout = 60.0 if cfg.quick else (240.0 if group[-1] >= 1_000_000 else 150.0)
            cfg.log(f"  scaling: {method} N={group}")
            got = measure(cfg, ctx, method, group, timeout)
            recs += got
            last = got[-1]
            if "failed" in last:
                stop = f"skipped: N = {last['n']} failed ({last['failed']})"
            elif method not in ("auto", "reduced", "banded") and last["build_s"] + last["solve_s"] > 30:
                stop = f"skipped: N = {last['n']} already took {last['build_s'] + last['solve_s']:.0f} s"
        records[method] = recs

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    marks = {"auto": "o-", "reduced": "s-", "banded": "P-", "newton": "^-", "kinsol": "v-", "ipopt": "D-",
             "staggered": "x-"}
    for method, recs in records.items():
        ok = [r for r in recs if "failed" not in r and r.get("converged")]
        if not ok:
            continue
        ns = [r["n"] for r in ok]
        axes[0].loglog(ns, [r["solve_s"] for r in ok], marks[method], label=method, ms=5)
        axes[1].loglog(ns, [r["build_s"] for r in ok], marks[method], label=method, ms=5)
        axes[2].loglog(ns, [r["peak_mb"] for r in ok], marks[method], label=method, ms=5)
    auto = [r for r in records.get("auto", []) if "failed" not in r and r.get("converged")]
    if auto:
        ref = max(auto, key=lambda r: r["n"])
        xs = np.array([10, 1e6])
        for ax, key in ((axes[0], "solve_s"), (axes[1], "build_s")):
            ax.loglog(xs, ref[key] * xs / ref["n"], "k:", lw=1, label="O(N) through auto's largest N")
    for n, t in TARGETS.items():
        axes[0].plot([n], [t["solve"]], "r*", ms=12)
    axes[1].plot([1e6], [5.0], "r*", ms=12)
    axes[2].plot([1e6], [1024.0], "r*", ms=12, label="targets")
    for ax, title, unit in ((axes[0], "time per solve (structure cached)", "s"),
                            (axes[1], "build: scene + first solve", "s"),
                            (axes[2], "peak resident memory of the process", "MB")):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("N (particles)")
        ax.set_ylabel(unit)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    fig.suptitle("Scaling on the steel chain (SS304, eps = 0.025, dT = 300 K, h_wall = 1e7, tol = 1e-10); "
                 "red stars: targets", fontsize=10)
    fig.tight_layout()
    path = cfg.image("scaling")
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)

    sizes = sorted({r["n"] for recs in records.values() for r in recs})
    errors = []
    for method, recs in records.items():
        cells = []
        for n in sizes:
            r = next((x for x in recs if x["n"] == n), None)
            if r is None or "failed" in r or not r.get("converged"):
                cells.append("–")
                continue
            truth = _double_reference(ctx, n)
            r["error"] = max(abs(r["force"] / truth[0] - 1), abs(r["heat"] / truth[1] - 1))
            cells.append(f"{r['error']:.1e}")
        errors.append([method] + cells)
    rows = []
    for method, recs in records.items():
        by_n = {r["n"]: r for r in recs}
        cells = []
        for n in sizes:
            r = by_n.get(n)
            if r is None:
                cells.append("")
            elif "failed" in r:
                cells.append("– (" + ("skipped" if r["failed"].startswith("skipped") else r["failed"][:40]) + ")")
            elif not r["converged"]:
                cells.append(f"not verified ({fmt_time(r['solve_s'])})")
            else:
                cells.append(f"{fmt_time(r['solve_s'])} / {fmt_time(r['build_s'])} / {r['peak_mb']:.0f} MB")
        rows.append([method] + cells)
    checks = []
    for n, t in TARGETS.items():
        r = ctx.scaling.get(("auto", n))
        good = r is not None and "failed" not in r and r.get("converged")
        for key, limit in t.items():
            field = {"solve": "solve_s", "build": "build_s", "memory_mb": "peak_mb"}[key]
            unit = "MB" if key == "memory_mb" else "s"
            if r is None:
                shown, ok = "not run", None
            elif good:
                val = r[field]
                shown, ok = (f"{val:.0f} MB" if unit == "MB" else fmt_time(val)), val <= limit
            else:
                shown, ok = r.get("failed") or "not verified", False
            checks.append([f"N = {n:.0e}", key, f"<= {limit:g} {unit}", shown, verdict(ok)])
    base = min((r["base_mb"] for recs in records.values() for r in recs if "base_mb" in r), default=float("nan"))
    md = ("Each cell: time per solve / build (scene + first solve, including the CasADi structure) / peak "
          "resident memory of the whole process (interpreter and libraries included; the bare interpreter with "
          f"thermoopt imported holds {base:.0f} MB). Every cell is a fresh process (small N share one). "
          "`banded` is the benchmark's prototype of an O(N) full-system Newton (banded finite-difference Jacobian, "
          "LAPACK banded solve, engine verifier), for comparison with CasADi's general sparse `newton` and the "
          "two-unknown `reduced` march that `auto` uses on long chains. General methods stop where a solve "
          "takes tens of seconds.\n\n"
          f"![scaling](img/{path.name})\n\n"
          + md_table(["method"] + [f"N = {n:g}" for n in sizes], rows)
          + "\n\nError max(|dF|/F, |dQ|/Q) of each verified answer against the reference (double-precision "
          "shooting of `benchmarks/reference.py`, independent of the engine, ~1e-13):\n\n"
          + md_table(["method"] + [f"N = {n:g}" for n in sizes], errors)
          + "\n\nTargets for the default method (auto):\n\n"
          + md_table(["size", "quantity", "target", "measured", "verdict"], checks))
    data = {m: [{k: v for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
                for r in recs if "failed" not in r] for m, recs in records.items()}
    return Section("Scaling to a million particles", md, images=[path], data=data,
                   seconds=time.perf_counter() - t_start)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs=2, metavar=("METHOD", "SIZES"), required=True,
                    help="run one method on comma-separated sizes and print JSON lines (used by the benchmark)")
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--budget", type=float, default=1.0, help="seconds of repeated solves per size")
    args = ap.parse_args(argv)
    _worker(args.worker[0], [int(s) for s in args.worker[1].split(",")], args.tol, args.budget)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
