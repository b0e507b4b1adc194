"""One look for every study figure: PMA solid with filled markers, CMA dashed,
one colour per strain and per material across all figures, readable at README width."""
from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Any, Iterator

import matplotlib
import numpy as np
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure  # noqa: F401 (re-exported for the studies)

PMA = {"linestyle": "-", "linewidth": 1.8, "marker": "o", "markersize": 4.5}
CMA = {"linestyle": "--", "linewidth": 1.6}
#: The three conductivity fits of the CMA, told apart by dash pattern.
CMA_FIT = {"batchelor": (0, (6, 3)), "chan-tien": (0, (6, 2, 1.5, 2)), "siu-lee": (0, (1.5, 2))}
LIMIT = {"color": "0.45", "linestyle": ":", "linewidth": 1.3}

# Paul Tol's "vibrant" scheme (colour-blind safe), fixed per strain so that a
# strain has the same colour in every figure.
STRAIN_COLOURS = {0.01: "#0077BB", 0.02: "#33BBEE", 0.025: "#009988", 0.05: "#EE7733", 0.10: "#CC3311"}
MATERIAL_COLOURS = {"SS304": "#333333", "Al": "#AA3377", "PTFE": "#BB8800"}
#: Temperature differences (figs 3, 4, 8) on one colour scale, 0 to 1000 K.
DT_CMAP = LinearSegmentedColormap.from_list("dT", matplotlib.colormaps["plasma"](np.linspace(0.0, 0.85, 256)))
DT_NORM = Normalize(0.0, 1000.0)

RC = {
    "font.size": 10.5, "axes.titlesize": 11, "axes.labelsize": 10.5, "legend.fontsize": 9,
    "xtick.labelsize": 9.5, "ytick.labelsize": 9.5, "axes.grid": True, "grid.alpha": 0.3,
    "axes.spines.top": False, "axes.spines.right": False, "legend.frameon": False,
}


def strain_colour(eps: float) -> str:
    for key, colour in STRAIN_COLOURS.items():
        if math.isclose(eps, key, rel_tol=1e-9):
            return colour
    return matplotlib.colormaps["viridis"](min(eps / 0.12, 1.0))


def material_colour(name: str) -> str:
    return MATERIAL_COLOURS.get(name, "#0077BB")


def dT_colour(dT: float):
    return DT_CMAP(DT_NORM(dT))


def dT_levels(dTs) -> list:
    """The temperature differences drawn as curves: every 200 K when the grid has them, else all."""
    pick = [d for d in dTs if math.isclose(d % 200.0, 0.0, abs_tol=1e-9) or math.isclose(d % 200.0, 200.0)]
    return pick if len(pick) >= 3 else list(dTs)


def pma(n_points: int, **extra) -> dict:
    """The PMA line style; markers thinned on dense curves so dashed CMA lines stay visible."""
    return dict(PMA, markevery=max(1, round(n_points / 20)), **extra)


@contextmanager
def style():
    """Apply the studies' rc settings while a figure is drawn."""
    with matplotlib.rc_context(RC):
        yield


@contextmanager
def side_by_side():
    """The studies' pair of panels (11 x 4.4 in) in their style, for the time the figure is drawn:
    yields (fig, left axes, right axes)."""
    with style():
        fig, (ax, ax2) = figure(2, width=11.0, height=4.4)
        yield fig, ax, ax2


def groups(values: np.ndarray, colour) -> Iterator[tuple[Any, np.ndarray, str]]:
    """(value, the rows holding it, ``colour(value)``) for each distinct value of a table column, in order
    of first appearance: one curve per material or strain."""
    for v in dict.fromkeys(values):
        yield v, values == v, colour(v)


def figure(ncols: int = 1, width: float | None = None, height: float = 4.2) -> tuple[Figure, list]:
    """A Figure (no pyplot) with ``ncols`` axes side by side, constrained layout."""
    fig = Figure(figsize=(width or (6.4 if ncols == 1 else 5.2 * ncols), height), dpi=100, layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


def h_text(h: float) -> str:
    """A wall coefficient for a caption: 'inf' or 1e7-style."""
    if math.isinf(h):
        return "∞"
    e = math.floor(math.log10(h)) if h > 0 else 0
    return f"10$^{{{e}}}$" if h > 0 and e >= 2 and math.isclose(h, 10**e) else f"{h:g}"


def caption(scene, *, strain: bool = False, dT: bool = False, h: bool = True, material: bool = True) -> str:
    """The loads of a study in one line: material, N, R, t_cold and the fixed loads."""
    parts = []
    if material:
        parts.append(scene.material_names[0])
    parts += [f"N = {scene.n}", f"R = {scene.radius[0] * 1e3:g} mm", f"T$_{{cold}}$ = {scene.t_cold:g} K"]
    if dT:
        parts.append(f"ΔT = {scene.dT:g} K")
    if strain:
        parts.append(f"ε = {scene.strain:g}")
    if h:
        parts.append(f"h$_w$ = {h_text(scene.h_cold)} W/m²K")
    parts.append(f"CMA c$_σ$ = {scene.cma_options['c_sigma']}")
    # the paper's model: say so, since its contacts are far beyond yield (docs/studies.md)
    parts.append("elastic Hertz contacts (yield not modelled)" if scene.contact == "hertz"
                 else f"{scene.contact} contacts")
    return ", ".join(parts)


def title(fig: Figure, text: str, sub: str) -> None:
    fig.suptitle(f"{text}\n{sub}", fontsize=11)


def pct(eps: float) -> str:
    return f"{eps * 100:g} %"
