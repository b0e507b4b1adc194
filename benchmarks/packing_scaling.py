"""``python -m benchmarks.packing_scaling [--random N ...] [--fcc N ...] [--repeat 3] [--no-docs]``: the
packing solver's cost against N, charted.

The issue's scene (a 3-D random packing of SS304, R = 1 mm, radii +-10 %,
spheropack LS, periodic sides, eps = 0.005, 300 K / 500 K, h = 1e6 W/m^2K:
``bench_packing.LOAD``) at every size of ``--random``, beside the perturbed FCC
lattice of ``bench_packing`` (radii shrunk by a seeded 0..0.2 %) at the sizes of
``--fcc``. Each size runs in its own process, so that its peak resident memory
is its own and no size inherits another's caches; a process solves the scene
cold ``--repeat`` times (one at N >= ``ONCE``), then warm-started from its
answer at t_hot + 10 K, the step a sweep takes (``bench_packing.WARM_STEPS``).
A process that passes ``--timeout`` seconds or ``--memory`` GB resident is
stopped, and its row says so instead of a time.

Writes the table and the chart (time and peak memory against N, with the
issue's targets and the fitted exponents) to docs/benchmarks.md (section
``SECTION``), docs/img/packing_scaling.png and docs/img/packing_scaling.csv;
``--from-csv`` redraws both from the CSV without solving.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .bench_packing import LOAD, TARGETS, WARM_STEPS
from .dem import _slope, write_section
from .machine import info

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Packing solver: cost against N (issue 12)"
CSV = ROOT / "docs" / "img" / "packing_scaling.csv"
PNG = ROOT / "docs" / "img" / "packing_scaling.png"
RANDOM_SIZES = (100, 250, 500, 1_000, 10_000)
#: Perturbed FCC cells (cx, cy, cz) by sphere count (4 cx cy cz): 108 ... 100,800.
FCC_CELLS = {108: (3, 3, 3), 500: (5, 5, 5), 1_008: (6, 6, 7), 4_000: (10, 10, 10), 10_192: (14, 14, 13),
             100_800: (30, 30, 28)}
FCC_SPREAD = 0.002
#: At and above this size a process solves cold once (and warm once).
ONCE = 5_000
FIELDS = ("kind", "n", "status", "cold_s", "cold_runs", "iterations", "warm_s", "warm_iterations", "residual",
          "rattlers", "F_hot", "peak_mb", "load", "measured")


def scene(kind: str, n: int, step: dict | None = None):
    """The benchmark scene of ``kind`` ('random' or 'fcc') with ``n`` spheres, at LOAD updated by ``step``."""
    load = dict(LOAD, **(step or {}))
    if kind == "random":
        from thermoopt.packing.scene import PackingScene

        from .packings import random_packing_cached

        p, _ = random_packing_cached(n, log=lambda *_: None)
        return PackingScene.from_packing(p, load)
    if kind == "fcc":
        from .bench_packing import packing_scene

        if n not in FCC_CELLS:
            raise ValueError(f"fcc: n must be one of {sorted(FCC_CELLS)}, got {n}")
        return packing_scene(FCC_CELLS[n], FCC_SPREAD, step)
    raise ValueError(f"kind must be 'random' or 'fcc', got {kind!r}")


def measure(kind: str, n: int, repeat: int) -> dict:
    """Solve one size in this process: cold ``repeat`` times, then warm at WARM_STEPS[0]; a row of FIELDS."""
    import thermoopt

    runs = 1 if n >= ONCE else repeat
    cold, r = [], None
    for _ in range(runs):
        s = scene(kind, n)  # a fresh scene each run: nothing memoised on the model is reused
        t = time.perf_counter()
        r = thermoopt.solve(s)
        cold.append(time.perf_counter() - t)
    warm, w = [], None
    for _ in range(runs):
        s = scene(kind, n, WARM_STEPS[0])
        t = time.perf_counter()
        w = thermoopt.solve(s, guess=r)
        warm.append(time.perf_counter() - t)
    return {"kind": kind, "n": s.n, "status": "ok", "cold_s": statistics.median(cold), "cold_runs": runs,
            "iterations": r.iterations, "warm_s": statistics.median(warm), "warm_iterations": w.iterations,
            "residual": r.residual, "rattlers": len(r.rattlers), "F_hot": float(r.quantities["force"]),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "load": round(os.getloadavg()[0], 2), "measured": _now()}


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="minutes")


def _rss_gb(pid: int) -> float:
    """Resident memory (GB) of process ``pid`` now (0 once it has gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 2 ** 20
    except OSError:
        pass
    return 0.0


def run_size(kind: str, n: int, repeat: int, timeout: float, memory_gb: float) -> dict:
    """``measure`` in a fresh process; a failed row (time, memory, error) carries the reason as status.

    The memory bound is on the resident set, polled: an address-space limit
    would refuse scipy's trust-region subproblem, which reserves (and leaves
    untouched) 1e9 doubles of Lanczos basis at every size above 22,000
    coordinates.
    """
    cmd = [sys.executable, "-m", "benchmarks.packing_scaling", "--worker", kind, str(n), "--repeat", str(repeat)]
    base = {"kind": kind, "n": n, "load": round(os.getloadavg()[0], 2), "measured": _now()}
    t = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, cwd=ROOT)
        status = None
        while proc.poll() is None:
            if time.perf_counter() - t > timeout:
                status = f"not solved in {timeout:g} s"
            elif memory_gb > 0 and _rss_gb(proc.pid) > memory_gb:
                status = f"over {memory_gb:g} GB resident after {time.perf_counter() - t:.0f} s"
            if status:
                proc.kill()
                proc.wait()
                return {**base, "status": status}
            time.sleep(0.05)
        out.seek(0)
        err.seek(0)
        lines = [ln for ln in out.read().splitlines() if ln.startswith("{")]
        stderr = err.read()
    if proc.returncode == 0 and lines:
        return json.loads(lines[-1])
    tail = (stderr.strip().splitlines() or ["no output"])[-1]
    return {**base, "status": f"failed after {time.perf_counter() - t:.0f} s: {tail[:120]}"}


def _num(row: dict, key: str) -> float:
    v = row.get(key, "")
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def slopes(rows: list[dict], kind: str, key: str, n_min: int = 500) -> float:
    """Least-squares exponent b of ``key`` ~ N^b over the solved rows of ``kind`` with N >= n_min."""
    got = [(r["n"], _num(r, key)) for r in rows if r["kind"] == kind and r["status"] == "ok" and r["n"] >= n_min]
    got = [(n, v) for n, v in got if v > 0]
    return _slope([n for n, _ in got], [v for _, v in got])


def table(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    head = ["packing", "N", "cold s (runs)", "iterations", "warm t_hot+10 K s (its)", "residual", "rattlers",
            "hot-wall F (N)", "peak MB", "target s", "load"]
    out = []
    for r in sorted(rows, key=lambda r: (r["kind"], int(r["n"]))):
        goal = min((g for m, g in TARGETS.items() if abs(int(r["n"]) - m) <= 0.05 * m), default=None)
        label = "random (LS)" if r["kind"] == "random" else "fcc, radii -0..0.2 %"
        if r["status"] != "ok":
            out.append([label, f"{int(r['n']):,}", r["status"], "", "", "", "", "", "", f"{goal:g}" if goal else "",
                        str(r.get("load", ""))])
            continue
        met = "" if goal is None else (" (met)" if _num(r, "cold_s") <= goal else " (not met)")
        out.append([label, f"{int(r['n']):,}", f"{_num(r, 'cold_s'):.3g} ({int(_num(r, 'cold_runs'))})",
                    str(int(_num(r, "iterations"))), f"{_num(r, 'warm_s'):.3g} ({int(_num(r, 'warm_iterations'))})",
                    f"{_num(r, 'residual'):.1e}", str(int(_num(r, "rattlers"))), f"{_num(r, 'F_hot'):.6g}",
                    f"{_num(r, 'peak_mb'):.0f}", (f"{goal:g}" + met) if goal else "", str(r.get("load", ""))])
    return head, out


def chart(rows: list[dict], path) -> None:
    """Time (cold, warm) and peak memory against N, log-log, with the targets and the 8 GB bound."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, am) = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"random": ("C0", "random LS packing"), "fcc": ("C2", "fcc, radii -0..0.2 %")}
    for kind, (colour, label) in styles.items():
        ok = sorted((r for r in rows if r["kind"] == kind and r["status"] == "ok"), key=lambda r: int(r["n"]))
        if not ok:
            continue
        n = [int(r["n"]) for r in ok]
        for key, ls, what in (("cold_s", "-o", "cold"), ("warm_s", "--s", "warm, t_hot + 10 K")):
            b = slopes(rows, kind, key)
            tag = f" (~N^{b:.2f})" if math.isfinite(b) else ""
            ax.loglog(n, [_num(r, key) for r in ok], ls, color=colour, label=f"{label}, {what}{tag}")
        am.loglog(n, [_num(r, "peak_mb") / 1024 for r in ok], "-o", color=colour, label=label)
        for r in rows:
            if r["kind"] == kind and r["status"] != "ok":
                ax.annotate("not solved", (int(r["n"]), ax.get_ylim()[1]), color=colour, fontsize=8,
                            ha="center", va="top")
    ax.plot(list(TARGETS), list(TARGETS.values()), "r*", ms=12, label="issue's target (random)")
    ax.set_xlabel("spheres N")
    ax.set_ylabel("wall time of thermoopt.solve (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    am.axhline(8.0, color="r", ls=":", label="issue's bound, 8 GB")
    am.set_xlabel("spheres N")
    am.set_ylabel("peak resident memory of the process (GB)")
    am.grid(True, which="both", alpha=0.3)
    am.legend(fontsize=7, loc="upper left")
    fig.suptitle("Packing solver: cost against N (SS304, eps 0.005, dT 200 K; one process per size)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_csv(rows: list[dict], path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})


def read_csv(path) -> list[dict]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["n"] = int(r["n"])
    return rows


def markdown(rows: list[dict], machine: dict, command: str, redrawn: bool = False) -> str:
    """The section SECTION; ``command`` measured the rows, ``redrawn``: this page is drawn from the CSV."""
    head, body = table(rows)
    fits = []
    for kind in ("random", "fcc"):
        for key, what in (("cold_s", "cold"), ("warm_s", "warm"), ("peak_mb", "peak memory")):
            b = slopes(rows, kind, key)
            if math.isfinite(b):
                fits.append(f"{kind} {what} ~ N^{b:.2f}")
    out = [SECTION, "",
           f"Generated by `{command}`{' (this page redrawn from the CSV)' if redrawn else ''} on {machine['cpu']} "
           f"({machine['cores_usable']} usable cores, "
           f"{machine['memory_gb']:.1f} GB), commit {machine['commit']}, {machine['date']}. "
           "The issue's scene (SS304, R = 1 mm, eps = 0.005, 300 K / 500 K, h = 1e6 W/m^2K, periodic sides) "
           "on the cached spheropack LS packings (radii +-10 %, seed 1) and on the perturbed FCC lattice of "
           "`bench_packing`. One process per size (its peak resident memory is its own); cold: the median of "
           f"the runs in brackets (one at N >= {ONCE:,}); warm: the solve at t_hot + 10 K warm-started from the "
           "cold answer, as a sweep's next point. The load column is the 1-minute load average when the size ran: "
           "the machine is shared, so read the exponents and ratios, not the digits. Each row's time of measurement is "
           "in docs/img/packing_scaling.csv (`--merge` re-measures some sizes and keeps the others).", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(row) + " |" for row in body]
    out += ["", "Fitted exponents (least squares over N >= 500): " + (", ".join(fits) if fits else "none") + ".",
            "", "![packing solver cost against N](img/packing_scaling.png)", "",
            "The random packing's cold cost grows faster than N because its first energy minimisation needs a "
            "number of trust-region iterations that grows about as N (docs/packings.md, \"Solving a random "
            "packing\"); the lattice's does not relax and its cost is that of its Newton steps' linear solves. "
            "A warm start skips the relaxation. The issue's targets are the red stars; the 100,000-sphere random "
            "packing is not in the table because its first minimisation alone would take some 10 hours at the "
            "measured growth (docs/packings.md).", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, nargs="*", default=list(RANDOM_SIZES), help="random packing sizes")
    ap.add_argument("--fcc", type=int, nargs="*", default=list(FCC_CELLS),
                    help=f"perturbed fcc sizes, of {sorted(FCC_CELLS)}")
    ap.add_argument("--repeat", type=int, default=3, help=f"cold and warm solves per size below {ONCE:,}")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per size")
    ap.add_argument("--memory", type=float, default=12.0, help="resident-memory limit per size (GB; 0: none)")
    ap.add_argument("--no-docs", action="store_true", help="print only; leave docs/ alone")
    ap.add_argument("--from-csv", action="store_true", help="redraw the chart and section from the CSV")
    ap.add_argument("--merge", action="store_true",
                    help="keep the CSV's rows of the sizes this run does not measure")
    ap.add_argument("--worker", nargs=2, metavar=("KIND", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(args.worker[0], int(args.worker[1]), args.repeat)), flush=True)
        return 0
    if args.from_csv:
        rows = read_csv(CSV)
    else:
        rows = []
        for kind, sizes in (("fcc", args.fcc), ("random", args.random)):
            for n in sizes:
                row = run_size(kind, n, args.repeat, args.timeout, args.memory)
                rows.append(row)
                print(json.dumps(row), flush=True)
        if args.merge and CSV.exists():
            done = {(r["kind"], r["n"]) for r in rows}
            rows = [r for r in read_csv(CSV) if (r["kind"], r["n"]) not in done] + rows
    head, body = table(rows)
    print("| " + " | ".join(head) + " |")
    for row in body:
        print("| " + " | ".join(row) + " |")
    if not args.no_docs:
        command = "python -m benchmarks.packing_scaling " + " ".join(argv if argv is not None else sys.argv[1:])
        if args.from_csv:  # the rows were measured by the default command, some sizes perhaps merged in later
            command = "python -m benchmarks.packing_scaling"
        if not args.from_csv:
            write_csv(rows, CSV)
        chart(rows, PNG)
        write_section(markdown(rows, info(), command.strip(), args.from_csv), ROOT / "docs" / "benchmarks.md", SECTION)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
