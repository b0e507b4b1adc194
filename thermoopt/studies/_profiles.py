"""Figs. 6-8: non-dimensional displacement profiles, PMA against CMA.

u_nd = (u_m - u_1) / (u_N - u_1) is 0 at the fixed wall's particle and 1 at
the moving wall's; without a temperature gradient it is linear in the
particle index (the straight line (m - 1) / (N - 1)), and thermal expansion
bends it.
"""
from __future__ import annotations

import numpy as np

from ..scene import Scene
from . import _style as st
from ._base import Solver, Study, grid, load_scene, solve_grid


# ------------------------------------------------------------------ fig 6
def fig6(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """u_nd per particle for several materials (problems/fig6.toml: SS304, Al, PTFE at eps = 0.025, dT = 300 K).

    Columns: material, particle (1..N), X (m, reference centre), T_pma,
    T_cma (K), u_nd_pma, u_nd_cma.
    """
    scene = load_scene("fig6", scene)
    materials = grid("fig6", scene, ("chain.material",), quick, {"chain.material": 3})["chain.material"]
    rows = []
    with Solver("fig6", scene, len(materials), quiet) as s:
        for m in materials:
            p, c = s.pma({"chain.material": m}), s.cma({"chain.material": m})
            name = p.scene.material_names[0]
            rows += [(name, i + 1, float(c.X[i]), float(p.T[i]), float(c.T[i]), float(p.u_nd[i]), float(c.u_nd[i]))
                     for i in range(scene.n)]
    study = Study("fig6", ["material", "particle", "X", "T_pma", "T_cma", "u_nd_pma", "u_nd_cma"], rows, None,
                  scene, points=s.points)
    study.figure = _plot6(study)
    mats = study.column("material")
    for name in dict.fromkeys(mats):
        sel = mats == name
        d = np.abs(study.column("u_nd_pma")[sel] - study.column("u_nd_cma")[sel])
        study.notes.append(f"{name}: max |u_nd PMA - CMA| = {d.max():.4f}, PMA u_nd peaks at "
                           f"{study.column('u_nd_pma')[sel].max():.4f}")
    study.notes.append(s.validity_note())
    return study


def _linear(n: int) -> np.ndarray:
    return np.linspace(0.0, 1.0, n)


def _plot6(study: Study):
    scene = study.scene
    mats, m = study.column("material"), study.column("particle")
    with st.side_by_side() as (fig, ax, ax2):
        for name, sel, c in st.groups(mats, st.material_colour):
            lin = _linear(int(sel.sum()))
            for a, off in ((ax, 0.0), (ax2, lin)):
                a.plot(m[sel], study.column("u_nd_pma")[sel] - off, color=c, label=f"{name}, PMA", **st.PMA)
                a.plot(m[sel], study.column("u_nd_cma")[sel] - off, color=c, label=f"{name}, CMA", **st.CMA)
        ax.plot(m[mats == mats[0]], _linear(int((mats == mats[0]).sum())), **st.LIMIT, label="no gradient (linear)")
        ax.set_ylabel("non-dimensional displacement u$_{nd}$")
        ax2.axhline(0.0, **st.LIMIT)
        ax2.set_ylabel("u$_{nd}$ − (m − 1)/(N − 1)  (departure from linear)")
        for a in (ax, ax2):
            a.set_xlabel("particle m (1: fixed cold wall, N: moving hot wall)")
            a.set_xticks(range(1, scene.n + 1) if scene.n <= 20 else a.get_xticks())
        ax.legend(loc="upper left", fontsize=8.5, ncol=1)
        st.title(fig, "Fig. 6: displacement profile per material",
                 st.caption(scene, strain=True, dT=True, material=False))
    return fig


# ------------------------------------------------------------------ fig 7
def fig7(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """u_nd against the initial position X for several strains, at two wall coefficients.

    problems/fig7.toml: strains 1, 2, 5, 10 %, h_w = 1 and 1e7 W/(m^2 K),
    dT = 300 K. The CMA's profile does not depend on h_w (no wall
    resistance); near-insulating walls make the PMA's temperature uniform and
    its profile linear. Columns: h_wall, strain, particle, X (m), u_nd_pma,
    u_nd_cma.
    """
    scene = load_scene("fig7", scene)
    strains, hs, res, s = solve_grid("fig7", scene, ("load.strain", "load.h_wall"), quick,
                                     {"load.strain": 2, "load.h_wall": 2}, quiet)
    rows = [(float(h), float(eps), i + 1, float(c.X[i]), float(p.u_nd[i]), float(c.u_nd[i]))
            for h in hs for eps in strains for p, c in [res[(eps, h)]] for i in range(scene.n)]
    study = Study("fig7", ["h_wall", "strain", "particle", "X", "u_nd_pma", "u_nd_cma"], rows, None, scene,
                  points=s.points)
    study.figure = _plot7(study)
    for h in hs:
        sel = study.column("h_wall") == h
        lin = np.abs(study.column("u_nd_pma")[sel] - np.tile(_linear(scene.n), int(sel.sum()) // scene.n))
        study.notes.append(f"h_w = {h:g}: PMA profiles depart from linear by at most {lin.max():.2e}")
    study.notes.append(s.validity_note())
    return study


def _plot7(study: Study):
    scene = study.scene
    H, E, X = study.column("h_wall"), study.column("strain"), study.column("X") * 1e3
    hs = list(dict.fromkeys(H))
    lin = (X - X.min()) / (X.max() - X.min())  # the profile without a temperature gradient
    with st.style():
        fig = st.Figure(figsize=(5.4 * len(hs) + 0.4, 7.6), dpi=100, layout="constrained")
        grid_axes = fig.subplots(2, len(hs), squeeze=False, sharex=True, height_ratios=[3, 2])
        for col, h in enumerate(hs):
            top, bottom = grid_axes[0][col], grid_axes[1][col]
            for eps in dict.fromkeys(E):
                sel = (H == h) & (E == eps)
                c = st.strain_colour(eps)
                for ax, off in ((top, 0.0), (bottom, lin[sel])):
                    ax.plot(X[sel], study.column("u_nd_pma")[sel] - off, color=c, label=f"PMA, ε = {st.pct(eps)}",
                            **st.PMA)
                    ax.plot(X[sel], study.column("u_nd_cma")[sel] - off, color=c, **dict(st.CMA, linewidth=1.2))
            top.plot([], [], color="0.45", **st.CMA, label="CMA (the same for any h$_w$)")
            top.set_title(f"h$_w$ = {st.h_text(h)} W/m²K", fontsize=10)
            top.set_ylabel("non-dimensional displacement u$_{nd}$")
            bottom.axhline(0.0, **st.LIMIT)
            bottom.set_ylabel("u$_{nd}$ − linear profile")
            bottom.set_xlabel("initial position X (mm), cold wall at 0")
        grid_axes[0][0].legend(loc="upper left", fontsize=8.5)
        st.title(fig, "Fig. 7: displacement profile against initial position, per strain",
                 st.caption(scene, dT=True, h=False))
    return fig


# ------------------------------------------------------------------ fig 8
def fig8(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """max over particles of |u_nd PMA - u_nd CMA| over strain x dT.

    problems/fig8.toml: strain 0.5-5 % x dT = 0-1000 K. Columns: strain,
    dT (K), max_diff_u_nd, particle (where the maximum is), max_diff_u (m,
    the largest |u_PMA - u_CMA|).
    """
    scene = load_scene("fig8", scene)
    strains, hots, res, s = solve_grid("fig8", scene, ("load.strain", "load.t_hot"), quick,
                                       {"load.strain": 3, "load.t_hot": 3}, quiet)
    rows = [(float(e), float(t - scene.t_cold), *_largest_difference(*res[(e, t)])) for e in strains for t in hots]
    study = Study("fig8", ["strain", "dT", "max_diff_u_nd", "particle", "max_diff_u"], rows, None, scene,
                  points=s.points)
    study.figure = _plot8(study)
    d = study.column("max_diff_u_nd")
    i = int(np.argmax(d))
    study.notes.append(f"largest difference {d[i]:.4f} at strain {rows[i][0]:g}, dT = {rows[i][1]:g} K "
                       f"(particle {rows[i][3]})")
    study.notes.append(s.validity_note())
    return study


def _largest_difference(p, c) -> tuple[float, int, float]:
    """(max |u_nd PMA - u_nd CMA|, the particle (1-based) where it is, max |u PMA - u CMA| (m))."""
    d = np.abs(p.u_nd - c.u_nd)
    j = int(np.argmax(d))
    return float(d[j]), j + 1, float(np.max(np.abs(p.u - c.u)))


def _plot8(study: Study):
    scene = study.scene
    eps, dT, d = study.column("strain"), study.column("dT"), study.column("max_diff_u_nd")
    strains, dTs = np.unique(eps), np.unique(dT)
    D = d.reshape(len(strains), len(dTs))
    with st.side_by_side() as (fig, ax, ax2):
        for j, t in enumerate(dTs):
            if t in st.dT_levels(dTs):
                ax.plot(strains * 100, D[:, j], color=st.dT_colour(t), label=f"ΔT = {t:g} K",
                        **st.pma(len(strains), markersize=3.5))
        ax.legend(loc="upper right", fontsize=8.5, ncol=2)
        ax.set_xlabel("compaction strain ε (%)")
        ax.set_ylabel("max$_m$ |u$_{nd}^{PMA}$ − u$_{nd}^{CMA}$|")
        ax.set_title("against strain, one curve per ΔT", fontsize=10)
        ax.set_ylim(bottom=0)
        if len(strains) > 1 and len(dTs) > 1:
            cs = ax2.contourf(strains * 100, dTs, D.T, levels=12, cmap="Greys")
            ax2.contour(strains * 100, dTs, D.T, levels=cs.levels, colors="k", linewidths=0.3, alpha=0.6)
            cb = fig.colorbar(cs, ax=ax2, pad=0.01)
            cb.set_label("max$_m$ |Δu$_{nd}$|")
        ax2.set_xlabel("compaction strain ε (%)")
        ax2.set_ylabel("ΔT = T$_{hot}$ − T$_{cold}$ (K)")
        ax2.set_title("map", fontsize=10)
        ax2.grid(False)
        st.title(fig, "Fig. 8: largest difference between PMA and CMA displacement profiles", st.caption(scene))
    return fig
