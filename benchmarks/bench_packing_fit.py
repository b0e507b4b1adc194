"""Packing fits: recover h_wall and alpha from synthetic data of the packing solver, and time it.

Data: T at every sphere (sigma 0.01 K) and the hot wall's force (sigma 1e-4 F), made at h_wall = 5e4
W/(m^2 K) and alpha = 1.6e-5 1/K; the fit starts at h_wall = 3e5 and the library's alpha (1.73e-5).

    python -m benchmarks.bench_packing_fit

Prints the markdown table of docs/fitting.md ("Packing scenes").
"""
from __future__ import annotations

import os
import time

import thermoopt
from thermoopt.inverse import fit

CASES = {"hex 2x3 (N = 12)": {"lattice": "hex", "cells": [2, 3]},
         "fcc 2x2x3 (N = 48)": {"lattice": "fcc", "cells": [2, 2, 3]}}
TRUE = {"h_wall": 5e4, "alpha": 1.6e-5}


def case(spec: dict, starts: int) -> dict:
    base = {"packing": {**spec, "radius": 1e-3, "material": "SS304"},
            "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0, "h_wall": TRUE["h_wall"]}}
    scene = thermoopt.Scene.from_dict(base)
    truth = thermoopt.solve(scene.replace({"packing.material": {"name": "SS304", "E": 193e9, "nu": 0.29, "k": 16.2,
                                                                "alpha": TRUE["alpha"]}}))
    n = scene.n
    data = {"particle": list(range(1, n + 1)) + ["wall"], "T": [float(t) for t in truth.T] + [None],
            "sigma_T": [0.01] * n + [None], "force": [None] * n + [truth.force],
            "sigma_force": [None] * n + [1e-4 * truth.force]}
    t0, c0 = time.perf_counter(), time.process_time()
    f = fit(scene.replace({"load.h_wall": 3e5}), data, ["h_wall", "alpha"], starts=starts)
    return {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "fit": f,
            "err": max(abs(f.params[k] / v - 1) for k, v in TRUE.items())}


def main() -> int:
    print("| packing | starts | wall | CPU | iterations | converged | max rel. error | stderr h_wall, alpha |")
    print("|---|---:|---:|---:|---:|---|---:|---|")
    for name, spec in CASES.items():
        for starts in (1, 3):
            r = case(spec, starts)
            f = r["fit"]
            se = ", ".join(f"{f.stderr[k]:.3g}" if f.stderr[k] is not None else "null" for k in TRUE)
            print(f"| {name} | {starts} | {r['wall']:.2f} s | {r['cpu']:.2f} s | {f.iterations} | {f.converged} | "
                  f"{r['err']:.1e} | {se} |")
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
