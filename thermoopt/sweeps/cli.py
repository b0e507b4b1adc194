"""The command line: ``thermoopt sweep SCENE.toml --out results.csv [...]`` (``add_cli`` and its handler)."""
from __future__ import annotations

import argparse
import sys

from ..errors import InvalidScene
from ..overrides import load_scene
from .distributed import require_dask
from .formats import FORMATS
from .grid import MAX_POINTS
from .plan import CHUNK
from .runner import SweepInterrupted, sweep


def add_cli(subparsers) -> argparse.ArgumentParser:
    """Add ``thermoopt sweep SCENE.toml --out results.csv [...]`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "sweep", help="solve a scene over the grid of its [sweep] table",
        description="Solve SCENE.toml at every point of its [sweep] grid, in batches, streaming one CSV row per "
                    "point (the swept keys, converged, force, heat, stress, k_eff, iterations, residual, message).")
    p.add_argument("scene", metavar="SCENE.toml", help="scene file with a [sweep] table")
    p.add_argument("--out", metavar="FILE", help="output file (default: CSV on stdout); rows stream to FILE.partial "
                                                 "until the sweep is complete")
    p.add_argument("--format", choices=FORMATS, help="csv (default), parquet (needs pyarrow) or netcdf (needs "
                                                     "netCDF4); default from the extension of --out")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep from FILE.partial")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=int, metavar="N", help="start a local Dask cluster of N worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster (tcp://host:port)")
    p.add_argument("--threads", type=int, metavar="N", help="threads on this machine (default: its cores)")
    p.add_argument("--chunk", type=int, metavar="N", default=CHUNK,
                   help=f"grid points per chunk, written and fsynced together (default {CHUNK})")
    p.add_argument("--max-points", type=int, metavar="N", default=MAX_POINTS,
                   help=f"largest grid accepted (default {MAX_POINTS:,}); a bigger [sweep] is refused before it is built")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="change a scene key, e.g. --set load.h_wall=1e5 (repeatable)")
    p.set_defaults(func=_handler)
    return p


def _handler(args) -> int:

    scene = load_scene(args.scene, getattr(args, "sets", []))
    client = None
    if args.scheduler and args.workers:
        raise InvalidScene("give --scheduler or --workers, not both", key="--workers")
    if args.scheduler:
        distributed = require_dask("--scheduler")
        try:
            client = distributed.Client(args.scheduler, timeout=30)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:  # ValueError: a malformed address
            raise InvalidScene(f"--scheduler {args.scheduler}: cannot connect ({exc})", key="--scheduler") from None
    try:
        summary = sweep(scene, out=args.out, resume=args.resume, format=args.format, quiet=args.quiet,
                        threads=args.threads, client=client, workers=args.workers, table=False, chunk=args.chunk,
                        max_points=args.max_points,
                        stream=None if args.out else sys.stdout)
    except SweepInterrupted as exc:
        print(str(exc), file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
    report = sys.stdout if args.out else sys.stderr
    if summary.written == 0 and summary.resumed_from == summary.points:
        print(f"{args.out}: the sweep is already complete ({summary.points} points)", file=report)
        return 0
    resumed = f", resumed after {summary.resumed_from}" if summary.resumed_from else ""
    print(f"{summary.points} points{resumed}: {summary.converged} converged, {summary.failed} failed; "
          f"{summary.written} rows in {summary.seconds:.2f} s ({summary.rate:,.0f} points/s)"
          + (f" -> {args.out}" if args.out else ""), file=report)
    return 0
