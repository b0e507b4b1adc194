"""Packing sweeps with and without warm starts from the neighbour (``thermoopt.sweeps.chunk``).

13-point sweeps of an fcc 2x2x3 lattice (48 spheres) over load.t_hot and over load.strain, and of a
30-sphere random packing over load.t_hot; each run with ``PACKING_WARM_STARTS`` on and off, the best of
``--repeat`` wall times and the total iterations (the same every run).

    python -m benchmarks.bench_packing_sweep [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import time

import thermoopt
import thermoopt.sweeps.chunk as chunk
from thermoopt.packing.random import random_packing
from thermoopt.packing.scene import PackingScene
from thermoopt.sweeps import sweep


def cases():
    fcc = thermoopt.Scene.from_dict({"packing": {"lattice": "fcc", "cells": [2, 2, 3], "radius": 1e-3,
                                                 "material": "SS304"},
                                     "load": {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0}})
    rnd = PackingScene.from_packing(random_packing(30, 1e-3, spread=0.2, seed=1, method="relax"),
                                    {"strain": 0.005, "t_cold": 300.0, "t_hot": 500.0})
    t_hot = {"load.t_hot": [300.0 + 50 * i for i in range(13)]}
    return [("fcc 2x2x3, t_hot 300..900 K", fcc, t_hot),
            ("fcc 2x2x3, strain 0.002..0.014", fcc, {"load.strain": [0.002 + 0.001 * i for i in range(13)]}),
            ("random N=30, t_hot 300..900 K", rnd, t_hot)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print("| sweep (13 points) | warm: wall (best) | iterations | converged | cold: wall (best) | iterations | "
          "converged |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, scene, grid in cases():
        row = []
        for warm in (True, False):
            chunk.PACKING_WARM_STARTS = warm
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                tab = sweep(scene, grid)
                best = min(best, time.perf_counter() - t0)
            row += [f"{best:.2f} s", str(int(tab["iterations"].sum())), f"{int(tab['converged'].sum())}/13"]
        chunk.PACKING_WARM_STARTS = True
        print(f"| {name} | " + " | ".join(row) + " |")
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
