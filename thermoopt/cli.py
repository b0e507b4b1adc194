"""The ``thermoopt`` command line: ``thermoopt solve SCENE.toml`` and the feature subcommands.

Exit status (INTERFACE.md): 0 solved; 2 the scene or the arguments are
invalid (one line on stderr naming the file, the key and the allowed range);
3 no equilibrium found (one line saying why). Errors thermoopt raises on
purpose never print a traceback. Other subcommands (``sweep``, ``fit``,
``study``) come from their modules' ``add_cli(subparsers)``; a module that
does not exist yet is skipped.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import sys
import warnings

from . import __version__
from .errors import InvalidData, InvalidScene, NoEquilibrium, UsageError
from .io import require_writable
from .overrides import load_scene
from .scene import CONTINUATION, METHODS, Scene

#: Feature modules that add a subcommand each.
PLUGINS = ("thermoopt.sweeps", "thermoopt.inverse", "thermoopt.studies", "thermoopt.packing.cli")

#: ``solve`` flags that set a [solve] key: (flag, dest, key, help).
SOLVE_FLAGS = (
    ("--method", "method", "solve.method", "one of " + ", ".join(METHODS) + " (default auto)"),
    ("--tol", "tol", "solve.tol", "tolerance on the scaled per-particle residual (default 1e-10)"),
    ("--max-iter", "max_iter", "solve.max_iter", "iteration limit (default 100)"),
    ("--continuation", "continuation", "solve.continuation", "one of " + ", ".join(CONTINUATION)),
    ("--validity", "validity", "solve.validity", "bound on a/R above which a warning is given (default 0.1)"),
)

SOLVE_EPILOG = """\
examples:
  thermoopt solve problems/quickstart.toml
  thermoopt solve problems/quickstart.toml --json > quickstart.json
  thermoopt solve problems/ss304.toml --set load.t_hot=900 --set load.strain=0.05
  thermoopt solve problems/ptfe.toml --plot ptfe.png --quiet
  thermoopt solve problems/ss304.toml --model cma --json
  thermoopt solve problems/aluminium.toml --method kinsol --tol 1e-12

--set takes any scene key as table.key=value; values are TOML (numbers,
strings, lists, inline tables, inf), e.g. --set load.h_wall=inf,
--set chain.material=PTFE, --set 'chain.material={E=2e11, nu=0.3, k=20, alpha=1e-5}'.

exit status: 0 solved; 2 invalid scene or arguments (one line naming the
file, the key and the allowed range); 3 no equilibrium (the reason).
"""


# ------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    """The ``thermoopt`` parser with ``solve`` and every available feature subcommand."""
    parser = argparse.ArgumentParser(
        prog="thermoopt",
        description="Steady thermo-mechanical equilibrium of a confined chain of Hertzian spheres "
                    "between a cold and a hot wall (particle model PMA and continuum model CMA).",
        epilog="Run 'thermoopt COMMAND --help' for a command's options and examples.")
    parser.add_argument("--version", action="version", version=f"thermoopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_solve(sub)
    for name in PLUGINS:
        module = _plugin(name)
        if module is not None:
            module.add_cli(sub)
    return parser


def _plugin(name: str):
    """The feature module ``name``, or None while it does not exist (or has no ``add_cli`` yet)."""
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return None
        raise
    return module if hasattr(module, "add_cli") else None


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve one scene and print its equilibrium",
                       description="Solve the scene in SCENE.toml: print a short summary (or the JSON of "
                                   "INTERFACE.md with --json) and optionally draw it.",
                       epilog=SOLVE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", metavar="SCENE.toml", help="the scene file (TOML; see problems/)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON to FILE.json (atomically)")
    p.add_argument("--plot", metavar="FILE.png", help="draw the chain and its T, u_nd profiles to FILE "
                                                      "(png, pdf or svg; written atomically)")
    p.add_argument("--vtk", metavar="FILE.vtu", help="packings: write the solved packing for ParaView "
                                                     "(spheres and contact lines; written atomically)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. load.t_hot=900 (repeatable)")
    p.add_argument("--model", choices=("pma", "cma"), default="pma",
                   help="pma: the particle chain (default); cma: the continuum closed form")
    for flag, dest, key, text in SOLVE_FLAGS:
        p.add_argument(flag, dest=dest, metavar="VALUE", help=f"{text} (same as --set {key}=VALUE)")
    p.add_argument("--quiet", action="store_true",
                   help="print no summary (warnings still go to stderr; --json still prints)")
    p.set_defaults(func=run_solve)


# ------------------------------------------------------------------ solve
def run_solve(args) -> int:
    """Handler of ``thermoopt solve``; raises InvalidScene / NoEquilibrium for main() to report."""
    scene = load_scene(args.scene, args.set, {key: getattr(args, dest) for _, dest, key, _ in SOLVE_FLAGS})
    require_writable(args.out, (".json", ""))
    require_writable(args.plot)
    require_writable(args.vtk, (".vtu",))
    packing = getattr(scene, "is_packing", False)
    if args.vtk and not packing:
        raise UsageError("--vtk writes packings; this scene is a chain (use --plot or --out)")
    if packing and args.model == "cma":
        raise InvalidScene("--model cma: the continuum model is defined for chains, not packings", key="model",
                           source=args.scene)
    if scene.sweep_table:
        print(f"note: {args.scene} has a [sweep] table; solve ignores it and solves the base scene "
              "(run 'thermoopt sweep' for the grid)", file=sys.stderr)
    try:
        with quiet_numerics():
            result = _solve_model(scene, args.model)
    except InvalidScene as exc:  # e.g. a mixed chain given to the CMA: name the file too
        if exc.source is None:
            raise InvalidScene(exc.detail, key=exc.key, source=args.scene) from None
        raise
    except NoEquilibrium as exc:
        if args.json:
            from .result import Result

            failure = Result.failure(scene, exc, scene.solve_options["method"], 0.0).to_dict()
            print(json.dumps(failure, indent=2, allow_nan=False))
        raise
    _require_finite(_numbers_of(result))
    # the JSON text of a long chain costs far more than its solve: build it only to print or write it
    text = json.dumps(result.to_dict(), indent=2, allow_nan=False) if (args.json or args.out) else None
    if args.out:
        _write(args.out, lambda: _write_text(args.out, text + "\n"))
    if args.plot:
        from .plots import plot_result

        _write(args.plot, lambda: result.plot(args.plot) if packing else plot_result(result, args.plot))
    if args.vtk:
        _write(args.vtk, lambda: result.to_vtu(args.vtk))
    if args.json:
        print(text)
    elif not args.quiet:
        print(result.summary())
    else:
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0


def _numbers_of(result):
    """The reported numbers of a PMA or CMA result, as arrays (cheap to check, unlike its JSON)."""
    import numpy as np

    q = getattr(result, "quantities", None)
    if q is None:  # a CMA result keeps its numbers as attributes
        q = {k: getattr(result, k) for k in ("force", "heat", "stress", "k_eff", "T", "u", "u_nd", "x")}
    packing = getattr(result.scene, "is_packing", False)
    out = []
    for k, v in q.items():
        if isinstance(v, dict) or (k == "T" and packing):
            continue  # network statistics; a packing's rattlers have no T (null), the solved ones are checked
        out.append(np.asarray(v, dtype=float))
    if packing:
        T = np.asarray(q["T"], dtype=float)
        out.append(np.delete(T, np.asarray(q.get("rattlers", []), dtype=int)))
    return out


def _solve_model(scene: Scene, model: str):
    if model == "cma":
        from .cma import solve_cma

        return solve_cma(scene)
    from .solve import solve

    return solve(scene)


def _require_finite(arrays: list) -> None:
    """Refuse to report an answer with a NaN or inf anywhere (it would be an unverified state)."""
    import numpy as np

    if not all(np.isfinite(a).all() for a in arrays):
        from .errors import ConvergenceError

        raise ConvergenceError("the answer contains NaN or inf values; not reported", reason="non-finite")


@contextlib.contextmanager
def quiet_numerics():
    """Silence numpy's floating-point warnings: every answer is verified, so they carry no news."""
    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def _write(path: str, action) -> None:
    try:
        action()
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None
    except ValueError as exc:  # e.g. an image format matplotlib does not know
        raise UsageError(f"cannot write {path}: {str(exc).splitlines()[0]}") from None


def _write_text(path: str, text: str) -> None:
    from .io import atomic_write

    with atomic_write(path) as fh:
        fh.write(text)


# ------------------------------------------------------------------ main
def _one_line(exc: BaseException) -> str:
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip()) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 solved, 2 invalid input, 3 no equilibrium)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors: argparse has printed already
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if getattr(args, "func", None) is None:
        parser.print_usage(sys.stderr)
        print("thermoopt: error: give a command, e.g. thermoopt solve problems/quickstart.toml", file=sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except (InvalidScene, InvalidData, UsageError) as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except NoEquilibrium as exc:
        text = _one_line(exc)
        if text.lower().startswith("no equilibrium:"):  # some messages already say so
            text = text[len("no equilibrium:"):].lstrip()
        print(f"no equilibrium: {text}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted; no output file was left half-written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `thermoopt solve x.toml --json | head`
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
