"""What every study shares: its scene, its grid, the solves along it, and its table.

A study reads a scene from ``problems/NAME.toml`` (or one the caller
passes), takes its grid from that scene's ``[sweep]`` table (the format of
INTERFACE.md, so ``thermoopt sweep`` reads the same file), solves the
particle model (PMA, ``thermoopt.solve``) and the continuum model (CMA,
``thermoopt.solve_cma``) at every point and returns a ``Study``: a table
(columns and rows) and a matplotlib figure.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..cma import solve_cma
from ..errors import InvalidScene, NoEquilibrium
from ..io import atomic_savefig, atomic_write
from ..progress import Progress
from ..scene import Scene
from ..solve import solve
from ..sweeps.grid import expand_axis

def _problems_folder() -> Path:
    """The studies' scene files: the installed copy (thermoopt/problems, see pyproject.toml), or the checkout's problems/."""
    here = Path(__file__).resolve().parents[1]
    installed = here / "problems"
    return installed if (installed / "fig2.toml").exists() else here.parent / "problems"


#: Where the studies' scene files live.
PROBLEMS = _problems_folder()

#: Resolution of saved figures (dots per inch).
DPI = 150


@dataclass
class Study:
    """The outcome of one study: a table and a figure.

    ``columns`` name the table's columns (units in the study's docstring),
    ``rows`` hold one tuple per row; ``figure`` is a matplotlib Figure (no
    pyplot state); ``scene`` is the study's base scene; ``notes`` are one-line
    findings (printed by the CLI); ``points`` counts the solves.
    """

    name: str
    columns: list[str]
    rows: list[tuple]
    figure: Any
    scene: Scene
    notes: list[str] = field(default_factory=list)
    points: int = 0

    def column(self, name: str) -> np.ndarray:
        """One column as an array (float where it can be, else object)."""
        if name not in self.columns:
            raise KeyError(f"{self.name} has no column {name!r} (columns: {', '.join(self.columns)})")
        j = self.columns.index(name)
        values = [r[j] for r in self.rows]
        try:
            return np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            return np.asarray(values, dtype=object)

    def write_csv(self, path: str | os.PathLike) -> None:
        """The table as CSV with a header row, written atomically (floats to 12 significant digits)."""
        with atomic_write(path, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for row in self.rows:
                w.writerow([f"{v:.12g}" if isinstance(v, float) else v for v in row])

    def save_png(self, path: str | os.PathLike, dpi: int = DPI) -> None:
        """The figure as PNG, written atomically."""
        atomic_savefig(self.figure, path, dpi=dpi)


# ------------------------------------------------------------------ scenes
def load_scene(name: str, scene: Scene | str | os.PathLike | None = None) -> Scene:
    """The study's scene: ``scene`` itself, the file it names, or problems/NAME.toml."""
    if isinstance(scene, Scene):
        return scene
    path = Path(scene) if scene is not None else PROBLEMS / f"{name}.toml"
    if scene is None and not path.exists():
        raise InvalidScene(f"the scene of study {name} is missing: {path} not found "
                           "(pass scene= or --scene FILE)")
    return Scene.from_toml(path)


def reduce(values: Sequence, keep: int) -> list:
    """At most ``keep`` of ``values``, evenly spread, first and last included (quick grids)."""
    values = list(values)
    if len(values) <= keep:
        return values
    idx = np.unique(np.round(np.linspace(0, len(values) - 1, keep)).astype(int))
    return [values[i] for i in idx]


def grid(name: str, scene: Scene, keys: Sequence[str], quick: bool, keep: Mapping[str, int] | None = None) -> dict:
    """The study's axes {key: values} from the scene's [sweep] table.

    The table must sweep exactly ``keys`` (the study's axes); in quick mode
    each axis is reduced to ``keep[key]`` values (3 unless told).
    """
    table = scene.sweep_table or {}
    missing = [k for k in keys if k not in table]
    extra = [k for k in table if k not in keys]
    if missing or extra:
        what = (f"is missing {', '.join(missing)}" if missing else "") + ("; " if missing and extra else "") + \
               (f"has keys the study does not sweep: {', '.join(extra)}" if extra else "")
        raise InvalidScene(f"the [sweep] table of study {name} {what} (it sweeps {', '.join(keys)})",
                           key="sweep")
    # the same [sweep] format as `thermoopt sweep`, parsed by the same code
    axes = {k: list(expand_axis(k, table[k])[0]) for k in keys}
    if quick:
        keep = dict(keep or {})
        axes = {k: reduce(v, keep.get(k, 3)) for k, v in axes.items()}
    return axes


# ------------------------------------------------------------------ solves
def _where(changes: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in changes.items())


class Solver:
    """Solve the PMA and the CMA at the grid points of one study, with a progress bar.

    Points are visited in the order given; studies order them along the
    sweep (neighbours one after another), and each PMA solve warm-starts
    from the previous point's state when the chain length is unchanged
    (``solve(..., guess=previous)``): continuation along the sweep.
    A point without an equilibrium stops the study with the point named.
    """

    def __init__(self, name: str, scene: Scene, total: int, quiet: bool = False):
        self.name, self.scene = name, scene
        self.bar = Progress(total, name, quiet=quiet)
        self.points = 0
        self.outside = 0  # PMA points whose contacts leave the model's validity range (a/R bound)
        self.previous = None  # the last PMA result: the warm start of the next point

    def __enter__(self) -> "Solver":
        self.bar.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.__exit__(*exc)

    def at(self, changes: Mapping[str, Any]) -> Scene:
        return self.scene.replace(dict(changes)) if changes else self.scene

    def pma(self, changes: Mapping[str, Any]):
        """The PMA result at the base scene with ``changes`` (dotted keys) applied."""
        scene = self.at(changes)
        guess = self.previous if self.previous is not None and self.previous.scene.n == scene.n else None
        try:
            result = solve(scene, guess=guess)
        except NoEquilibrium as exc:
            raise type(exc)(f"study {self.name}, PMA at {_where(changes)}: {exc}", **exc.info) from None
        self.previous = result
        self.points += 1
        self.outside += any("validity range" in w for w in result.warnings)
        self.bar.update()
        return result

    def validity_note(self) -> str:
        """One line: how many PMA points lie outside the small-strain range (MODEL.md, 'Validity')."""
        bound = self.scene.solve_options["validity"]
        return (f"{self.outside} of {self.points} PMA points have a contact with a/R above {bound:g} "
                "(outside the model's small-strain range)")

    def cma(self, changes: Mapping[str, Any], **options):
        """The CMA result at the base scene with ``changes`` applied (options of ``solve_cma``)."""
        scene = self.at(changes)
        try:
            return solve_cma(scene, **options)
        except NoEquilibrium as exc:
            raise type(exc)(f"study {self.name}, CMA at {_where(changes)}: {exc}", **exc.info) from None


def solve_grid(name: str, scene: Scene, keys: tuple[str, str], quick: bool, keep: Mapping[str, int],
               quiet: bool) -> tuple[list, list, dict, Solver]:
    """The PMA and the CMA at every point of a study's two-axis grid ``keys`` = (inner, outer).

    Points are visited along the inner axis, back and forth, one outer value
    after another (``serpentine``), each warm-starting the next. Returns
    (inner values, outer values, {(inner, outer): (pma, cma)}, the Solver:
    its ``points`` and ``validity_note``).
    """
    axes = grid(name, scene, keys, quick, keep)
    inner, outer = axes[keys[0]], axes[keys[1]]
    out = {}
    with Solver(name, scene, len(inner) * len(outer), quiet) as s:
        for o, i in serpentine(outer, inner):
            ch = {keys[0]: i, keys[1]: o}
            out[(i, o)] = (s.pma(ch), s.cma(ch))
    return inner, outer, out, s


def serpentine(outer: Iterable, inner: Sequence) -> list[tuple]:
    """(o, i) pairs with the inner axis reversed on every other row, so neighbours follow each other."""
    pairs = []
    for n, o in enumerate(outer):
        for i in (inner if n % 2 == 0 else list(reversed(inner))):
            pairs.append((o, i))
    return pairs
