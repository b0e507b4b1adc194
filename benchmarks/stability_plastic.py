"""Stability maps of plastic chains along heat-cool paths: solved / ContactLost / failed over strain x dT.

For every family (material, N, constant or tabulated properties) and every
grid point, the Thornton-Ning scene is loaded from its reference state to
(strain, t_cold = t_hot = t_ref = 300 K), heated to t_hot = 300 K + dT and
cooled back to 300 K (``load.path = [{t_hot = 300 + dT}, {t_hot = 300}]``)
by ``thermoopt.solve`` with the default strategy, in a worker process under a
time limit (``stability.Pool``). Classes:

- solved: every path entry converged (each state verified by the engine);
- ContactLost: the chain comes loose on the way (heating at fixed strain
  flattens the contacts plastically; cooling back, the set chain no longer
  fills the gap), recorded with the last t_hot solved;
- failed: any other error (ConvergenceError, a crash) or the time limit.

A solved cycle keeps less force than it had when hot (the plastic set): the
maps print F after the cycle over F at the hot state in each solved cell and
the last t_hot solved in each ContactLost cell. There is no reference
solution here (the independent march of tests/test_paths.py checks the path
follower on chosen paths); the map measures whether each point ends in an
answer or in a clear ContactLost, and what it costs.
"""
from __future__ import annotations

import math
import statistics
import time
from collections import Counter

import numpy as np

from .common import Config, Context, Section, md_table
from .stability import Pool

SOLVED, LOST, FAILED = range(3)
LABELS = ["solved", "ContactLost", "failed"]
COLOURS = ["#2ca02c", "#9ecae1", "#ff7f0e"]
T0 = 300.0  # K: t_cold, t_ref and the start and end of every cycle
H_WALL = 1e6  # W/(m^2 K)


def families(cfg: Config) -> list[dict]:
    """The maps: material, N, properties ("constant" or "temperature": the library's handbook tables),
    and the largest dT (K; PTFE is kept below ~550 K, where it is still a solid)."""
    if cfg.quick:
        return [dict(material="SS304", n=3, properties="constant", dT_max=400.0),
                dict(material="SS304", n=3, properties="temperature", dT_max=400.0)]
    return [dict(material="SS304", n=10, properties="constant", dT_max=500.0),
            dict(material="Al", n=10, properties="constant", dT_max=500.0),
            dict(material="PTFE", n=10, properties="constant", dT_max=250.0),
            dict(material="SS304", n=1000, properties="constant", dT_max=500.0),
            dict(material="SS304", n=10, properties="temperature", dT_max=500.0)]


def grid(cfg: Config, fam: dict) -> tuple[np.ndarray, np.ndarray]:
    """(strains, dTs): strain log-spaced 1e-3 .. 0.1 (every library material past yield), dT 0 .. dT_max."""
    ns, nd = (2, 2) if cfg.quick else (6, 6)
    return np.logspace(-3, -1, ns), np.linspace(0.0, fam["dT_max"], nd)


def cycle_scene(fam: dict, strain: float, dT: float):
    """The Thornton-Ning scene of one grid point: loaded at 300 K, heated by dT, cooled back."""
    import thermoopt

    return thermoopt.Scene.from_dict({
        "title": f"{fam['material']} N={fam['n']} eps={strain:g} heat-cool dT={dT:g} K",
        "chain": {"n": int(fam["n"]), "radius": 1e-3, "material": fam["material"]},
        "load": {"strain": float(strain), "t_cold": T0, "t_hot": T0, "t_ref": T0, "h_wall": H_WALL,
                 "path": [{"t_hot": T0 + float(dT)}, {"t_hot": T0}]},
        "model": {"contact": "thornton-ning", "properties": fam["properties"]}})


def classify(task: dict) -> tuple[int, dict]:
    """Solve one cycle (in a worker) and classify it: (class, {what the cell shows, the message})."""
    import thermoopt
    from thermoopt import ContactLost

    try:
        r = thermoopt.solve(cycle_scene(task["family"], task["strain"], task["dT"]), on_failure="return")
    except Exception as exc:  # a crash is a failure, recorded with its type
        return FAILED, {"message": f"{type(exc).__name__}: {str(exc)[:160]}"}
    if r.converged:
        hot = r.path[0]["force"]
        return SOLVED, {"ratio": float(r.force / hot) if hot > 0 else math.nan, "message": ""}
    last = None if r.params is None else float(r.params["t_hot"])
    cls = LOST if isinstance(r.error, ContactLost) else FAILED
    return cls, {"t_hot": last, "message": str(r.error)[:160]}


def run(cfg: Config, ctx: Context) -> Section:
    t_start = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from thermoopt.io import atomic_savefig

    pool = Pool(cfg.jobs, work=classify)
    pool.timeout_class = FAILED
    maps, images = [], []
    try:
        for fam in families(cfg):
            strains, dTs = grid(cfg, fam)
            timeout = 20.0 if cfg.quick else 60.0
            points = [(i, j, float(d), float(e)) for i, d in enumerate(dTs) for j, e in enumerate(strains)]
            t_fam = time.perf_counter()
            answers = pool.map([{"family": fam, "strain": e, "dT": d} for _, _, d, e in points], timeout)
            codes = np.zeros((len(dTs), len(strains)), int)
            cells, seconds, notes = {}, [], []
            for (i, j, d, e), (cls, detail, dt) in zip(points, answers):
                detail = detail if isinstance(detail, dict) else {"message": str(detail)}
                codes[i, j] = cls
                cells[(i, j)] = detail
                seconds.append(dt)
                if cls == FAILED:
                    notes.append(f"strain {e:.3g}, dT {d:g} K: {detail['message']}")
            out = dict(fam, strains=strains.tolist(), dTs=dTs.tolist(), codes=codes, cells=cells, seconds=seconds,
                       notes=notes)
            cfg.log(f"  plastic stability {label(fam)}: {time.perf_counter() - t_fam:.1f} s")
            maps.append(out)
            images.append(_plot(cfg, out, plt, atomic_savefig))
    finally:
        pool.close()
    md, data = _summary(maps, images)
    return Section("Stability maps of plastic chains along heat-cool paths", md, images=images, data=data,
                   seconds=time.perf_counter() - t_start)


def label(f: dict) -> str:
    return f"{f['material']} N={f['n']}" + (" tables" if f["properties"] == "temperature" else "")


def _plot(cfg: Config, fam: dict, plt, atomic_savefig):
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    e, d, codes = np.array(fam["strains"]), np.array(fam["dTs"]), fam["codes"]
    le = np.log10(e)
    half = lambda v: np.concatenate(([v[0] - (v[1] - v[0]) / 2], (v[:-1] + v[1:]) / 2, [v[-1] + (v[-1] - v[-2]) / 2]))
    fig, ax = plt.subplots(figsize=(5.6, 3.6))
    cmap = ListedColormap(COLOURS)
    ax.pcolormesh(half(le), half(d), codes, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, 3.5), cmap.N),
                  edgecolors="white", linewidth=0.5)
    for (i, j), c in fam["cells"].items():
        if codes[i, j] == SOLVED and math.isfinite(c.get("ratio", math.nan)):
            text = f"{c['ratio']:.2f}"
        elif codes[i, j] == LOST and c.get("t_hot") is not None:
            text = f"{c['t_hot']:.0f} K"
        else:
            text = ""
        ax.text(le[j], d[i], text, ha="center", va="center", fontsize=6)
    decades = np.arange(math.ceil(le[0]), math.floor(le[-1]) + 1)
    ax.set_xticks(decades, [f"1e{k:d}" for k in decades])
    ax.set_xlabel("strain", fontsize=8)
    ax.set_ylabel("dT of the cycle (K)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(f"Thornton-Ning {label(fam)}: 300 K -> 300 K + dT -> 300 K (h_wall = {H_WALL:g})\n"
                 "cells: F after / F hot (solved), last t_hot solved (ContactLost)", fontsize=8)
    fig.legend(handles=[Patch(color=COLOURS[k], label=LABELS[k]) for k in range(3)], loc="lower center", ncol=3,
               fontsize=7, frameon=False)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.22, top=0.86)
    path = cfg.image(f"stability_plastic_{fam['material']}_N{fam['n']}_{fam['properties']}")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def _summary(maps: list[dict], images: list) -> tuple[str, dict]:
    rows, data = [], {"families": []}
    for f in maps:
        counts = Counter(f["codes"].ravel().tolist())
        ratios = [c["ratio"] for (i, j), c in f["cells"].items()
                  if f["codes"][i, j] == SOLVED and f["dTs"][i] > 0 and math.isfinite(c.get("ratio", math.nan))]
        sec = f["seconds"]
        rows.append([label(f), f"{len(f['strains'])} x {len(f['dTs'])}", counts[SOLVED], counts[LOST], counts[FAILED],
                     f"{min(ratios):.3g} .. {max(ratios):.3g}" if ratios else "–",
                     f"{statistics.median(sec):.2f}", f"{max(sec):.2f}"])
        data["families"].append({"family": label(f), "solved": counts[SOLVED], "contact_lost": counts[LOST],
                                 "failed": counts[FAILED], "median_s": statistics.median(sec), "max_s": max(sec)})
    failed = [f"- {label(f)}, {note}" for f in maps for note in f["notes"]]
    fams = ", ".join(label(f) for f in maps)
    md = ("Each point: `thermoopt.solve` of a Thornton-Ning chain (R = 1 mm, h_wall = 1e6 W/(m^2 K), t_ref = "
          "t_cold = 300 K) loaded to the strain at 300 K, heated to t_hot = 300 K + dT and cooled back to 300 K "
          "(`load.path`), in a worker process with a time limit; strain log-spaced 1e-3 .. 0.1 (past yield for "
          f"every library material), dT from 0 to the family's largest. Families: {fams} ('tables': "
          "`[model] properties = \"temperature\"`, the library's handbook tables of SS304). *Solved*: every path "
          "entry converged and verified; *ContactLost*: the chain comes loose on the way back (the plastic set "
          "no longer fills the gap), a one-line error naming the entry, the load and the contact; *failed*: "
          "anything else, or the time limit. 'F after / F hot' is the force left after the cycle over the force "
          "at the hot state, over the solved points with dT > 0. Times are per point in a worker (two share the "
          "run).\n\n"
          + md_table(["family", "grid (strain x dT)", "solved", "ContactLost", "failed", "F after / F hot",
                      "median s", "max s"], rows)
          + ("\n\nFailures:\n\n" + "\n".join(failed) if failed else "\n\nNo point failed: every cycle ends solved "
             "or in a ContactLost.")
          + "\n\n" + "\n".join(f"![{p.stem}](img/{p.name})" for p in images))
    return md, data
