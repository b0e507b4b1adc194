"""``python -m benchmarks.bench_packing [--quick] [--huge] ...``: packing solver timings as a table.

The issue's case: a 3-D packing of SS304 spheres (R = 1 mm), eps = 0.005,
dT = 200 K (300 -> 500 K, h = 1e6 W/m^2K at both walls), periodic sides. Two
packings per size: a regular FCC (compressed along [001]) and a perturbed,
polydisperse one (the same FCC sites, every radius shrunk by a seeded uniform
fraction in [0, 0.2 %), so some contacts open and the forces spread). Each
row is the median wall time of ``thermoopt.solve`` over ``--repeat`` runs
(a fresh scene each run; the verification and stability check included),
with its method, iterations, residual and rattlers. Random rows: a jammed
packing from ``thermoopt.packing.random.random_packing`` (spheropack's
Lubachevsky-Stillinger, radii spread 10 %, seed 1), generated once and cached
by ``benchmarks.packings.random_packing_cached`` (not timed), solved
``--repeat`` times; ``--random-sizes`` picks the sizes (the cache holds 1e3 and
1e4 after ``python -m benchmarks.packings``), and ``--huge`` adds 100,000
(solved once, whatever ``--repeat`` says). The last column is the peak
resident memory of the process after the row (``resource.getrusage``).

Sweeps and fits solve a packing again and again at neighbouring loads, each
solve warm-started from the last answer (``guess=``): the two "warm" columns
time that, from the row's answer, at t_hot + 10 K and at strain + 10 % (median
of ``--repeat`` solves; the cold start's trust-region relaxation of the
affinely compressed packing is what a warm start skips).
"""
from __future__ import annotations

import argparse
import resource
import statistics
import time

import thermoopt

TARGETS = {1_000: 1.0, 10_000: 10.0, 100_000: 300.0}
SIZES = {1_000: [6, 6, 7], 10_000: [14, 14, 13]}  # 1,008 and 10,192 spheres
RANDOM_SIZES = (1_000, 10_000)
HUGE = 100_000
LOAD = {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e6}
#: The neighbouring loads of the warm-start columns.
WARM_STEPS = ({"t_hot": LOAD["t_hot"] + 10.0}, {"strain": 1.1 * LOAD["strain"]})


def packing_scene(cells, spread: float, load: dict | None = None) -> thermoopt.Scene:
    return thermoopt.Scene.from_dict({
        "packing": {"lattice": "fcc", "cells": list(cells), "radius": 1e-3, "material": "SS304",
                    "radius_spread": spread, "seed": 1},
        "load": dict(LOAD, **(load or {}))})


def warm_times(make, answer, repeat: int) -> list[str]:
    """Median wall time (s) of a solve at each of WARM_STEPS warm-started from ``answer``; make(load) -> scene."""
    out = []
    for step in WARM_STEPS:
        times = []
        for _ in range(repeat):
            s = make(step)
            t = time.perf_counter()
            r = thermoopt.solve(s, guess=answer)
            times.append(time.perf_counter() - t)
        out.append(f"{statistics.median(times):.2f} ({r.iterations})")
    return out


def run(sizes: dict, repeat: int) -> list[list]:
    rows = []
    for target_n, cells in sizes.items():
        for label, spread in (("fcc", 0.0), ("fcc, radii -0..0.2 %", 0.002)):
            times, r = [], None
            for _ in range(repeat):
                s = packing_scene(cells, spread)
                t = time.perf_counter()
                r = thermoopt.solve(s)
                times.append(time.perf_counter() - t)
            med = statistics.median(times)
            goal = TARGETS.get(target_n)
            warm = warm_times(lambda step: packing_scene(cells, spread, step), r, repeat)
            rows.append([s.n, label, r.method, r.iterations, f"{r.residual:.1e}", len(r.rattlers),
                         f"{med:.2f}", *warm, f"{goal:g}" if goal else "", "yes" if goal and med <= goal else "no",
                         f"{peak_mb():.0f}"])
    return rows


def peak_mb() -> float:
    """Peak resident memory of this process so far (MB; Linux reports ru_maxrss in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_random(sizes, repeat: int) -> list[list]:
    from thermoopt.packing.scene import PackingScene

    from .packings import random_packing_cached

    rows = []
    for n in sizes:
        p, _ = random_packing_cached(n)
        times, r = [], None
        for _ in range(1 if n >= HUGE else repeat):
            s = PackingScene.from_packing(p, LOAD)
            t = time.perf_counter()
            r = thermoopt.solve(s)
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        goal = TARGETS.get(n)
        warm = warm_times(lambda step: PackingScene.from_packing(p, dict(LOAD, **step)), r,
                          1 if n >= HUGE else repeat)
        rows.append([s.n, "random (LS, radii +-10 %)", r.method, r.iterations, f"{r.residual:.1e}", len(r.rattlers),
                     f"{med:.2f}", *warm, f"{goal:g}" if goal else "", "yes" if goal and med <= goal else "no",
                     f"{peak_mb():.0f}"])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 1,000 only")
    ap.add_argument("--no-random", action="store_true", help="lattices only (random packings need spheropack)")
    ap.add_argument("--no-lattices", action="store_true", help="random packings only")
    ap.add_argument("--huge", action="store_true", help="also a random packing of 100,000 spheres (solved once)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per row (median reported)")
    ap.add_argument("--random-sizes", type=int, nargs="+", default=list(RANDOM_SIZES),
                    help=f"random packing sizes (default {' '.join(map(str, RANDOM_SIZES))}; --quick: the first)")
    args = ap.parse_args(argv)
    sizes = {1_000: SIZES[1_000]} if args.quick else SIZES
    rows = [] if args.no_lattices else run(sizes, args.repeat)
    if not args.no_random:
        random_sizes = args.random_sizes[:1] if args.quick else args.random_sizes + ([HUGE] if args.huge else [])
        rows += run_random(random_sizes, args.repeat)
    head = ["N", "packing", "method", "iterations", "residual", "rattlers", "median s",
            "warm t_hot+10 K: s (its)", "warm strain+10 %: s (its)", "target s", "met", "peak MB"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
