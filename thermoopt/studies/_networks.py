"""Networks and polydispersity: whole packings of one material under one load, against the CMA.

The paper's closing question is how uneven contacts form heterogeneous force
and heat networks. ``networks`` solves SC, BCC and FCC lattices and a random
(Lubachevsky-Stillinger, spheropack) packing of the same spheres at the same
strain and dT; ``polydispersity`` shrinks the radii of an FCC lattice (and of
the random packing) by seeded spreads. Both report the wall stress, k_eff,
coordination and the spread of contact forces and heat flows, next to the CMA.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..cma import solve_cma
from ..errors import InvalidScene, NoEquilibrium
from ..packing.random import packing_fraction, random_packing
from ..packing.scene import PackingScene
from ..scene import Scene
from ..solve import solve
from . import _style as st
from ._base import Study, grid, load_scene

#: The random packing of ``networks``: spheres and seed. The packing solver is slow and often finds no load
#: path for larger random packings today (see docs/studies.md), hence a small one.
RANDOM_N, RANDOM_SEED = 60, 1
#: Radius spreads of the random packings of ``polydispersity`` (radii uniform in R (1 +- spread), mean R).
RANDOM_SPREADS = (0.0, 0.05, 0.1, 0.2)
#: phi Z of the simple cubic packing, which MODEL.md's CMA assumes (phi = pi/6, Z = 6).
PHI_Z_SC = math.pi

COLUMNS = ["packing", "spread", "N", "converged", "phi", "Z", "rattlers", "stress", "k_eff", "force_cv",
           "force_max", "heat_cv", "heat_max", "overlap", "stress_cma", "k_eff_cma", "stress_cma_phiz", "k_eff_cma_phiz",
           "saddle", "seconds", "message"]


def networks(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """SC, BCC, FCC and a random packing of one material at one strain and dT, against the CMA.

    problems/networks.toml: 1 mm SS304 spheres, periodic sides, eps = 0.02,
    T 300 -> 500 K, perfect walls; its [sweep] names the lattices; the random
    packing has RANDOM_N spheres (seed RANDOM_SEED; quick: 30) in a cube.
    Columns (one row per packing): packing, spread (radius spread, 0 here),
    N, converged (0: no equilibrium, reason in message), phi (packing
    fraction at t_ref), Z (mean closed contacts of solved spheres, walls
    included), rattlers, stress (sigma_zz on the hot wall, Pa), k_eff
    (W/(m K)), force_cv and force_max (std / mean and max / mean of the pair
    contact forces), heat_cv and heat_max (the same of the pair heat flows),
    overlap (mean pair overlap over the mean diameter: about the strain where
    the compression is affine),
    stress_cma and k_eff_cma (MODEL.md's CMA, phi Z of simple cubic, the
    scene's c_sigma), stress_cma_phiz and k_eff_cma_phiz (the same CMA with
    the packing's phi and Z: sigma scales as phi Z, k~ as sigma^(1/3)),
    saddle (1 if the stiffness has a negative eigenvalue), seconds (wall
    time of the solve).
    """
    scene = load_scene("networks", scene)
    axes = grid("networks", scene, ("packing.lattice",), quick, {"packing.lattice": 3})
    base = scene.without_sweep()
    if quick:
        base = base.replace({"packing.cells": [2, 2, 2]})
    solved: dict = {}  # packing -> its result, for the distributions of the figure
    rows = [_row(kind, 0.0, base.replace({"packing.lattice": kind}), solved) for kind in axes["packing.lattice"]]
    rows.append(_row("random", 0.0, _random_scene(base, 30 if quick else RANDOM_N, 0.0, RANDOM_SEED), solved))
    study = Study("networks", list(COLUMNS), rows, None, scene, points=len(rows))
    study.notes = [_note(study, i) for i in range(len(rows))]
    study.figure = _plot_networks(study, base, solved)
    return study


def polydispersity(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """FCC lattices with radii shrunk by seeded spreads, and random packings with spread radii.

    problems/polydispersity.toml: the networks scene with an FCC lattice,
    whose [sweep] names ``packing.radius_spread`` (each radius shrunk by a
    uniform fraction in [0, spread), sites kept: a perturbed FCC). Then
    random packings of RANDOM_N spheres with radii uniform in R (1 +- s) for
    s in RANDOM_SPREADS (seed RANDOM_SEED; quick: none). Columns as
    ``networks`` (spread: the radius spread of the row).
    """
    scene = load_scene("polydispersity", scene)
    axes = grid("polydispersity", scene, ("packing.radius_spread",), quick, {"packing.radius_spread": 3})
    base = scene.without_sweep()
    if quick:
        base = base.replace({"packing.cells": [2, 2, 2]})
    rows = [_row("fcc", float(s), base.replace({"packing.radius_spread": s})) for s in axes["packing.radius_spread"]]
    if not quick:
        rows += [_row("random", s, _random_scene(base, RANDOM_N, s, RANDOM_SEED)) for s in RANDOM_SPREADS]
    study = Study("polydispersity", list(COLUMNS), rows, None, scene, points=len(rows))
    study.notes = [_note(study, i) for i in range(len(rows))]
    study.figure = _plot_poly(study, base)
    return study


# ------------------------------------------------------------------ solves
def _random_scene(base: PackingScene, n: int, spread: float, seed: int):
    """A random packing of ``n`` spheres of the base scene's radius and material, with its load; or the
    InvalidScene/NoEquilibrium that stopped it (a row, never the study's end)."""
    spec = base.spec
    mat = base.packing.materials[0]
    try:
        p = random_packing(n, float(base.packing.radii.max()), spread=spread, seed=seed, material=mat,
                           sides=spec.get("sides", "periodic"))
    except (InvalidScene, NoEquilibrium) as exc:
        return exc
    load = {k: v for k, v in base.to_dict()["load"].items()}
    return PackingScene.from_packing(p, load, solve=base.to_dict().get("solve"), model=base.to_dict().get("model"),
                                     title=f"random packing, {n} spheres")


def _row(name: str, spread: float, scene, solved: dict | None = None) -> tuple:
    if isinstance(scene, Exception):
        return (name, spread, 0, 0) + (math.nan,) * 14 + (0, 0.0, str(scene).replace("\n", " "))
    t0 = time.perf_counter()
    r = solve(scene, on_failure="return")
    seconds = time.perf_counter() - t0
    phi = packing_fraction(scene.packing)
    cma_s, cma_k = _cma(scene)
    if not r.converged:
        return (name, spread, scene.n, 0, phi) + (math.nan,) * 9 + (cma_s, cma_k, math.nan, math.nan, 0, seconds,
                                                                     (r.message or "no equilibrium").replace("\n", " "))
    if solved is not None:
        solved[name] = r
    s = r.stats
    pair = np.asarray(r.contact_j) >= 0
    # how affine the compression is: an affinely compressed column overlaps by about strain * D per contact
    overlap = float(np.mean(np.asarray(r.overlap)[pair]) / (2 * scene.packing.radii.mean())) if pair.any() else 0.0
    Z = float(r.coordination)
    scale = phi * Z / PHI_Z_SC  # the CMA's moduli go as (phi Z)^(2/3), so its integrated stress as phi Z
    saddle = int(any("unstable equilibrium" in w for w in r.warnings))
    return (name, spread, scene.n, 1, phi, Z, len(r.rattlers), float(r.stress), float(r.k_eff), s["force_cv"],
            s["force_max_over_mean"], s["heat_cv"], s["heat_max_over_mean"], overlap, cma_s, cma_k, cma_s * scale,
            cma_k * scale ** (1 / 3), saddle, seconds, "")


def _cma(scene) -> tuple[float, float]:
    """(stress Pa, k_eff W/(m K)) of MODEL.md's CMA for the packing's material, strain and wall temperatures.

    The CMA is a closed form of a bar of simple cubic packing, independent of
    its length and of R: an equivalent chain of 10 spheres gives it.
    """
    m = scene.packing.materials[0]
    chain = Scene.from_dict({
        "chain": {"n": 10, "radius": float(scene.packing.radii.max()),
                  "material": {"E": m.E, "nu": m.nu, "k": m.k, "alpha": m.alpha}},
        "load": {"strain": scene.strain, "t_cold": scene.t_cold, "t_hot": scene.t_hot, "t_ref": scene.t_ref},
    })
    try:
        c = solve_cma(chain)
    except NoEquilibrium:
        return math.nan, math.nan
    return float(c.stress), float(c.k_eff)


def _note(study: Study, i: int) -> str:
    row = dict(zip(study.columns, study.rows[i]))
    what = f"{row['packing']}" + (f", spread {row['spread']:g}" if row["spread"] else "") + f" (N = {row['N']})"
    if not row["converged"]:
        return f"{what}: no equilibrium: {row['message'][:160]}"
    saddle = "; a saddle (negative stiffness eigenvalue), reported, not a stable packing" if row["saddle"] else ""
    return (f"{what}: Z = {row['Z']:.3g}, {row['rattlers']} rattlers, sigma_zz = {row['stress']:.4g} Pa "
            f"({row['stress'] / row['stress_cma']:.3g} of the CMA), k_eff = {row['k_eff']:.4g} W/m K "
            f"({row['k_eff'] / row['k_eff_cma']:.3g} of the CMA), force std/mean {row['force_cv']:.3g}, "
            f"max/mean {row['force_max']:.3g}, heat std/mean {row['heat_cv']:.3g}, mean pair overlap "
            f"{row['overlap']:.3g} D{saddle}")


# ------------------------------------------------------------------ figures
_COLOURS = {"sc": "#0077BB", "bcc": "#009988", "fcc": "#EE7733", "random": "#CC3311"}


def _caption(base) -> str:
    m = base.packing.materials[0].name
    return (f"{m}, R = {base.packing.radii.max() * 1e3:g} mm, ε = {base.strain:g}, "
            f"T {base.t_cold:g} → {base.t_hot:g} K, {base.packing.sides} sides, perfect walls unless set\n"
            "CMA: MODEL.md's (φZ of simple cubic) and with each packing's φ and Z")


def _plot_networks(study: Study, base, solved: dict):
    with st.style():
        fig = st.Figure(figsize=(11.0, 7.6), layout="constrained")
        ax = fig.subplots(2, 2)
        names = list(study.column("packing"))
        x = np.arange(len(names))
        for a, col, label in ((ax[0][0], "stress", "wall stress σ$_{zz}$ (MPa)"),
                              (ax[0][1], "k_eff", "k$_{eff}$ (W/m K)")):
            f = 1e-6 if col == "stress" else 1.0
            v = study.column(col) * f
            a.bar(x, np.nan_to_num(v), color=[_COLOURS.get(n, "0.5") for n in names], alpha=0.85, label="packing")
            a.plot(x, study.column(col + "_cma") * f, "k_", markersize=28, markeredgewidth=2.2,
                   label="CMA (φZ of simple cubic)")
            a.plot(x, study.column(col + "_cma_phiz") * f, "kD", markersize=6, fillstyle="none",
                   label="CMA with the packing's φ, Z")
            for xi, ok in zip(x, study.column("converged")):
                if not ok:
                    a.text(xi, 0, "no\nequilibrium", ha="center", va="bottom", fontsize=8)
            a.set_xticks(x, [f"{n}\nN = {int(N)}\nZ = {Z:.3g}" if np.isfinite(Z) else f"{n}\nN = {int(N)}"
                             for n, N, Z in zip(names, study.column("N"), study.column("Z"))])
            a.set_ylabel(label)
            a.legend(fontsize=8)
        _distributions(ax[1][0], ax[1][1], solved)
        st.title(fig, "Force and heat networks of SC, BCC, FCC and a random packing under one load", _caption(base))
    return fig


def _distributions(axf, axq, solved: dict) -> None:
    """Histograms of F/<F> and |Q|/<|Q|> over the pair contacts, one step line per solved packing."""
    for n, r in solved.items():
        pair = np.asarray(r.contact_j) >= 0
        for a, v in ((axf, np.asarray(r.contact_force)[pair]), (axq, np.abs(np.asarray(r.contact_heat))[pair])):
            v = v[v > 0]
            if len(v):
                a.hist(v / v.mean(), bins=30, range=(0, 4), density=True, histtype="step", linewidth=1.6,
                       color=_COLOURS.get(n, "0.5"), label=f"{n} ({len(v)} contacts)")
    for a, name in ((axf, "F"), (axq, "|Q|")):
        g = np.linspace(0, 4, 100)
        a.plot(g, np.exp(-g), color="0.5", linestyle=":", label="e$^{-x}$")
        a.set_yscale("log")
        a.set_xlabel(f"{name} / <{name}> over pair contacts")
        a.set_ylabel("probability density")
        a.legend(fontsize=8)


def _plot_poly(study: Study, base):
    with st.style():
        fig, ax = st.figure(3, height=4.0)
        fam = study.column("packing")
        spread = study.column("spread") * 100
        for name in dict.fromkeys(fam):
            sel = fam == name
            label = "perturbed FCC (radii shrunk by [0, s))" if name == "fcc" else "random (radii R (1 ± s))"
            ax[0].plot(spread[sel], study.column("k_eff")[sel] / study.column("k_eff_cma")[sel], "o-",
                       color=_COLOURS[name], label=label)
            ax[1].plot(spread[sel], study.column("stress")[sel] / study.column("stress_cma")[sel], "o-",
                       color=_COLOURS[name], label=label)
            ax[2].plot(spread[sel], study.column("force_cv")[sel], "o-", color=_COLOURS[name], label=f"{name}: force")
            ax[2].plot(spread[sel], study.column("heat_cv")[sel], "s--", color=_COLOURS[name], label=f"{name}: heat")
        ax[0].set_ylabel("k$_{eff}$ / k$_{eff,CMA}$")
        ax[1].set_ylabel("σ$_{zz}$ / σ$_{CMA}$")
        ax[2].set_ylabel("std / mean over pair contacts")
        for a in ax:
            a.set_xlabel("radius spread s (%)")
            a.legend(fontsize=8)
        for a, col in ((ax[0], "k_eff"), (ax[1], "stress")):
            for s_, z, v in zip(spread, study.column("Z"), study.column(col) / study.column(col + "_cma")):
                if np.isfinite(v):
                    a.annotate(f"Z {z:.3g}", (s_, v), fontsize=7, textcoords="offset points", xytext=(3, 3))
        failed = [f"{n} at s = {s_:g} %" for n, s_, ok in zip(fam, spread, study.column("converged")) if not ok]
        st.title(fig, "Polydispersity: how a radius spread changes k_eff, stress and the network spreads",
                 _caption(base) + ("; no equilibrium found for " + ", ".join(failed) if failed else ""))
    return fig
