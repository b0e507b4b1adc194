"""Pictures of a solved packing: its force and heat networks, and their distributions (matplotlib, no pyplot).

``plot_network`` draws a 2-D packing, or the slice |y - y0| < R of a 3-D one
(each sphere as its cross-section with the plane y = y0), in the x-z plane
between the cold wall (z = 0, bottom) and the hot wall (z = H, top): spheres
coloured by T (rattlers, T NaN, in grey), and in two panels the contacts as
lines of width proportional to the contact force and to the heat flow.
``plot_distributions`` draws the histograms of F / <F> and |Q| / <|Q|>.
They take plain arrays (the solver's result class is not needed) and write
files atomically (``thermoopt.io.atomic_savefig``).
"""
from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ..io import atomic_savefig
from ..plots import CMAP, length_unit

#: Widest network line (points), for the largest force or heat flow drawn.
MAX_WIDTH = 4.0


def plot_network(centres, radii, T, ci, cj, force, heat, box: Sequence[float], dim: int,
                 path: str | os.PathLike | None = None, slice: float | None = None,
                 title: str | None = None) -> Figure:
    """The force network (left) and heat network (right) over the spheres coloured by temperature.

    ``centres`` (N, 3) m and ``radii`` (N,) m as solved; ``T`` (N,) K (NaN or None for rattlers);
    ``ci``, ``cj`` (C,) contact indices (``cj`` -1 cold wall, -2 hot wall, -3 side wall);
    ``force`` (C,) N and ``heat`` (C,) W per contact; ``box = (Lx, Ly, H)`` m, H the solved wall gap;
    ``dim`` 2 or 3. A 3-D packing is cut at y = ``slice`` (m; default Ly / 2): spheres with
    |y - y0| < R are drawn as their cross-sections, and the contacts between two of them and
    with the walls. Contacts through a periodic side are drawn to the minimum image. Line width
    is proportional to |F| and |Q| (``MAX_WIDTH`` points for the largest in the picture).
    Saved to ``path`` (png, pdf, svg) when given; returns the figure.
    """
    x = np.asarray(centres, dtype=float).reshape(-1, 3)
    R = np.asarray(radii, dtype=float)
    temp = np.array([np.nan if v is None else v for v in np.asarray(T, dtype=object)], dtype=float)
    ci = np.asarray(ci, dtype=int).reshape(-1)
    cj = np.asarray(cj, dtype=int).reshape(-1)
    F = np.abs(np.asarray(force, dtype=float).reshape(-1))
    Q = np.abs(np.asarray(heat, dtype=float).reshape(-1))
    Lx, Ly, H = (float(v) for v in box)
    if dim == 3:
        y0 = 0.5 * Ly if slice is None else float(slice)
        section = R ** 2 - (x[:, 1] - y0) ** 2
        shown = section > 0
        drawn_R = np.sqrt(np.maximum(section, 0.0))
        s, u = length_unit(max(Lx, H))
        where = f"slice |y - {y0 / s:.4g} {u}| < R: {int(shown.sum())} of {len(R)} spheres"
    else:
        shown = np.ones(len(R), dtype=bool)
        drawn_R = R
        where = f"{len(R)} spheres"
    keep = shown[ci] & ((cj < 0) | shown[np.maximum(cj, 0)])
    segments = _segments(x, R, ci[keep], cj[keep], Lx, H)

    scale, unit = length_unit(max(Lx, H))
    fig = Figure(figsize=(11.0, 4.6 * max(0.6, min(H / Lx, 2.0)) + 1.2), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    finite = temp[shown & np.isfinite(temp)]
    norm = Normalize(*(finite.min(), finite.max()) if len(finite) else (0.0, 1.0))
    if norm.vmin == norm.vmax:
        norm = Normalize(norm.vmin - 0.5, norm.vmax + 0.5)
    for ax, values, label, color in ((axes[0], F[keep], "contact force", "black"),
                                     (axes[1], Q[keep], "heat flow", "navy")):
        idx = np.flatnonzero(shown)
        live = idx[np.isfinite(temp[idx])]
        dead = idx[~np.isfinite(temp[idx])]
        spheres = PatchCollection([Circle((x[i, 0] / scale, x[i, 2] / scale), drawn_R[i] / scale) for i in live],
                                  cmap=CMAP, norm=norm, edgecolor="white", linewidth=0.3, alpha=0.9)
        spheres.set_array(temp[live])
        ax.add_collection(spheres)
        if len(dead):
            ax.add_collection(PatchCollection(
                [Circle((x[i, 0] / scale, x[i, 2] / scale), drawn_R[i] / scale) for i in dead],
                facecolor="lightgrey", edgecolor="grey", linewidth=0.3))
        top = values.max() if len(values) and values.max() > 0 else 1.0
        ax.add_collection(LineCollection(segments / scale, linewidths=MAX_WIDTH * values / top, colors=color,
                                         capstyle="round"))
        ax.axhline(0.0, color="tab:blue", linewidth=2.5)
        ax.axhline(H / scale, color="tab:red", linewidth=2.5)
        pad = 0.02 * max(Lx, H) / scale
        ax.set_xlim(-pad, Lx / scale + pad)
        ax.set_ylim(-2 * pad, H / scale + 2 * pad)
        ax.set_aspect("equal")
        ax.set_xlabel(f"x ({unit})")
        ax.set_title(f"{label}: line width ~ {'|F|' if color == 'black' else '|Q|'} "
                     f"(max {top:.3g} {'N' if color == 'black' else 'W'})", fontsize=10)
    axes[0].set_ylabel(f"z ({unit}); cold wall at 0, hot wall at H")
    fig.colorbar(spheres, ax=axes, label="T (K)" + (" (grey: rattler)" if (~np.isfinite(temp[shown])).any() else ""),
                 shrink=0.85)
    fig.suptitle(title or f"Packing networks ({where})", fontsize=11)
    if path is not None:
        atomic_savefig(fig, path, dpi=130)
    return fig


def _segments(x, R, ci, cj, Lx, H) -> np.ndarray:
    """(C, 2, 2) x-z end points: centre to centre (minimum image in x), or centre to the wall."""
    seg = np.zeros((len(ci), 2, 2))
    seg[:, 0] = x[ci][:, [0, 2]]
    pair = cj >= 0
    end = x[np.maximum(cj, 0)][:, [0, 2]]
    dx = end[:, 0] - seg[:, 0, 0]
    end[:, 0] -= Lx * np.round(dx / Lx)  # periodic sides; with side walls no contact is that long
    seg[pair, 1] = end[pair]
    cold, hot, side = cj == -1, cj == -2, cj == -3
    seg[cold, 1] = np.column_stack([seg[cold, 0, 0], np.zeros(cold.sum())])
    seg[hot, 1] = np.column_stack([seg[hot, 0, 0], np.full(hot.sum(), H)])
    left = seg[side, 0, 0] < 0.5 * Lx
    seg[side, 1] = np.column_stack([np.where(left, 0.0, Lx), seg[side, 0, 1]])
    return seg


def plot_distributions(force, heat, path: str | os.PathLike | None = None, *, log: bool = True,
                       bins: int = 40, title: str | None = None) -> Figure:
    """Histograms (probability densities) of F / <F> and |Q| / <|Q|> over the contacts given.

    ``force`` (N) and ``heat`` (W) are per contact (pass the pair contacts, or all of them);
    zeros (open pairs) are left out of the means. ``log``: logarithmic density axis, where the
    exponential tail of a force network shows as a straight line (e^-x drawn for reference).
    Saved to ``path`` when given; returns the figure.
    """
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, values, name in ((axes[0], force, "F"), (axes[1], heat, "|Q|")):
        v = np.abs(np.asarray(values, dtype=float).reshape(-1))
        v = v[np.isfinite(v) & (v > 0)]
        ax.set_xlabel(f"{name} / <{name}>")
        ax.set_ylabel("probability density")
        if not len(v):
            ax.text(0.5, 0.5, "no loaded contacts", ha="center", va="center", transform=ax.transAxes)
            continue
        ratio = v / v.mean()
        ax.hist(ratio, bins=bins, density=True, color="tab:orange" if name == "F" else "tab:blue",
                alpha=0.8, label=f"{len(v)} contacts")
        grid = np.linspace(0.0, ratio.max(), 200)
        ax.plot(grid, np.exp(-grid), "k--", linewidth=1, label="e^-x")
        if log:
            ax.set_yscale("log")
        spread = ratio.std()
        ax.set_title(f"{name}: std / mean = {spread:.3g}", fontsize=10)
        ax.legend(fontsize=9)
    fig.suptitle(title or "Distributions of contact force and heat flow, normalised by their means", fontsize=11)
    if path is not None:
        atomic_savefig(fig, path, dpi=130)
    return fig
