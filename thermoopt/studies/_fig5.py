"""Fig. 5: heat flow against the wall heat-transfer coefficient, between the insulating and the perfect wall."""
from __future__ import annotations

import math

import numpy as np

from ..scene import Scene
from . import _style as st
from ._base import Solver, Study, grid, load_scene

KEYS = ("load.strain", "load.h_wall")


def fig5(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """Heat Q (W) against h_w (W/(m^2 K)) at several strains, with the two limits.

    Grid: the scene's [sweep] over ``load.strain`` and ``load.h_wall``
    (problems/fig5.toml: strains 2.5, 5, 10 %, h_w = 1 to 1e7 W/(m^2 K),
    dT = 300 K). The insulating limit is Q = 0; the perfect wall (h_w = inf)
    is solved at each strain. The CMA has no wall resistance, so its heat does
    not depend on h_w. Columns: strain, h_wall, heat_pma (W), heat_perfect
    (W), heat_cma (W), heat_fraction (heat_pma / heat_perfect).
    """
    scene = load_scene("fig5", scene)
    axes = grid("fig5", scene, KEYS, quick, {"load.strain": 3, "load.h_wall": 5})
    strains, hs = axes["load.strain"], sorted(axes["load.h_wall"])
    rows = []
    with Solver("fig5", scene, len(strains) * (len(hs) + 1), quiet) as s:
        for eps in strains:
            perfect = s.pma({"load.strain": eps, "load.h_wall": "inf"}).heat
            cma = s.cma({"load.strain": eps, "load.h_wall": "inf"}).heat
            for h in hs:  # from the insulating end up: each point is the next one's neighbour
                q = s.pma({"load.strain": eps, "load.h_wall": h}).heat
                rows.append((float(eps), float(h), q, perfect, cma, q / perfect))
    study = Study("fig5", ["strain", "h_wall", "heat_pma", "heat_perfect", "heat_cma", "heat_fraction"], rows,
                  None, scene, points=s.points)
    study.figure = _plot(study)
    for eps in strains:
        sel = study.column("strain") == eps
        f = study.column("heat_fraction")[sel]
        h = study.column("h_wall")[sel]
        half = _crossing(h, f, 0.5)
        study.notes.append(f"strain {eps:g}: half the perfect-wall heat "
                           + (f"at h_w ~ {half:.3g} W/(m^2 K)" if half else "not reached in the range")
                           + f"; {f[-1]:.4f} of it at h_w = {h[-1]:g}")
    study.notes.append(s.validity_note())
    return study


def _crossing(h, f, level):
    """h where f first crosses ``level`` (log-linear interpolation), or None."""
    above = np.flatnonzero(f >= level)
    if len(above) == 0 or above[0] == 0:
        return None
    i = above[0]
    t = (level - f[i - 1]) / (f[i] - f[i - 1])
    return float(10 ** (math.log10(h[i - 1]) + t * (math.log10(h[i]) - math.log10(h[i - 1]))))


def _plot(study: Study):
    scene = study.scene
    eps_all, h_all = study.column("strain"), study.column("h_wall")
    with st.side_by_side() as (fig, ax, ax2):
        for eps, sel, c in st.groups(eps_all, st.strain_colour):
            h = h_all[sel]
            perfect, cma = study.column("heat_perfect")[sel][0], study.column("heat_cma")[sel][0]
            ax.plot(h, study.column("heat_pma")[sel], color=c, label=f"PMA, ε = {st.pct(eps)}", **st.pma(len(h)))
            ax.axhline(perfect, **dict(st.LIMIT, color=c))
            ax.axhline(cma, color=c, **dict(st.CMA, linewidth=1.2), alpha=0.8)
            ax2.plot(h, study.column("heat_fraction")[sel], color=c, label=f"PMA, ε = {st.pct(eps)}", **st.pma(len(h)))
        ax.axhline(0.0, color="0.2", linewidth=1.0)
        ax.plot([], [], **st.LIMIT, label="PMA, perfect wall (h$_w$ = ∞)")
        ax.plot([], [], color="0.45", **st.CMA, label="CMA (no wall resistance)")
        for a in (ax, ax2):
            a.set_xscale("log")
            a.set_xlabel("wall heat-transfer coefficient h$_w$ (W/m²K)")
            a.text(h_all.max(), 0.0, "insulating limit: Q = 0 ", ha="right", va="top", fontsize=8.5, color="0.2")
        ax.set_ylabel("heat flow through the chain Q (W)")
        top = max(study.column("heat_cma").max(), study.column("heat_perfect").max())
        ax.set_ylim(-0.06 * top, 1.45 * top)  # room above the limits for the legend
        ax.legend(loc="upper left", fontsize=8.5, ncol=2)
        ax2.axhline(1.0, **st.LIMIT)
        ax2.axhline(0.0, color="0.2", linewidth=1.0)
        ax2.text(h_all.min(), 1.0, " perfect wall (h$_w$ = ∞)", va="bottom", fontsize=8.5, color="0.35")
        ax2.set_ylabel("Q / Q(h$_w$ = ∞)")
        ax2.set_ylim(-0.08, 1.1)
        ax2.legend(loc="center left", bbox_to_anchor=(0.0, 0.55))
        st.title(fig, f"Fig. 5: heat against the wall coefficient at ΔT = {scene.dT:g} K",
                 st.caption(scene, h=False))
    return fig
