"""Pictures of a solved chain and of a continuation path (matplotlib, no pyplot state).

``plot_result`` draws the chain as it sits between the walls, every sphere
coloured by its temperature and every contact marked by a bar as long as its
contact diameter 2a, above the temperature and non-dimensional displacement
profiles. It takes a PMA ``Result`` or a CMA result (which has no contacts:
spheres are drawn at their displaced centres with their reference radii).
Files are written atomically (``io.atomic_savefig``).
"""
from __future__ import annotations

import os

import numpy as np
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from .io import atomic_savefig

_UNITS = ((1.0, "m"), (1e-3, "mm"), (1e-6, "µm"), (1e-9, "nm"))
CMAP = "plasma"


def length_unit(length: float) -> tuple[float, str]:
    """The largest of m, mm, µm, nm in which ``length`` (m) is at least 1."""
    for factor, name in _UNITS:
        if length >= factor:
            return factor, name
    return _UNITS[-1]


def _fields(result) -> dict:
    """Positions, radii, temperatures and contact radii (m, K) from a PMA or CMA result."""
    scene = result.scene
    d = result.to_dict()
    p = d["particles"]
    x = np.asarray(p["x"], dtype=float)
    radius = np.asarray(p["radius"], dtype=float) if p.get("radius") else np.asarray(scene.radius, dtype=float)
    contacts = d.get("contacts") or {}
    a = np.asarray(contacts.get("contact_radius") or [], dtype=float)
    overlap = np.asarray(contacts.get("overlap") or [], dtype=float)
    return {"x": x, "R": radius, "T": np.asarray(p["T"], dtype=float), "u_nd": np.asarray(p["u_nd"], dtype=float),
            "a": a, "overlap": overlap, "force": d.get("force"), "heat": d.get("heat"),
            "model": d.get("model") or "pma", "L": (1 - scene.strain) * scene.L0, "scene": scene}


def _contact_planes(x: np.ndarray, R: np.ndarray, L: float) -> np.ndarray:
    """x of each contact plane (m): the walls, and the middle of each overlap lens."""
    inner = 0.5 * ((x[:-1] + R[:-1]) + (x[1:] - R[1:]))
    return np.concatenate(([0.0], inner, [L]))


#: Longer chains are drawn broken: the first and last SHOWN spheres, with the middle cut out.
MAX_DRAWN = 30
SHOWN = 12


def draw_chain(ax, result) -> None:
    """The chain between its walls on ``ax``: spheres coloured by T, contact diameters as bars.

    A chain of more than MAX_DRAWN spheres is drawn broken (its first and
    last SHOWN spheres, the middle cut out), so the spheres stay visible.
    """
    f = _fields(result)
    x, R, T, a, L = f["x"], f["R"], f["T"], f["a"], f["L"]
    unit, uname = length_unit(max(L, float(R.max())))
    s = 1.0 / unit
    if len(x) > MAX_DRAWN:
        _draw_broken(ax, f, s)
        return
    r_max = float(R.max()) * s
    wall = 0.25 * r_max
    ax.add_patch(Rectangle((-wall, -1.25 * r_max), wall, 2.5 * r_max, color="#4a78c2", zorder=1))
    ax.add_patch(Rectangle((L * s, -1.25 * r_max), wall, 2.5 * r_max, color="#c8503c", zorder=1))
    spheres = PatchCollection([Circle((xi * s, 0.0), ri * s) for xi, ri in zip(x, R)], cmap=CMAP,
                              edgecolor="black", linewidth=0.4, zorder=2)
    spheres.set_array(T)
    ax.add_collection(spheres)
    cbar = ax.figure.colorbar(spheres, ax=ax, fraction=0.04, pad=0.01, shrink=0.8)
    cbar.set_label("T (K)")
    if len(a) == len(x) + 1:
        planes = _contact_planes(x, R, L) * s
        bars = [((px, -ai * s), (px, ai * s)) for px, ai in zip(planes, a)]
        ax.add_collection(LineCollection(bars, colors="#00d5ff", linewidths=3, zorder=3))
        note = "; cyan bars: contact diameters 2a"
    else:
        note = ""
    ax.set_xlim(-1.5 * wall, L * s + 1.5 * wall)
    ax.set_ylim(-1.3 * r_max, 1.3 * r_max)
    ax.set_aspect("equal")
    ax.set_yticks([])
    ax.set_xlabel(f"x ({uname}); cold wall left, hot wall right{note}")


def _draw_broken(ax, f, s: float) -> None:
    """A long chain: spheres 1..SHOWN and N-SHOWN+1..N, the cut marked, x to scale within each part."""
    x, R, T, a, L = f["x"], f["R"], f["T"], f["a"], f["L"]
    n = len(x)
    keep = np.r_[0:SHOWN, n - SHOWN:n]
    r_max = float(R.max()) * s
    gap = 8 * r_max  # drawn width of the cut
    # shift the hot-side part left so that it starts one gap after the cold-side part ends
    shift = (x[n - SHOWN] - R[n - SHOWN]) * s - ((x[SHOWN - 1] + R[SHOWN - 1]) * s + gap)
    pos = np.where(np.arange(n) < SHOWN, x * s, x * s - shift)
    wall = 0.25 * r_max
    right = L * s - shift
    ax.add_patch(Rectangle((-wall, -1.25 * r_max), wall, 2.5 * r_max, color="#4a78c2", zorder=1))
    ax.add_patch(Rectangle((right, -1.25 * r_max), wall, 2.5 * r_max, color="#c8503c", zorder=1))
    spheres = PatchCollection([Circle((pos[i], 0.0), R[i] * s) for i in keep], cmap=CMAP, edgecolor="black",
                              linewidth=0.4, zorder=2)
    spheres.set_array(T[keep])
    spheres.set_clim(float(T.min()), float(T.max()))
    ax.add_collection(spheres)
    ax.figure.colorbar(spheres, ax=ax, fraction=0.04, pad=0.01, shrink=0.8).set_label("T (K)")
    cut = (x[SHOWN - 1] + R[SHOWN - 1]) * s + gap / 2
    ax.text(cut, 0.0, f"· · ·\n{n - 2 * SHOWN} more", ha="center", va="center", fontsize=7)
    if len(a) == n + 1:
        planes = _contact_planes(x, R, L) * s
        idx = np.r_[0:SHOWN, n - SHOWN + 1:n + 1]
        bars = [((planes[j] - (shift if j > SHOWN else 0.0), -a[j] * s),
                 (planes[j] - (shift if j > SHOWN else 0.0), a[j] * s)) for j in idx]
        ax.add_collection(LineCollection(bars, colors="#00d5ff", linewidths=3, zorder=3))
    ax.set_xlim(-1.5 * wall, right + 1.5 * wall)
    ax.set_ylim(-1.3 * r_max, 1.3 * r_max)
    ax.set_aspect("equal")
    ax.set_yticks([])
    ax.set_xticks([])
    d = 2 * float(np.mean(R))
    d_unit, d_name = length_unit(d)
    ax.set_xlabel(f"spheres 1-{SHOWN} and {n - SHOWN + 1}-{n} of {n} (the middle cut out); "
                  f"diameter {d / d_unit:.3g} {d_name}; cyan bars: contact diameters 2a")


def plot_result(result, path: str | os.PathLike | None = None) -> Figure:
    """The solved chain above its T and u_nd profiles; saved atomically to ``path`` (png, pdf, svg) if given."""
    f = _fields(result)
    scene = f["scene"]
    n = len(f["T"])
    m = np.arange(1, n + 1)
    fig = Figure(figsize=(10, 6.2), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=(1.0, 1.25))
    ax_chain = fig.add_subplot(grid[0, :])
    ax_T = fig.add_subplot(grid[1, 0])
    ax_u = fig.add_subplot(grid[1, 1])

    draw_chain(ax_chain, result)
    model = "CMA (continuum)" if f["model"] == "cma" else "PMA (particles)"
    head = f"{scene.title}\n{scene.describe()}" if scene.title else scene.describe()
    ax_chain.set_title(f"{head}\n{model}: F = {f['force']:.4g} N, Q = {f['heat']:.4g} W", fontsize=10)

    marker = "o" if n <= 60 else None
    ax_T.plot(m, f["T"], marker=marker, ms=4, color="#c8503c")
    ax_T.axhline(scene.t_cold, color="#4a78c2", lw=0.8, ls=":", label=f"walls ({scene.t_cold:g}, {scene.t_hot:g} K)")
    ax_T.axhline(scene.t_hot, color="#c8503c", lw=0.8, ls=":")
    ax_T.set_xlabel("particle m (1 at the cold wall)")
    ax_T.set_ylabel("T (K)")
    ax_T.legend(fontsize=8, loc="best")

    X = np.cumsum(2 * np.asarray(scene.radius, dtype=float)) - np.asarray(scene.radius, dtype=float)
    ref = (X - X[0]) / (X[-1] - X[0]) if n > 1 else np.zeros(1)
    ax_u.plot(m, f["u_nd"], marker=marker, ms=4, color="#3c3c8c", label="u_nd")
    ax_u.plot(m, ref, lw=0.8, ls="--", color="gray", label="uniform compression")
    ax_u.set_xlabel("particle m (1 at the cold wall)")
    ax_u.set_ylabel("u_nd = (u_m - u_1) / (u_N - u_1)")
    ax_u.legend(fontsize=8, loc="best")
    for ax in (ax_T, ax_u):
        ax.grid(alpha=0.3)
    if path is not None:
        atomic_savefig(fig, path, dpi=150)
    return fig


def plot_path(path, ax=None) -> Figure:
    """Force and heat flow along a ContinuationPath (``path.key`` on the x axis); returns the figure."""
    if ax is None:
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    values = np.asarray(path.values, dtype=float)
    ax.plot(values, path.force, "o-", ms=3, color="#3c3c8c", label="force F (N)")
    ax.set_xlabel(path.key)
    ax.set_ylabel("F (N)", color="#3c3c8c")
    twin = ax.twinx()
    twin.plot(values, path.heat, "s-", ms=3, color="#c8503c", label="heat Q (W)")
    twin.set_ylabel("Q (W)", color="#c8503c")
    ax.set_title(f"continuation in {path.key}: {len(values)} steps, {path.rejected} rejected", fontsize=10)
    ax.grid(alpha=0.3)
    return fig
