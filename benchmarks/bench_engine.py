"""The engine's performance table (issue 2), measured side by side with scipy in one run.

Scene: SS304, R = 1 mm, eps = 0.025, dT = 300 K, h_wall = 1e7 (the INTERFACE.md
example), default method (auto), tol = 1e-10. Rows:

- N = 10: repeated solve with the structure cached, end to end from Python
  (``thermoopt.solve(scene)``: scales, solve, verification, Result), median;
- N = 100 and N = 1000: the ratio of ``scipy.optimize.root(method="hybr")``
  (finite-difference Jacobian, same scene, same tolerance) to auto;
- N = 1e5 and N = 1e6: time per solve, build (scene + first solve) and peak
  resident memory, each in a fresh process (``benchmarks.scaling``).

``python -m benchmarks.bench_engine`` prints the table; ``--profile`` adds
cProfile's top entries for auto at N = 10 and N = 1e5.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import re
import statistics
import sys
import time

import thermoopt
from thermoopt import methods

from . import peers, scaling
from .common import STEEL, Config, Context, Section, fmt_time, md_table, no_gc, scene, verdict


def repeated_small(n: int = 10, budget: float = 2.0) -> dict:
    """Median (and spread) of repeated end-to-end auto solves, every one verified."""
    sc = scene(n, **STEEL)
    thermoopt.solve(sc)  # warm-up: builds and caches the structure
    native = methods.build_native(sc)  # and its generated C code (else built after some solves, in the background)
    times, all_ok, res = [], True, 0.0
    with no_gc():
        t_end = time.perf_counter() + budget
        while time.perf_counter() < t_end or len(times) < 50:
            t0 = time.perf_counter()
            r = thermoopt.solve(sc)
            times.append(time.perf_counter() - t0)
            all_ok &= bool(r.converged)
            res = max(res, r.residual)
    times.sort()
    q = lambda f: times[min(len(times) - 1, int(f * len(times)))]
    return {"median": statistics.median(times), "p10": q(0.1), "p90": q(0.9), "repeats": len(times),
            "verified": all_ok, "residual": res, "method": r.method, "native": native}


def profile(n: int, repeats: int, top: int = 14) -> str:
    """cProfile of ``thermoopt.solve`` (auto) on the steel chain: the top entries by own time."""
    sc = scene(n, **STEEL)
    thermoopt.solve(sc)
    methods.build_native(sc)  # as repeated_small: the settled structure
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(repeats):
        thermoopt.solve(sc)
    pr.disable()
    out = io.StringIO()
    st = pstats.Stats(pr, stream=out)
    st.sort_stats("tottime").print_stats(top)
    text = out.getvalue()
    # keep the table, drop pstats' preamble paths
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if "ncalls" in ln), 0)
    head = next((ln.strip() for ln in lines if "function calls" in ln), "")
    body = "\n".join(ln.rstrip() for ln in lines[start:] if ln.strip())
    # shorten paths: the repository's own files relative to it, libraries relative to site-packages
    root = os.path.dirname(os.path.dirname(os.path.abspath(thermoopt.__file__))) + os.sep
    body = re.sub(r"\S*site-packages/", "", body.replace(root, ""))
    return f"N = {n}, {repeats} solves: {head}\n{body}"


def plastic_rows(quick: bool) -> list[list[str]]:
    """The Thornton-Ning law beside Hertz on the same scenes: a plastic one, an elastic one, and a cycle path."""
    def median(sc, k):
        thermoopt.solve(sc)
        times = []
        for _ in range(k):
            t0 = time.perf_counter()
            r = thermoopt.solve(sc)
            times.append(time.perf_counter() - t0)
        return statistics.median(times), r

    k = 5 if quick else 30
    rows = []
    for label, kw in (("plastic scene (STEEL)", STEEL),
                      ("elastic scene (PTFE, eps = 1e-4, dT = 2 K)", dict(material="PTFE", strain=1e-4, dT=2.0,
                                                                           h=1e6))):
        for n in (10, 1000):
            th, rh = median(scene(n, **kw), k)
            tp, rp = median(thermoopt.Scene.from_dict({**scene(n, **kw).to_dict(),
                                                        "model": {"contact": "thornton-ning"}}), k)
            rows.append([f"thornton-ning, {label}, N = {n}: time per solve (Hertz alongside)", "–",
                         f"{fmt_time(tp)} ({rp.method}; Hertz {fmt_time(th)}, {rh.method}); F = {rp.force:.4g} N "
                         f"(Hertz {rh.force:.4g} N)", verdict(None)])
    tab = thermoopt.Scene.from_dict({**scene(10, **STEEL).to_dict(),
                                     "model": {"contact": "thornton-ning", "properties": "temperature"}})
    tt, rt = median(tab, 1 if quick else 5)
    rows.append(["thornton-ning with SS304's handbook tables (properties = temperature), STEEL, N = 10: time per "
                 "solve", "–", f"{fmt_time(tt)} ({rt.method}); F = {rt.force:.4g} N", verdict(None)])
    cyc = thermoopt.Scene.from_dict({**scene(10, **STEEL).to_dict(), "model": {"contact": "thornton-ning"}})
    cyc = cyc.replace({"load.t_hot": 300.0, "load.path": [{"t_hot": 300.0 + 5.0 * j} for j in range(1, 11)]
                       + [{"t_hot": 350.0 - 5.0 * j} for j in range(1, 11)]})
    tc, rc = median(cyc, 1 if quick else 5)
    rows.append(["thornton-ning, N = 10, heat-cool path of 20 entries (300 -> 350 -> 300 K)", "–",
                 f"{fmt_time(tc)} ({fmt_time(tc / 20)} per entry), {sum(e['steps'] for e in rc.path)} steps",
                 verdict(None)])
    return rows


def rows_for(cfg: Config) -> dict:
    if cfg.quick:
        return {"repeat": 10, "ratios": (30,), "large": (1000,)}
    return {"repeat": 10, "ratios": (100, 1000), "large": (100_000, 1_000_000)}


RATIO_TARGET = {100: 30.0, 1000: 1000.0}
# issue 10 tightened the N = 1e6 solve from 2 s (issue 2) to 0.5 s
LARGE_TARGET = {100_000: {"solve_s": 0.15}, 1_000_000: {"solve_s": 0.5, "build_s": 10.0, "peak_mb": 1536.0}}


def run(cfg: Config, ctx: Context, with_profile: bool = True) -> Section:
    t_start = time.perf_counter()
    plan = rows_for(cfg)
    table, data = [], {}
    cfg.log(f"  engine: N = {plan['repeat']} repeated solves")
    small = repeated_small(plan["repeat"], 0.3 if cfg.quick else 2.0)
    data["n10"] = {k: v for k, v in small.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    table.append([f"N = {plan['repeat']}, repeated solve, structure cached, verified (median; p10–p90)",
                  "<= 100 µs" if not cfg.quick else "–",
                  f"{fmt_time(small['median'])} ({fmt_time(small['p10'])}–{fmt_time(small['p90'])}), "
                  f"{small['repeats']} solves, all verified: {'yes' if small['verified'] else 'NO'}, "
                  f"ran as {small['method']}" + (" (generated C)" if small["native"] else ""),
                  verdict(None if cfg.quick else small["verified"] and small["median"] <= 100e-6)])
    for n in plan["ratios"]:
        res = peers.measure(cfg, ctx, n)
        a, h = res["rows"]["auto"], res["rows"]["scipy-hybr"]
        ratio = h["time"] / a["time"] if a["converged"] else None
        data[f"ratio_{n}"] = ratio
        target = RATIO_TARGET.get(n)
        table.append([f"N = {n}: scipy hybr / auto", f">= {target:g}x" if target else "–",
                      f"{ratio:.3g}x (auto {fmt_time(a['time'])}, hybr {fmt_time(h['time'])}, "
                      f"hybr verified: {'yes' if h['verified'] else 'no'})" if ratio else "auto failed",
                      verdict(None if not target else bool(ratio and ratio >= target))])
    for n in plan["large"]:
        cfg.log(f"  engine: auto at N = {n}")
        timeout = 60.0 if cfg.quick else (240.0 if n >= 1_000_000 else 150.0)
        (rec,) = scaling.measure(cfg, ctx, "auto", [n], timeout)
        targets = LARGE_TARGET.get(n, {"solve_s": None})
        for key in ("solve_s", "build_s", "peak_mb"):
            if key not in targets and n in LARGE_TARGET:
                continue
            limit = targets.get(key)
            name = {"solve_s": "time per solve", "build_s": "build (scene + first solve)",
                    "peak_mb": "peak resident memory"}[key]
            if "failed" in rec or not rec.get("converged"):
                shown, ok = rec.get("failed", "not verified"), False
            else:
                val = rec[key]
                shown = f"{val:.0f} MB" if key == "peak_mb" else fmt_time(val)
                ok = None if limit is None else val <= limit
                data[f"{key}_{n}"] = val
            unit = "MB" if key == "peak_mb" else "s"
            table.append([f"N = {n:g}: {name}", f"<= {limit:g} {unit}" if limit else "–", shown,
                          verdict(ok if limit else None)])
    cfg.log("  engine: the plastic law")
    table.extend(plastic_rows(cfg.quick))
    md = ("Scene: SS304, R = 1 mm, eps = 0.025, dT = 300 K, h_wall = 1e7 W/(m^2 K), default method (auto), "
          "tol = 1e-10; scipy: `scipy.optimize.root(method='hybr')`, finite-difference Jacobian, same scene, "
          "same tolerance, same run (see the peer table). Large N: fresh processes (see scaling).\n\n"
          + md_table(["measurement", "target", "measured", "verdict"], table))
    if with_profile:
        cfg.log("  engine: profiles")
        big = 1000 if cfg.quick else 100_000
        prof = [profile(10, 50 if cfg.quick else 500), profile(big, 1 if cfg.quick else 3)]
        md += ("\n\nWhere the time goes (cProfile of `thermoopt.solve(scene)` on this scene, sorted by own "
               "time; profiling inflates small calls):\n\n```\n" + "\n\n".join(prof) + "\n```")
    return Section("Engine performance (issue 2)", md, data=data, seconds=time.perf_counter() - t_start)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Print the engine's performance table (issue 2).")
    ap.add_argument("--quick", action="store_true", help="small sizes, seconds")
    ap.add_argument("--profile", action="store_true", help="add cProfile top entries at N = 10 and 1e5")
    args = ap.parse_args(argv)
    cfg = Config(quick=args.quick)
    sec = run(cfg, Context(), with_profile=args.profile)
    print(sec.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
