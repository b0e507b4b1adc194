"""``thermoopt pack``: write a random packing to a CSV file that a ``[packing]`` scene reads."""
from __future__ import annotations

import argparse
import os

EPILOG = """\
examples:
  thermoopt pack --n 500 --radius 1e-3 --spread 0.2 --out bed.csv
  thermoopt pack --n 200 --radius 1e-3 --dim 2 --sides walls --seed 7 --out layer.csv

prints the [packing] lines a scene needs (file, box, sides). exit status: 0
written; 2 invalid arguments (one line).
"""


def add_cli(subparsers) -> argparse.ArgumentParser:
    """Add ``thermoopt pack --n N --radius R [...] --out FILE.csv`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "pack", help="write a random jammed packing to a CSV file",
        description="Generate a jammed random packing of polydisperse spheres between the two walls "
                    "(spheropack's Lubachevsky-Stillinger when installed, else soft-sphere compression) "
                    "and write it as CSV (x, y, z, radius, material; m at t_ref).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    # values are checked by the handler, so that every bad one gives the same one-line error
    p.add_argument("--n", metavar="N", help="number of spheres (required)")
    p.add_argument("--radius", metavar="R", help="mean radius at t_ref, m (required)")
    p.add_argument("--spread", metavar="S", default="0", help="radii uniform in R (1 +- S), 0 <= S < 1 (default 0)")
    p.add_argument("--aspect", metavar="A", default="1", help="box height over width H0 / Lx (default 1)")
    p.add_argument("--sides", metavar="SIDES", default="periodic", help="periodic (default) or walls")
    p.add_argument("--dim", metavar="D", default="3", help="3 (default), or 2 for a monolayer in x-z")
    p.add_argument("--seed", metavar="K", default="0", help="random seed, an integer >= 0 (default 0)")
    p.add_argument("--material", metavar="NAME", default="SS304", help="library material (default SS304)")
    p.add_argument("--method", metavar="M", default="auto", help="auto (default), ls (spheropack) or relax")
    p.add_argument("--out", metavar="FILE.csv", help="output file, written atomically (required)")
    p.set_defaults(func=run_pack)
    return p


def run_pack(args) -> int:
    """Handler of ``thermoopt pack``; raises UsageError / InvalidScene for the command line to report."""
    from ..cli import UsageError, _check_writable
    from ..errors import InvalidScene
    from .random import csv_box, packing_fraction, random_packing, write_csv

    def number(flag, text, kind):
        if text is None:
            raise UsageError(f"{flag} is required (thermoopt pack --n N --radius R --out FILE.csv)")
        try:
            return kind(text)
        except ValueError:
            raise UsageError(f"{flag} {text!r} is not {'an integer' if kind is int else 'a number'}") from None

    n = number("--n", args.n, int)
    radius = number("--radius", args.radius, float)
    spread = number("--spread", args.spread, float)
    aspect = number("--aspect", args.aspect, float)
    seed = number("--seed", args.seed, int)
    dim = number("--dim", args.dim, int)
    if not args.out:
        raise UsageError("--out FILE.csv is required")
    _check_writable(args.out)
    if n > 100_000:
        raise UsageError(f"--n {n}: at most 100000 spheres (a larger packing takes long; use a DEM code's dump)")
    try:
        packing = random_packing(n, radius, spread, aspect=aspect, sides=args.sides, seed=seed, dim=dim,
                                 material=args.material, method=args.method)
    except InvalidScene as exc:  # name the flag the user typed, not the Python argument
        key = exc.key or ""
        detail = exc.detail
        if key and detail.startswith(f"{key} = "):
            detail = f"--{key} {detail[len(key) + 3:]}"
        raise UsageError(detail) from None
    try:
        write_csv(packing, args.out)
    except OSError as exc:
        raise UsageError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    Lx, Ly, H0 = csv_box(packing)
    print(f"wrote {args.out}: {packing.n} spheres, packing fraction {packing_fraction(packing):.4f}")
    print(f"# {packing.source}")
    print("[packing]")
    print(f'file = "{os.path.basename(args.out)}"')
    print(f"box = [{Lx!r}, {Ly!r}, {H0!r}]")
    print(f'sides = "{packing.sides}"')
    return 0
