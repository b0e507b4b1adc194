"""Figs. 3 and 4: PMA / CMA ratios of force and of heat over strain x temperature difference."""
from __future__ import annotations

import numpy as np
from matplotlib.colors import Normalize, TwoSlopeNorm

from ..cma import C_SIGMA
from ..scene import Scene
from . import _style as st
from ._base import Study, load_scene, solve_grid

KEYS = ("load.strain", "load.t_hot")  # along strain, back and forth, one dT after another


def _grid_rows(name: str, scene: Scene, quick: bool, quiet: bool):
    strains, hots, out, s = solve_grid(name, scene, KEYS, quick, {"load.strain": 4, "load.t_hot": 3}, quiet)
    return strains, hots, out, s.points, s.validity_note()


def fig3(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """F_PMA / F_CMA over strain x dT.

    Grid: the scene's [sweep] over ``load.strain`` and ``load.t_hot``
    (problems/fig3.toml: 0.5-10 % x dT = 0-1000 K). Columns: strain, dT (K),
    force_pma (N), force_cma (N), force_ratio. At dT = 0 the ratio is the
    constant 1 / (6 c_sigma (3/5)^(3/2)) for any strain.
    """
    scene = load_scene("fig3", scene)
    strains, hots, res, points, validity = _grid_rows("fig3", scene, quick, quiet)
    rows = [(float(e), float(t - scene.t_cold), p.force, c.force, p.force / c.force)
            for e in strains for t in hots for p, c in [res[(e, t)]]]
    study = Study("fig3", ["strain", "dT", "force_pma", "force_cma", "force_ratio"], rows, None, scene,
                  points=points)
    c = C_SIGMA.get(scene.cma_options["c_sigma"])
    const = 1 / (6 * c * 0.6**1.5)
    study.figure = _plot(study, "force_ratio", "F$_{PMA}$ / F$_{CMA}$", "Fig. 3: force ratio PMA / CMA",
                         const_at_zero=const)
    r = study.column("force_ratio")
    study.notes.append(f"F_PMA/F_CMA ranges {r.min():.3f} to {r.max():.3f}; at dT = 0 the constant {const:.4f}")
    study.notes.append(validity)
    return study


def fig4(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """Q_PMA / Q_CMA over strain x dT.

    The ratio is that of the effective conductivities (same L, area and dT),
    so it is defined at dT = 0 too. Columns: strain, dT (K), heat_pma (W),
    heat_cma (W), k_eff_pma, k_eff_cma (W/(m K)), heat_ratio.
    """
    scene = load_scene("fig4", scene)
    strains, hots, res, points, validity = _grid_rows("fig4", scene, quick, quiet)
    rows = [(float(e), float(t - scene.t_cold), p.heat, c.heat, p.k_eff, c.k_eff, p.k_eff / c.k_eff)
            for e in strains for t in hots for p, c in [res[(e, t)]]]
    study = Study("fig4", ["strain", "dT", "heat_pma", "heat_cma", "k_eff_pma", "k_eff_cma", "heat_ratio"],
                  rows, None, scene, points=points)
    study.figure = _plot(study, "heat_ratio", "Q$_{PMA}$ / Q$_{CMA}$", "Fig. 4: heat ratio PMA / CMA")
    r = study.column("heat_ratio")
    study.notes.append(f"Q_PMA/Q_CMA ranges {r.min():.3f} to {r.max():.3f}")
    study.notes.append(validity)
    return study


def _plot(study: Study, col: str, label: str, heading: str, const_at_zero: float | None = None):
    scene = study.scene
    eps, dT, r = study.column("strain"), study.column("dT"), study.column(col)
    strains, dTs = np.unique(eps), np.unique(dT)
    R = r.reshape(len(strains), len(dTs))  # rows are strain-major
    with st.side_by_side() as (fig, ax, ax2):
        for j, d in enumerate(dTs):
            if d in st.dT_levels(dTs):
                ax.plot(strains * 100, R[:, j], color=st.dT_colour(d), label=f"ΔT = {d:g} K",
                        **st.pma(len(strains), markersize=3.5))
        ax.axhline(1.0, **st.LIMIT)
        ax.text(strains[-1] * 100, 1.0, "PMA = CMA ", ha="right", va="top", fontsize=8.5, color="0.35")
        if const_at_zero is not None and 0.0 in dTs:
            ax.annotate(f"ΔT = 0: {const_at_zero:.4f} for every ε", xy=(strains[-1] * 100, const_at_zero),
                        xytext=(0, 4), textcoords="offset points", fontsize=8.5, ha="right", va="bottom")
            lo, hi = ax.get_ylim()
            ax.set_ylim(lo, hi + 0.06 * (hi - lo))
        ax.set_xlabel("compaction strain ε (%)")
        ax.set_ylabel(label)
        ax.set_title("PMA / CMA against strain, one curve per ΔT", fontsize=10)
        ax.legend(loc="best", fontsize=8.5, ncol=2)
        if len(strains) > 1 and len(dTs) > 1:
            cs = ax2.contourf(strains * 100, dTs, R.T, levels=14, cmap="RdBu_r",
                              norm=_centred(R))
            ax2.contour(strains * 100, dTs, R.T, levels=cs.levels, colors="k", linewidths=0.3, alpha=0.5)
            if R.min() < 1 < R.max():
                one = ax2.contour(strains * 100, dTs, R.T, levels=[1.0], colors="k", linewidths=1.8)
                ax2.clabel(one, fmt={1.0: "PMA = CMA"}, fontsize=8.5)
            cb = fig.colorbar(cs, ax=ax2, pad=0.01)
            cb.set_label(label)
        ax2.set_xlabel("compaction strain ε (%)")
        ax2.set_ylabel("ΔT = T$_{hot}$ − T$_{cold}$ (K)")
        ax2.set_title("map (red: PMA above CMA)", fontsize=10)
        ax2.grid(False)
        st.title(fig, heading, st.caption(scene))
    return fig


def _centred(R):
    """A colour norm with 1 (PMA = CMA) at the centre of the diverging map."""
    lo, hi = float(np.min(R)), float(np.max(R))
    if lo < 1 < hi:
        return TwoSlopeNorm(vcenter=1.0, vmin=lo, vmax=hi)
    return Normalize(lo, hi)
