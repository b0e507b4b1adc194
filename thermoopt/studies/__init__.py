"""The paper's studies (figs. 2-8): PMA against CMA, each a function of the public API.

Each study reads its scene from ``problems/NAME.toml`` (grid in its
``[sweep]`` table), returns a ``Study`` (table + figure), and is run from
the command line by ``thermoopt study NAME --out DIR``, which writes
``DIR/NAME.png`` and ``DIR/NAME.csv``. From Python::

    from thermoopt.studies import fig5, run_study
    study = fig5()                      # or fig5(scene="my_fig5.toml", quick=True)
    study.column("heat_pma")
    run_study("fig5", "out/")           # writes out/fig5.png and out/fig5.csv
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

from ..errors import InvalidScene
from ._base import PROBLEMS, Study, load_scene
from ._cycling import cycling
from ._fig2 import fig2
from ._fig5 import fig5
from ._networks import networks, polydispersity
from ._profiles import fig6, fig7, fig8
from ._ratios import fig3, fig4

#: name -> (function, one-line description)
STUDIES: dict[str, tuple[Callable[..., Study], str]] = {
    "fig2": (fig2, "heat against strain at dT = 600 K: PMA and the CMA's three conductivity fits"),
    "fig3": (fig3, "force ratio F_PMA / F_CMA over strain x dT"),
    "fig4": (fig4, "heat ratio Q_PMA / Q_CMA over strain x dT"),
    "fig5": (fig5, "heat against wall coefficient h_w = 1..1e7 W/m2K at strains 2.5, 5, 10 %"),
    "fig6": (fig6, "non-dimensional displacement per particle for SS304, Al and PTFE"),
    "fig7": (fig7, "non-dimensional displacement against position, strains 1-10 %, h_w = 1 and 1e7"),
    "fig8": (fig8, "largest PMA-CMA difference of displacement profiles over strain x dT"),
    "cycling": (cycling, "force and heat over heat-cool cycles, plastic (Thornton-Ning) against elastic, 3 materials"),
    "networks": (networks, "packings: SC, BCC, FCC and random under one load; k_eff, stress, force/heat spreads, CMA"),
    "polydispersity": (polydispersity, "packings: how a radius spread changes k_eff, stress, Z and the spreads"),
}

__all__ = ["STUDIES", "PROBLEMS", "Study", "run_study", "add_cli",
           "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "cycling",
           "networks", "polydispersity"]


def _check_name(name: str) -> None:
    if name not in STUDIES:
        from ..hints import nearest

        hint = nearest(str(name), STUDIES)
        raise InvalidScene(f"unknown study {name!r}" + (f"; did you mean '{hint}'?" if hint else "")
                           + f" (studies: {', '.join(STUDIES)}; see thermoopt study --list)", key="study")


def _out_dir(out_dir) -> Path:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InvalidScene(f"--out {out} exists and is not a directory", key="out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidScene(f"cannot create the output directory {out}: {exc.strerror}", key="out") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InvalidScene(f"--out {out}: the directory is not writable", key="out")
    return out


def run_study(name: str, out_dir: str | os.PathLike, quick: bool = False, quiet: bool = False,
              scene=None) -> dict:
    """Run study ``name`` and write ``out_dir/NAME.png`` and ``out_dir/NAME.csv`` (atomically).

    ``scene`` replaces problems/NAME.toml (a Scene or a file). Returns
    ``{"name", "png", "csv", "rows", "points", "seconds", "notes"}`` (seconds: wall time of the
    solves, the figure and the files).
    """
    _check_name(name)
    out = _out_dir(out_dir)
    t0 = time.perf_counter()
    study = STUDIES[name][0](scene=scene, quick=quick, quiet=quiet)
    png, csv = out / f"{name}.png", out / f"{name}.csv"
    for target, write in ((csv, study.write_csv), (png, study.save_png)):
        try:
            write(target)
        except OSError as exc:  # e.g. the directory became read-only, or the disk is full
            raise InvalidScene(f"cannot write {target}: {exc.strerror or exc}", key="out") from None
    seconds = time.perf_counter() - t0  # solves, figure and files
    return {"name": name, "png": str(png), "csv": str(csv), "rows": len(study.rows), "points": study.points,
            "seconds": seconds, "notes": list(study.notes)}


# ------------------------------------------------------------------ CLI
def add_cli(subparsers) -> None:
    """Add ``thermoopt study NAME --out DIR [--quick] [--quiet]`` and ``thermoopt study --list``."""
    p = subparsers.add_parser(
        "study", help="run one of the paper's studies (fig2 ... fig8, or all)",
        description="Run a named study and write DIR/NAME.png and DIR/NAME.csv. The scenes are "
                    "problems/NAME.toml; --scene and --set vary them.")
    p.add_argument("name", nargs="?", help="study name (see --list), or 'all'")
    p.add_argument("--out", default=".", metavar="DIR", help="output directory, created if missing (default: .)")
    p.add_argument("--quick", action="store_true", help="a reduced grid (seconds; for checks, not for reading)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no findings, only the written paths")
    p.add_argument("--list", action="store_true", help="list the studies and exit")
    p.add_argument("--scene", metavar="FILE", help="use this scene file instead of problems/NAME.toml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change a scene key of the study's scene, e.g. --set chain.n=20 (repeatable)")
    p.set_defaults(func=_handler)


def _handler(args) -> int:
    if args.list:
        width = max(map(len, STUDIES))
        for name, (_, text) in STUDIES.items():
            print(f"{name:<{width}}  {text}")
        return 0
    if not args.name:
        raise InvalidScene("thermoopt study needs a study name (or --list); studies: " + ", ".join(STUDIES),
                           key="study")
    names = list(STUDIES) if args.name == "all" else [args.name]
    for name in names:
        _check_name(name)
    if args.scene and len(names) > 1:
        raise InvalidScene("--scene applies to one study; give a study name, not 'all'", key="scene")
    for name in names:
        scene = _scene_for(name, args.scene, args.set)
        info = run_study(name, args.out, quick=args.quick, quiet=args.quiet, scene=scene)
        print(f"{name}: {info['points']} solves in {info['seconds']:.2f} s -> {info['png']}, {info['csv']}")
        if not args.quiet:
            for note in info["notes"]:
                print(f"  {note}")
    return 0


def _scene_for(name: str, scene_file: str | None, settings: list[str]):
    if not settings:
        return scene_file
    from ..overrides import apply

    return apply(load_scene(name, scene_file), settings, where=scene_file or name)
