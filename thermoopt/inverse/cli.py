"""``thermoopt fit SCENE.toml --data measured.csv --free NAME ...``: the subcommand and its handler."""
from __future__ import annotations

import os

import numpy as np

from ..errors import InvalidData, InvalidScene, ThermooptError
from ..io import require_writable
from ..overrides import load_scene
from .fitting import fit
from .parameters import FREE_NAMES

FIT_EPILOG = """\
examples:
  thermoopt fit problems/quickstart.toml --data measured.csv --free h_wall --json
  thermoopt fit scene.toml --data measured.csv --free h_wall --free alpha
  thermoopt fit mixed.toml --data m.csv --free alpha:SS304 --free alpha:Al --bounds alpha:Al=0,1e-4

measured.csv: a header and one row per measured particle: particle (1-based),
u (m) and/or T (K), optionally sigma_u / sigma_T; an empty cell is 'not measured'.
Free parameters: h_wall, h_cold, h_hot, alpha, E, k, nu, t_ref, strain; per
material alpha:NAME (also E, k, nu), per particle alpha[m] (chains only).
A [packing] scene: u is each sphere's z displacement (m); rows with
particle = wall give the hot wall's u (strain H0), force (N) and heat (W),
with optional sigma_force, sigma_heat (docs/fitting.md, "Packing scenes").

exit status: 0 converged; 2 invalid scene, data or arguments; 3 no equilibrium
at any start, or the fit did not converge (the JSON is still printed).
"""


def add_cli(subparsers) -> None:
    """Add ``thermoopt fit SCENE.toml --data measured.csv --free NAME ...``."""
    import argparse

    p = subparsers.add_parser("fit", help="fit scene constants (h_wall, alpha, ...) to measured u and T",
                              description="Fit the free parameters of SCENE.toml so that its equilibrium "
                                          "matches measured displacements and temperatures; print the fitted "
                                          "values with standard errors (null where the data cannot identify one).",
                              epilog=FIT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", metavar="SCENE.toml", help="the scene file; its values are the first start")
    p.add_argument("--data", required=True, metavar="measured.csv", help="measured data (CSV with a header)")
    p.add_argument("--free", action="append", required=True, metavar="NAME",
                   help="a parameter to fit (repeatable): " + ", ".join(FREE_NAMES))
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO,HI",
                   help="search bounds of a free parameter in natural units (repeatable)")
    p.add_argument("--starts", type=int, default=3, metavar="N", help="number of starts (default 3)")
    p.add_argument("--formulation", choices=("reduced", "full"), default="reduced",
                   help="reduced: Levenberg-Marquardt over the parameters (default); full: Ipopt over state "
                        "and parameters")
    p.add_argument("--max-rel-stderr", type=float, default=1.0, metavar="X",
                   help="relative 1-sigma error above which a parameter is reported unidentified (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key before fitting, e.g. load.t_hot=900 (repeatable)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON to FILE.json (atomically)")
    p.set_defaults(func=run_fit)


def run_fit(args) -> int:
    """Handler of ``thermoopt fit``: 0 converged, 3 not converged; raises InvalidScene/InvalidData/NoEquilibrium."""

    require_writable(args.out, (".json", ""))  # fail before fitting, not after
    scene = load_scene(args.scene, args.set)
    bounds = {}
    for item in args.bounds:
        name, sep, rng = item.partition("=")
        parts = rng.replace(":", ",").split(",")
        if not sep or len(parts) != 2:
            raise InvalidScene(f"--bounds {item!r}: expected NAME=LO,HI, e.g. --bounds h_wall=1e3,1e8", key="bounds")
        try:
            bounds[name.strip()] = (float(parts[0]), float(parts[1]))
        except ValueError:
            raise InvalidScene(f"--bounds {item!r}: LO and HI must be numbers", key="bounds") from None
    try:
        with np.errstate(all="ignore"):
            res = fit(scene, args.data, args.free, bounds=bounds, starts=args.starts, formulation=args.formulation,
                      max_rel_stderr=args.max_rel_stderr)
        text = res.to_json()
    except (ArithmeticError, ValueError) as exc:
        if isinstance(exc, ThermooptError):  # InvalidScene / InvalidData are ValueErrors too, and say why
            raise
        raise InvalidData(f"{args.data}: the fit overflowed double precision ({exc}); measured values and "
                          "standard deviations of physical size are needed") from None
    if args.out:
        res.to_json(args.out)
    print(text if args.json else res.summary())
    return 0 if res.converged else 3
