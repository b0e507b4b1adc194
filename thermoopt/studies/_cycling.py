"""Cycling: force and heat of a compacted chain over heat-cool cycles of its hot wall, plastic against elastic."""
from __future__ import annotations

import numpy as np

from ..scene import Scene
from ..solve import solve
from . import _style as st
from ._base import Study, grid, load_scene

KEYS = ("chain.material", "model.contact")
#: Heat-cool cycles followed, and steps per leg (path entries between two path points of the scene).
CYCLES, STEPS = 3, 10
LAWS = {"thornton-ning": "plastic (Thornton-Ning)", "hertz": "elastic (Hertz)"}


def cycling(scene: Scene | str | None = None, quick: bool = False, quiet: bool = False) -> Study:
    """Force F (N) and heat Q (W) along CYCLES repetitions of the scene's load path, per material and law.

    problems/cycling.toml: SS304, Al and PTFE chains at 2 % strain between
    fixed walls, the hot wall cycled 300 -> 350 -> 300 K; its [sweep] names
    the materials and the contact laws. Each leg of the path is followed in
    STEPS entries (quick: 3, and 2 cycles). Columns: material, contact,
    step (path entry, 0 = the compacted start), cycle (step / entries per
    cycle), t_hot (K), force (N), heat (W), converged (0 after a contact loss,
    with force and heat NaN).
    """
    scene = load_scene("cycling", scene)
    axes = grid("cycling", scene, KEYS, quick, {"chain.material": 3, "model.contact": 2})
    cycles, steps = (2, 3) if quick else (CYCLES, STEPS)
    path = _refined(scene, cycles, steps)
    per_cycle = 2 * steps if len(scene.load_path) == 2 else steps * len(scene.load_path)
    rows, notes, points = [], [], 0
    for mat in axes["chain.material"]:
        for law in axes["model.contact"]:
            s = scene.replace({"chain.material": mat, "model.contact": law, "load.path": path})
            r = solve(s, on_failure="return")
            start = solve(s.replace({"load.path": []}))  # the compacted chain before the first cycle
            points += 2
            rows.append((mat, law, 0, 0.0, float(s.t_hot), float(start.force), float(start.heat), 1))
            for k, e in enumerate(r.path, start=1):
                ok = bool(e["converged"])
                rows.append((mat, law, k, k / per_cycle, float(e["t_hot"]),
                             float(e["force"]) if ok else float("nan"), float(e["heat"]) if ok else float("nan"),
                             int(ok)))
            notes.append(_note(mat, law, start, r.path, per_cycle, r))
    study = Study("cycling", ["material", "contact", "step", "cycle", "t_hot", "force", "heat", "converged"],
                  rows, None, scene, notes=notes, points=points)
    study.figure = _plot(study)
    return study


def _refined(scene: Scene, cycles: int, steps: int) -> list[dict]:
    """The scene's path repeated ``cycles`` times, each leg split into ``steps`` entries."""
    out = []
    state = {"strain": scene.strain, "t_cold": scene.t_cold, "t_hot": scene.t_hot}
    for _ in range(cycles):
        for entry in scene.load_path:
            new = dict(state, **entry)
            moved = [k for k in new if new[k] != state[k]]
            for j in range(1, steps + 1):
                out.append({k: state[k] + j / steps * (new[k] - state[k]) for k in moved} or dict(entry))
            state = new
    return out


def _note(mat, law, start, entries, per_cycle, r) -> str:
    name = LAWS.get(law, law)
    if not r.converged:
        k = next(i for i, e in enumerate(entries, start=1) if not e["converged"])
        return f"{mat}, {name}: contact lost at path entry {k} (cycle {k / per_cycle:.2f}): {r.message[:160]}"
    ends = [entries[i]["force"] for i in range(per_cycle - 1, len(entries), per_cycle)]
    peak = max(e["force"] for e in entries)
    return (f"{mat}, {name}: force {start.force:.4g} N at the start, {peak:.4g} N at the hottest, "
            f"{ends[0]:.4g} N after the first cycle ({ends[0] / start.force:.3f} of the start), "
            f"{ends[-1]:.4g} N after the last; heat at the hottest {max(e['heat'] for e in entries):.4g} W")


def _plot(study: Study):
    mats = list(dict.fromkeys(study.column("material")))
    law_col, mat_col = study.column("contact"), study.column("material")
    with st.style():
        fig, axes = _two_rows(len(mats))
        for j, mat in enumerate(mats):
            top, bottom = axes[0][j], axes[1][j]
            for law, style in (("thornton-ning", {"color": "C3", "linewidth": 1.8}),
                               ("hertz", {"color": "0.35", "linestyle": "--", "linewidth": 1.3})):
                sel = (mat_col == mat) & (law_col == law)
                if not sel.any():
                    continue
                x = study.column("cycle")[sel]
                top.plot(x, study.column("force")[sel], label=LAWS[law], **style)
                bottom.plot(x, study.column("heat")[sel], label=LAWS[law], **style)
                lost = study.column("converged")[sel] == 0
                if lost.any():
                    top.axvline(x[np.argmax(lost)], color=style["color"], linestyle=":", linewidth=1.0)
                    top.text(x[np.argmax(lost)], top.get_ylim()[1], " contact lost", fontsize=8, va="top",
                             color=style["color"])
            top.set_title(mat, fontsize=10)
            top.set_ylabel("force F (N)")
            bottom.set_ylabel("heat Q (W)")
            bottom.set_xlabel("heat-cool cycles")
            top.set_yscale("log")
            top.legend(fontsize=8)
        s = study.scene
        hot = max([s.t_hot] + [e.get("t_hot", s.t_hot) for e in s.load_path])
        st.title(fig, f"Heat-cool cycles: hot wall {s.t_hot:g} K -> {hot:g} K and back, ε = {s.strain:g}, fixed walls",
                 f"N = {s.n}, R = {s.radius[0] * 1e3:g} mm, T$_{{cold}}$ = {s.t_cold:g} K, "
                 "plastic (Thornton-Ning, p$_y$ = 1.6 Y) against elastic (Hertz) contacts")
    return fig


def _two_rows(ncols: int):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0 * ncols, 6.4), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False, sharex=True)
    return fig, axes
