"""``python -m benchmarks.packings [--sizes 1000 10000 100000] [--no-docs]``: random packings for benchmarks.

The issue's benchmark scene is a 3-D random packing of SS304 spheres (R = 1 mm,
radii +-10 %, periodic sides) at N = 1e3, 1e4, 1e5. Generating one is the slow
part of a benchmark run (spheropack's Lubachevsky-Stillinger
takes 14 s at 1e3 and grows faster than N), so ``random_packing_cached``
generates each packing once and keeps it as a CSV under a cache
folder (``THERMOOPT_BENCH_CACHE``, default ``benchmarks/.cache``), with a JSON
sidecar that records how long the generation took and the machine load. The
key holds every parameter and spheropack's version, so a changed library
makes a new file rather than reusing a stale one. Faster spheropack settings
were tried and rejected: jamming at a reduced pressure of 1e7 with one
relaxation window per step is 3 times cheaper at 1e3 spheres but leaves the
contact network far from rigid (every sphere a rattler at a gap tolerance of
1e-6 R), and faster growth at 1e9 saves nothing (16 s against 14 s).

``jamming`` checks that a packing is jammed-like, so that a solve on it means
something: contacts (gaps below ``GAP_TOL`` times the mean radius), spheres on
each wall, rattlers (fewer than dim + 1 contacts, removed iteratively as a
frictionless sphere needs dim + 1 to be held), the non-rattlers' mean
coordination (isostatic: 2 dim) and the radii's spread.

The command line times the generators (LS and the soft-sphere relaxation at
the smallest size; the cached LS packing at every size) and writes the section
``SECTION`` of docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from thermoopt.packing.files import read
from thermoopt.packing.geometry import Packing
from thermoopt.packing.pairs import near_pairs, separations
from thermoopt.packing.random import packing_fraction, random_packing, write_csv

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Random packings for the benchmarks"
#: The issue's packing: mean radius (m), radii spread, seed, sides, H0 / Lx.
RADIUS, SPREAD, SEED, SIDES, ASPECT = 1e-3, 0.1, 1, "periodic", 1.0
#: A gap below GAP_TOL * mean radius is a contact (LS jams with gaps of 1e-11 to 1e-8 R).
GAP_TOL = 1e-6
SIZES = (1_000, 10_000, 100_000)


def cache_dir() -> Path:
    """The folder for generated packings: ``$THERMOOPT_BENCH_CACHE`` or ``benchmarks/.cache``."""
    return Path(os.environ.get("THERMOOPT_BENCH_CACHE") or ROOT / "benchmarks" / ".cache")


def _key(n: int, spread: float, seed: int, sides: str, aspect: float, method: str) -> str:
    """A file stem naming every input of the generation and spheropack's version."""
    try:
        import spheropack
        version = spheropack.__version__
    except ImportError:
        version = "none"
    return f"random-n{n}-s{spread:g}-seed{seed}-{sides}-a{aspect:g}-{method}-spheropack{version}"


def cached_file(n: int, *, spread: float = SPREAD, seed: int = SEED, sides: str = SIDES, aspect: float = ASPECT,
                method: str = "ls") -> Path | None:
    """The cached CSV of that packing, or None when it has not been generated."""
    csv = cache_dir() / f"{_key(n, spread, seed, sides, aspect, method)}.csv"
    return csv if csv.exists() and csv.with_suffix(".json").exists() else None


def random_packing_cached(n: int, *, spread: float = SPREAD, seed: int = SEED, sides: str = SIDES,
                          aspect: float = ASPECT, method: str = "ls", refresh: bool = False,
                          log=print) -> tuple[Packing, dict]:
    """A random packing (mean radius ``RADIUS`` m, SS304) read from the cache, generated there first if absent.

    Returns the packing and its record: ``seconds`` (generation wall time, s, measured when it
    was made), ``load`` (1, 5, 15 min load average then), ``cached`` (True when read back),
    ``file``. ``refresh`` regenerates.
    """
    folder = cache_dir()
    stem = _key(n, spread, seed, sides, aspect, method)
    csv, meta = folder / f"{stem}.csv", folder / f"{stem}.json"
    if cached_file(n, spread=spread, seed=seed, sides=sides, aspect=aspect, method=method) and not refresh:
        record = json.loads(meta.read_text())
        return read(csv), {**record, "cached": True, "file": str(csv)}
    folder.mkdir(parents=True, exist_ok=True)
    log(f"generating {n} spheres ({method}) into {csv}")
    t0 = time.perf_counter()
    p = random_packing(n, RADIUS, spread, aspect=aspect, sides=sides, seed=seed, method=method)
    seconds = time.perf_counter() - t0
    write_csv(p, csv)
    record = {"n": n, "spread": spread, "seed": seed, "sides": sides, "aspect": aspect, "method": method,
              "seconds": seconds, "load": list(os.getloadavg()), "source": p.source}
    meta.write_text(json.dumps(record, indent=1) + "\n")
    # the packing read back from the file, so that a fresh and a cached run solve the same numbers
    return read(csv), {**record, "cached": False, "file": str(csv)}


def jamming(p: Packing, gap_tol: float = GAP_TOL) -> dict:
    """Is ``p`` jammed-like? Contacts are pairs and wall contacts with gap < ``gap_tol`` * mean radius.

    Returns ``phi`` (packing fraction), ``cold``/``hot`` (spheres touching each wall), ``rattlers``
    (count, iteratively: fewer than dim + 1 contacts with non-rattlers or walls), ``z`` (mean contacts
    per non-rattler, walls included), ``isostatic`` (2 dim), ``max_overlap`` (largest pair or wall
    overlap / mean radius) and ``radius_range`` (min, max radius / mean).
    """
    r = p.radii
    tol = gap_tol * float(r.mean())
    lengths = (p.Lx, p.Ly) if p.sides == "periodic" else None
    pairs = near_pairs(p.centres, 2.0 * float(r.max()) + tol, lengths, p.dim)
    gap = np.linalg.norm(separations(p.centres, pairs, lengths, p.dim), axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    pairs, gap = pairs[gap < tol], gap[gap < tol]
    cold_gap, hot_gap = p.centres[:, 2] - r, p.H0 - p.centres[:, 2] - r
    cold, hot = cold_gap < tol, hot_gap < tol
    live = np.ones(p.n, dtype=bool)
    need = p.dim + 1
    while True:  # a sphere held by fewer than dim + 1 contacts is a rattler; its contacts then hold nothing
        on = live[pairs[:, 0]] & live[pairs[:, 1]]
        z = np.bincount(pairs[on].ravel(), minlength=p.n) + cold + hot
        drop = live & (z < need)
        if not drop.any():
            break
        live &= ~drop
    overlap = max(float(-gap.min()) if len(gap) else 0.0, float(-cold_gap.min()), float(-hot_gap.min()), 0.0)
    return {"n": p.n, "phi": packing_fraction(p), "cold": int(cold.sum()), "hot": int(hot.sum()),
            "rattlers": int((~live).sum()), "z": float(z[live].mean()) if live.any() else 0.0,
            "isostatic": 2 * p.dim, "max_overlap": overlap / float(r.mean()),
            "radius_range": (float(r.min() / r.mean()), float(r.max() / r.mean()))}


# ------------------------------------------------------------------ the generation benchmark
def measure(sizes=SIZES, repeat: int = 3, refresh: bool = False, generate: bool = False, log=print) -> list[dict]:
    """Generation timings: at the smallest size both generators (median of ``repeat`` fresh runs, not
    cached), then the cached LS packing at every size (the time its one generation took). A size not
    in the cache is generated only with ``generate`` (at 1e5 that takes hours); else its row says so."""
    rows = []
    small = min(sizes)
    for method in ("ls", "relax"):
        times, p = [], None
        for _ in range(repeat):
            t0 = time.perf_counter()
            p = random_packing(small, RADIUS, SPREAD, aspect=ASPECT, sides=SIDES, seed=SEED, method=method)
            times.append(time.perf_counter() - t0)
        log(f"{small} spheres, {method}: {statistics.median(times):.1f} s")
        rows.append({"method": method, "seconds": statistics.median(times), "runs": repeat,
                     "load": list(os.getloadavg()), **jamming(p)})
    for n in sizes:
        if not (generate or refresh) and cached_file(n) is None:
            rows.append({"method": "ls", "n": n, "missing": True})
            continue
        t0 = time.perf_counter()
        p, rec = random_packing_cached(n, refresh=refresh, log=log)
        rows.append({"method": "ls", "seconds": rec["seconds"], "runs": 1, "load": rec["load"],
                     "file": rec["file"], "read": time.perf_counter() - t0 if rec["cached"] else None,
                     **jamming(p)})
    return rows


def markdown(rows: list[dict]) -> str:
    head = ["N", "generator", "wall time (s)", "runs", "load (1 min)", "packing fraction", "on cold / hot wall",
            "rattlers", "Z of the rest (isostatic 6)", "max overlap / R", "radii / mean"]
    out = [SECTION, "",
           "Generated by `python -m benchmarks.packings`: the packings the random-packing benchmarks solve "
           "(3-D, SS304, R = 1 mm, radii +-10 % uniform, periodic sides, H0 = Lx, seed 1). "
           "`benchmarks.packings.random_packing_cached` makes each one once with spheropack's "
           "Lubachevsky-Stillinger (`thermoopt pack --method ls`) and keeps it as CSV under "
           "`benchmarks/.cache` (or `$THERMOOPT_BENCH_CACHE`), with its generation time; later runs read "
           "the file back. The first rows compare the two generators at the smallest size (median of fresh "
           "runs); the others are the cached packings, with the time their one generation took and the "
           f"machine's load then. A contact is a gap below {GAP_TOL:g} R; a rattler has fewer than 4 "
           "contacts once the other rattlers are taken out (a frictionless sphere needs 4). "
           "`python -m benchmarks` does not rewrite this section.", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    done = [r for r in rows if r.get("file")]
    for r in rows:
        if r.get("missing"):
            guess = ""
            if len(done) >= 2:  # the growth between the two largest generated sizes, carried on
                a, b = sorted(done, key=lambda d: d["n"])[-2:]
                slope = np.log(b["seconds"] / a["seconds"]) / np.log(b["n"] / a["n"])
                guess = (f"; carrying on the growth N^{slope:.2f} from {a['n']:,} to {b['n']:,}: about "
                         f"{b['seconds'] * (r['n'] / b['n']) ** slope / 3600:.1f} h (an estimate, not measured)")
            out.append(f"| {r['n']:,} | LS (spheropack): not generated{guess} |" + " |" * (len(head) - 2))
            continue
        gen = "LS (spheropack)" if r["method"] == "ls" else "soft-sphere relaxation"
        if r.get("file"):
            gen += f", cached (read back in {r['read']:.1f} s)" if r.get("read") is not None else ", cached"
        out.append("| " + " | ".join([
            f"{r['n']:,}", gen, f"{r['seconds']:.1f}", str(r["runs"]), f"{r['load'][0]:.1f}", f"{r['phi']:.4f}",
            f"{r['cold']} / {r['hot']}", f"{r['rattlers']} ({r['rattlers'] / r['n']:.1%})", f"{r['z']:.2f}",
            f"{r['max_overlap']:.1e}", f"{r['radius_range'][0]:.3f}..{r['radius_range'][1]:.3f}"]) + " |")
    out += ["", "Jammed-like means here: spheres on both walls, a few percent rattlers, and the rest held by "
            "close to the isostatic 6 contacts (LS stops a little short of it, at 94 to 97 %, as "
            "spheropack's documentation says of its jamming protocol). The soft-sphere relaxation's "
            "contacts are overlaps of about 1e-4 R, which the gap tolerance also counts. Faster spheropack "
            "settings were tried once (1e3 spheres, this machine) and rejected: jamming at a reduced pressure "
            "of 1e7 with one relaxation window per step (growth rate 0.1) is 3 times cheaper, but then every "
            "sphere is a rattler at this tolerance and 20 % still are at 1e-3 R; faster growth at the "
            "standard pressure of 1e9 saves nothing (16 s against 14 s), and growth 0.1 with two windows "
            "stalled for 480 s.", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    from .dem import write_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--repeat", type=int, default=3, help="fresh runs per generator at the smallest size")
    ap.add_argument("--refresh", action="store_true", help="regenerate the cached packings")
    ap.add_argument("--generate", action="store_true", help="generate the sizes not yet cached (1e5: hours)")
    ap.add_argument("--no-docs", action="store_true", help="print only; do not write docs/")
    args = ap.parse_args(argv)
    md = markdown(measure(args.sizes, args.repeat, args.refresh, args.generate))
    print(md)
    if not args.no_docs:
        write_section(md, ROOT / "docs" / "benchmarks.md", SECTION)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
