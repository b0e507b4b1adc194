"""Sweep throughput and memory: scenes per second end to end, against a loop over thermoopt.solve.

    python benchmarks/bench_sweep.py            # N = 10 SS304, strain x dT grid of 317 x 317 = 100,489 points
    python benchmarks/bench_sweep.py --big      # also a 1000 x 1000 = 1,000,000-point sweep: time and peak memory
    python benchmarks/bench_sweep.py --threads 1 --workers 2   # other ways to run the same sweep
    python benchmarks/bench_sweep.py --stability   # also the rate with and without no-equilibrium points

Every sweep runs as ``python -m thermoopt sweep SCENE.toml --out results.csv``
in a fresh process, so the time includes reading the scene, solving,
verifying and writing (and fsyncing) the CSV. The process start-up (imports,
CasADi set-up) is measured on a one-point sweep and taken out. Peak memory
is the child's maximum resident set size: a streaming sweep's is the same
for 1e5 and 1e6 points. The single-loop rate is ``thermoopt.solve`` called
once per point of the same grid. The machine is shared: the CPU time of the
sweep process is reported beside the wall time.

``--stability`` runs the same grid a second time with t_ref = 1300 K (a
stability map: the chain is cooled below its reference temperature, and a
part of the grid has no equilibrium at all) and prints both rates: points
without equilibrium are decided by the batched existence test, so they cost
about what solved points do.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: The swept chain: N = 10 SS304 spheres, h_w = 1e7 W/(m^2 K) (the library scene problems/ss304.toml).
BASE = ROOT / "problems" / "ss304.toml"
#: The strain x t_hot grid appended to it.
GRID = """
[sweep]
"load.strain" = {{ start = 0.005, stop = 0.1, num = {n1} }}
"load.t_hot" = {{ start = 300.0, stop = 1300.0, num = {n2} }}
"""


def run_sweep(folder: Path, n1: int, n2: int, extra: list[str], t_ref: float = 300.0) -> dict:
    """One CLI sweep in a child process: wall time, CPU time, peak RSS, rows written, rows converged."""
    scene = folder / f"grid_{n1}x{n2}.toml"
    scene.write_text(BASE.read_text() + GRID.format(n1=n1, n2=n2))
    out = folder / f"grid_{n1}x{n2}.csv"
    for p in (out, Path(str(out) + ".partial"), Path(str(out) + ".sweep.json")):
        if p.exists():
            p.unlink()
    cmd = [sys.executable, "-m", "thermoopt", "sweep", str(scene), "--out", str(out), "--quiet",
           "--set", f"load.t_ref={t_ref!r}", *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    stdout, stderr = proc.stdout.read().decode(), proc.stderr.read().decode()
    if proc.returncode != 0:
        raise SystemExit(f"sweep failed ({proc.returncode}): {stderr}")
    with open(out, "rb") as fh:
        rows = sum(block.count(b"\n") for block in iter(lambda: fh.read(1 << 22), b"")) - 1
    size = out.stat().st_size
    with open(out) as fh:
        header = fh.readline().rstrip("\n").split(",")
        col = header.index("converged")
        converged = sum(line.split(",")[col] == "true" for line in fh)
    out.unlink()
    return {"points": n1 * n2, "rows": rows, "wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024, "summary": stdout.strip(), "bytes": size, "converged": converged}


def single_loop(points: int = 200) -> float:
    """Scenes per second of ``thermoopt.solve`` called once per grid point (same grid, same machine)."""
    import thermoopt

    base = thermoopt.Scene.from_toml(BASE)
    rng = np.random.default_rng(0)
    strains = rng.uniform(0.005, 0.1, points)
    hots = rng.uniform(300.0, 1300.0, points)
    thermoopt.solve(base)  # build the cached CasADi functions first, as a sweep's start-up does
    t0 = time.perf_counter()
    for e, th in zip(strains, hots):
        thermoopt.solve(base.replace({"load.strain": float(e), "load.t_hot": float(th)}))
    return points / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--big", action="store_true", help="also run the 1,000,000-point sweep (time and memory)")
    ap.add_argument("--threads", type=int, help="--threads for the sweep (default: the machine's cores)")
    ap.add_argument("--workers", type=int, help="run on a local Dask cluster of N workers instead")
    ap.add_argument("--grid", type=int, default=317, help="points per axis of the main grid (default 317)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the start-up and main sweeps (median and best)")
    ap.add_argument("--stability", action="store_true",
                    help="also the same grid with t_ref = 1300 K, where part of it has no equilibrium")
    args = ap.parse_args(argv)
    extra = []
    if args.threads:
        extra += ["--threads", str(args.threads)]
    if args.workers:
        extra += ["--workers", str(args.workers)]
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"machine: {os.cpu_count()} cores, load average {load:.2f} at start; options: {' '.join(extra) or '-'}")
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        # interleaved, so that a change in the machine's load hits both alike
        starts, mains = [], []
        for _ in range(max(1, args.repeat)):
            starts.append(run_sweep(folder, 1, 1, extra))
            mains.append(run_sweep(folder, args.grid, args.grid, extra))
        big = run_sweep(folder, 1000, 1000, extra) if args.big else None
        maps = [run_sweep(folder, args.grid, args.grid, extra, t_ref=1300.0)
                for _ in range(max(1, args.repeat))] if args.stability else []
    start = sorted(starts, key=lambda r: r["wall"])[len(starts) // 2]
    main_run = sorted(mains, key=lambda r: r["wall"])[len(mains) // 2]
    assert all(r["rows"] == r["points"] for r in mains)
    rates = sorted(r["points"] / max(r["wall"] - s["wall"], 1e-9) for r, s in zip(mains, starts))
    rate = rates[len(rates) // 2]
    cpu_rate = main_run["points"] / max(main_run["cpu"] - start["cpu"], 1e-9)
    inside = sorted(float(r["summary"].split("(")[-1].split(" points/s")[0].replace(",", "")) for r in mains)
    loop = single_loop()
    print(f"start-up (one-point sweep):      {start['wall']:.2f} s wall, {start['cpu']:.2f} s CPU, "
          f"peak {start['rss_mb']:.0f} MB (median of {len(starts)})")
    print(f"{main_run['points']:,}-point sweep:          {main_run['wall']:.2f} s wall, "
          f"{main_run['cpu']:.2f} s CPU, peak {main_run['rss_mb']:.0f} MB, "
          f"{main_run['bytes'] / 1e6:.1f} MB of CSV (median)")
    print(f"  end to end, start-up aside:    {rate:,.0f} scenes/s median, {rates[-1]:,.0f} best (wall); "
          f"{cpu_rate:,.0f} scenes per CPU-second")
    print(f"  timed inside the sweep:        {inside[len(inside) // 2]:,.0f} scenes/s median, {inside[-1]:,.0f} best "
          "(scene read to last fsync, imports aside)")
    print(f"single loop over thermoopt.solve: {loop:,.0f} scenes/s  (speed-up {rate / loop:,.0f}x)")
    if maps:
        print("\nsweep rate with and without points that have no equilibrium (start-up aside; median of "
              f"{len(maps)}; the machine is shared, so CPU time is given too):")
        print("| grid | points | without equilibrium | scenes/s (wall) | scenes per CPU-second |")
        print("|---|---:|---:|---:|---:|")
        for name, runs in (("t_ref = t_cold = 300 K (every point solves)", mains),
                           ("t_ref = 1300 K (a stability map)", maps)):
            wall = sorted(r["points"] / max(r["wall"] - s["wall"], 1e-9) for r, s in zip(runs, starts))
            cpu = sorted(r["points"] / max(r["cpu"] - s["cpu"], 1e-9) for r, s in zip(runs, starts))
            share = 1 - runs[0]["converged"] / runs[0]["points"]
            print(f"| {name} | {runs[0]['points']:,} | {share:.1%} | {wall[len(wall) // 2]:,.0f} | "
                  f"{cpu[len(cpu) // 2]:,.0f} |")
    if big is not None:
        assert big["rows"] == big["points"]
        big_rate = big["points"] / (big["wall"] - start["wall"])
        print(f"{big['points']:,}-point sweep:        {big['wall']:.2f} s wall, {big['cpu']:.2f} s CPU, "
              f"{big_rate:,.0f} scenes/s, peak {big['rss_mb']:.0f} MB ({big['bytes'] / 1e6:.0f} MB of CSV)")
        print(f"  memory: peak {big['rss_mb']:.0f} MB for 1e6 points against {main_run['rss_mb']:.0f} MB for "
              f"{main_run['points']:,} and {start['rss_mb']:.0f} MB for one point "
              f"({'flat' if big['rss_mb'] < 1.25 * main_run['rss_mb'] else 'NOT flat'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
