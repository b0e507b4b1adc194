"""Stability map of the packing solver: what ``thermoopt.solve`` answers over strain x wall temperature.

For each packing (sc, bcc, fcc, square, hex lattices and a small random
packing, SS304, t_cold = t_ref = 300 K, each with periodic sides and between
side walls that touch its outer spheres) and each point of a
strain x t_hot grid (cooled, dT = 0 and heated), the default strategy is run
and its answer classified:

- ``stable``: verified, and the stiffness at frozen temperatures has no
  negative eigenvalue beyond rounding;
- ``saddle``: verified, with the "unstable equilibrium" warning (a true
  property of frictionless sc, bcc and square lattices, docs/packings.md);
- ``lost (checked)``: ContactLost, and confirmed: either the solver proved
  the packing loose, or the continuation located the opening at
  t_hot* between t_cold and t_hot, and the point 10 % of the way back from
  t_hot* towards t_cold solves (closer, at 1 %, the inner solves can stall at
  the verifier's tolerance: docs/packings.md);
- ``lost (unchecked)``: ContactLost whose opening does not check out;
- ``no convergence``: ConvergenceError; ``error``: anything else.

    python -m benchmarks.packing_stability [--quick] [--out docs/img/packing_stability.png]

Writes a CSV beside the chart and prints the markdown table of docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import csv
import os
import time
from collections import Counter

import numpy as np

import thermoopt
from thermoopt.errors import ContactLost, ConvergenceError
from thermoopt.packing.random import random_packing
from thermoopt.packing.scene import PackingScene

STRAINS = (0.0005, 0.002, 0.01, 0.03)
T_HOT = (100.0, 200.0, 300.0, 450.0, 700.0, 1000.0)
LOAD = {"t_cold": 300.0, "h_wall": 1e6}
LATTICES = {"sc": [2, 2, 2], "bcc": [2, 2, 2], "fcc": [2, 2, 2], "square": [3, 3], "hex": [3, 3]}
CLASSES = ("stable", "saddle", "lost (checked)", "lost (unchecked)", "no convergence", "error")
COLOURS = ("#2ca02c", "#98df8a", "#9ecae1", "#9467bd", "#ff7f0e", "#d62728")


#: Side conditions mapped, and the suffix of their packings' names (periodic ones keep the plain names).
SIDES = {"periodic": "", "walls": ", side walls"}


def scenes(quick: bool = False) -> dict:
    """{name: function (strain, t_hot) -> scene} of the packings mapped."""
    out = {}
    for sides, suffix in SIDES.items():
        for lat, cells in LATTICES.items():
            base = {"packing": {"lattice": lat, "cells": cells, "radius": 1e-3, "material": "SS304", "sides": sides}}
            out[f"{lat} {'x'.join(map(str, cells))}{suffix}"] = (
                lambda strain, t_hot, base=base: thermoopt.Scene.from_dict(
                    {**base, "load": {**LOAD, "strain": strain, "t_hot": t_hot}}))
        if not quick:
            p = random_packing(30, 1e-3, spread=0.2, seed=1, method="relax", sides=sides)
            out[f"random N=30{suffix}"] = lambda strain, t_hot, p=p: PackingScene.from_packing(
                p, {**LOAD, "strain": strain, "t_hot": t_hot})
    return out


def classify(make, strain: float, t_hot: float) -> dict:
    """One grid point: its class, wall time, and what the solver said."""
    t0 = time.perf_counter()
    row = {"strain": strain, "t_hot": t_hot, "opening": "", "message": ""}
    try:
        r = thermoopt.solve(make(strain, t_hot))
        row["class"] = "saddle" if any(w.startswith("unstable equilibrium") for w in r.warnings) else "stable"
        row["force"] = r.force
    except ContactLost as exc:
        row["message"] = str(exc)
        opening = exc.info.get("opening")
        if opening is None:  # a proof by the solver itself (loose at its largest radii)
            row["class"] = "lost (checked)" if "no closed load path" in str(exc) else "lost (unchecked)"
        else:
            t_star = opening["value"]
            row["opening"] = f"{t_star:.6g}"
            back = t_star + 0.1 * (LOAD["t_cold"] - t_star)
            try:
                ok = thermoopt.solve(make(strain, back)).converged
            except Exception:  # noqa: BLE001 - the check point failing is what is being recorded
                ok = False
            between = min(LOAD["t_cold"], t_hot) <= t_star <= max(LOAD["t_cold"], t_hot)
            row["class"] = "lost (checked)" if ok and between else "lost (unchecked)"
    except ConvergenceError as exc:
        row["class"], row["message"] = "no convergence", str(exc)
    except Exception as exc:  # noqa: BLE001 - a crash is a result of the map
        row["class"], row["message"] = "error", f"{type(exc).__name__}: {exc}"
    row["seconds"] = time.perf_counter() - t0
    return row


def run(quick: bool = False) -> dict:
    strains = STRAINS[::2] if quick else STRAINS
    t_hots = T_HOT[::2] if quick else T_HOT
    return {name: [classify(make, e, t) for e in strains for t in t_hots] for name, make in scenes(quick).items()}


def table(results: dict) -> str:
    lines = ["| packing | N points | " + " | ".join(CLASSES) + " | median s / point | max s |",
             "|---|---:|" + "---:|" * len(CLASSES) + "---:|---:|"]
    for name, rows in results.items():
        c = Counter(r["class"] for r in rows)
        secs = [r["seconds"] for r in rows]
        lines.append(f"| {name} | {len(rows)} | " + " | ".join(str(c.get(k, 0)) for k in CLASSES)
                     + f" | {np.median(secs):.2f} | {max(secs):.1f} |")
    return "\n".join(lines)


def chart(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    names = list(results)
    # one row per side condition (a name without a side suffix is periodic)
    side = {n: next((k for k, x in SIDES.items() if x and n.endswith(x)), "periodic") for n in names}
    rows_of = [r for r in ([n for n in names if side[n] == k] for k in SIDES) if r]
    ncol = max(len(r) for r in rows_of)
    fig, grid_axes = plt.subplots(len(rows_of), ncol, figsize=(2.6 * ncol, 3.0 * len(rows_of) + 0.4),
                                  sharey=True, squeeze=False)
    placed = [(grid_axes[i, j], name) for i, row in enumerate(rows_of) for j, name in enumerate(row)]
    for i, row in enumerate(rows_of):
        for j in range(len(row), ncol):
            grid_axes[i, j].set_visible(False)
    for ax, name in placed:
        rows = results[name]
        strains = sorted({r["strain"] for r in rows})
        t_hots = sorted({r["t_hot"] for r in rows})
        grid = np.zeros((len(strains), len(t_hots)))
        for r in rows:
            grid[strains.index(r["strain"]), t_hots.index(r["t_hot"])] = CLASSES.index(r["class"])
        ax.imshow(grid, cmap=ListedColormap(COLOURS), vmin=-0.5, vmax=len(CLASSES) - 0.5, origin="lower",
                  aspect="auto")
        ax.set_xticks(range(len(t_hots)), [f"{t:g}" for t in t_hots], rotation=60, fontsize=7)
        ax.set_yticks(range(len(strains)), [f"{e:g}" for e in strains], fontsize=7)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t_hot (K), t_cold = 300 K", fontsize=7)
    for i in range(len(rows_of)):
        grid_axes[i, 0].set_ylabel("strain")
    fig.legend(handles=[Patch(color=c, label=k) for k, c in zip(CLASSES, COLOURS)], loc="lower center", ncol=6,
               fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=130)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="half the grid, lattices only (both side conditions)")
    ap.add_argument("--out", default=os.path.join("docs", "img", "packing_stability.png"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results = run(args.quick)
    with open(os.path.splitext(args.out)[0] + ".csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["packing", "strain", "t_hot", "class", "opening_t_hot", "seconds", "message"])
        for name, rows in results.items():
            for r in rows:
                w.writerow([name, r["strain"], r["t_hot"], r["class"], r["opening"], f"{r['seconds']:.3f}",
                            r["message"]])
    chart(results, args.out)
    print(table(results))
    print(f"\n{sum(len(v) for v in results.values())} points in {time.perf_counter() - t0:.0f} s; load "
          f"{os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
