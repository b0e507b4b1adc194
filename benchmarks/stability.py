"""Stability maps: which answer each method gives over a grid of strain x thermal gradient.

For every family (material x wall coefficient x N, heated or cooled) and every
grid point, each method is run twice:

- ``cold``: from the uniform cold state with continuation off
  (``thermoopt.methods.run`` with ``start="cold"``, ``continuation="none"``);
  the raw answer is classified here by its overlaps, its residual and the
  reference. Cold-start Newton is the plain Newton a user would write.
- ``default``: ``thermoopt.solve(scene, method=m)`` with the default strategy
  (expansion start, continuation auto).

Classes: the true equilibrium (verified and within 1e-6 of the reference);
a correct ContactLost (the reference finds no closed chain either); the false
root (a state with an open contact, or a failure that names one); no
convergence; a false ContactLost (an equilibrium exists); another state
(verified, but not the reference's equilibrium). The truth is
``benchmarks.reference.equilibria``, a bracketed double-precision shooting
written independently of the engine.

Each point runs in a worker process (``--jobs`` of them) with a time limit,
so a method that stalls is recorded as "no convergence (timeout)" and cannot
hold up the run.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections import Counter

import numpy as np

from .common import METHODS, Config, Context, Section, md_table, scene
from .reference import ChainData, equilibria

TRUE, NOEQ, FALSE_ROOT, NOCONV, FALSE_LOST, OTHER = range(6)
LABELS = ["true equilibrium", "correct ContactLost", "false root", "no convergence", "false ContactLost",
          "other state"]
COLOURS = ["#2ca02c", "#9ecae1", "#d62728", "#ff7f0e", "#9467bd", "#000000"]
SUCCESS = (TRUE, NOEQ)
MODES = ("cold", "default")
MATERIALS = ("SS304", "Al", "PTFE")
WALLS = (1.0, 1e7)
#: agreement with the reference that counts as "the true equilibrium"
AGREE = 1e-6


#: Wall temperatures of a family: "heated" has t_cold = t_ref = 300 K and t_hot = 300 K + dT (every
#: radius grows, so an equilibrium always exists); "cooled" has t_hot = t_ref = 1300 K and
#: t_cold = 1300 K - dT, where contraction opens the chain at small strain (ContactLost is right there).
T_BASE = {"heated": 300.0, "cooled": 1300.0}


def methods_for(n: int) -> tuple[str, ...]:
    """thermoopt's methods, plus reduced (the O(N) path auto takes on long chains)."""
    return METHODS + ("reduced",)


def grid(cfg: Config, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(strains, dTs): log-spaced strain 1e-4 .. 0.3, thermal gradient 0 .. 1000 K."""
    if cfg.quick:
        ns, nd = 2, 2
    else:
        ns, nd = (8, 7) if n <= 100 else (6, 5)
    return np.logspace(-4, math.log10(0.3), ns), np.linspace(0.0, 1000.0, nd)


def families(cfg: Config) -> list[dict]:
    """The maps: (material, h_wall, N, heated/cooled)."""
    if cfg.quick:
        return [dict(material="SS304", h=1e7, n=10, kind="heated"), dict(material="PTFE", h=1.0, n=10, kind="heated"),
                dict(material="PTFE", h=1e7, n=10, kind="cooled")]
    out = [dict(material=m, h=h, n=n, kind="heated") for n in (10, 1000) for m in MATERIALS for h in WALLS]
    return out + [dict(material=m, h=1e7, n=10, kind="cooled") for m in MATERIALS]


def family_scene(fam: dict, strain: float, dT: float):
    """The scene of one grid point of a family."""
    base = T_BASE[fam["kind"]]
    t_cold = base if fam["kind"] == "heated" else base - dT
    return scene(fam["n"], fam["material"], strain, dT, fam["h"], t_cold=t_cold, t_ref=base)


# ------------------------------------------------------------------ classification (in the worker)
def _agrees(F, Q, truth) -> bool:
    return (abs(F - truth["F"]) <= AGREE * truth["F"]
            and abs(Q - truth["Q"]) <= AGREE * (abs(truth["Q"]) + truth["G"] * 1.0))


def classify_state(w, T, P, tol, truth) -> tuple[int, str]:
    """Class of a returned state (w, T), checked here: overlaps, residual, and the reference.

    The residual verdict is the engine's verifier (``verify.check``: tol, or
    the double-precision floor of the chain); the overlaps and the comparison
    with the reference are made here.
    """
    from thermoopt import chain, verify

    w, T = np.asarray(w, float), np.asarray(T, float)
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(T))):
        return NOCONV, "NaN in the state"
    c = chain.contact_state(w, T, P)
    n_open = int(np.sum(c["gamma"] <= 0))
    res = chain.residual_norm(w, T, P)
    if n_open:
        # every residual vanishes on the open chain: a small one there is the false root
        return (FALSE_ROOT if res <= max(tol, 1e-8) else NOCONV), f"{n_open} open contacts, residual {res:.2g}"
    v = verify.check(w, T, P, tol)
    if not v.ok:
        return NOCONV, v.reason[:100]
    q = chain.chain_quantities(w, T, P, c)
    if not truth["exists"]:
        return OTHER, "a closed state where the reference finds none"
    if _agrees(float(q["force"]), float(q["heat"]), truth):
        return TRUE, ""
    return OTHER, f"F = {float(q['force']):.6g} (reference {truth['F']:.6g})"


def classify_error(exc, truth) -> tuple[int, str]:
    from thermoopt import ContactLost, NoEquilibrium

    msg = str(exc)
    if isinstance(exc, ContactLost):
        return (FALSE_LOST if truth["exists"] else NOEQ), msg[:100]
    if isinstance(exc, NoEquilibrium) and ("open" in msg or "false root" in msg):
        return FALSE_ROOT, msg[:100]
    return NOCONV, f"{type(exc).__name__}: {msg[:100]}"


def classify(task: dict) -> tuple[int, str]:
    """Run one (scene, method, mode) and classify the answer."""
    import thermoopt
    from thermoopt import NoEquilibrium, chain, methods

    sc = family_scene(task["family"], task["strain"], task["dT"])
    m, truth = task["method"], task["truth"]
    try:
        if task["mode"] == "cold":
            P = chain.parameters(sc, chain.scales_for(sc))
            opts = dict(sc.solve_options, method=m, start="cold", continuation="none")
            try:
                a = methods.run(m, sc, P, opts)
            except NoEquilibrium as exc:
                return classify_error(exc, truth)
            return classify_state(a.w, a.T, P, opts["tol"], truth)
        r = thermoopt.solve(sc, method=m, on_failure="return")
        if not r.converged:
            return classify_error(r.error, truth)
        w, T = r.state
        return classify_state(w, T, r.params, sc.solve_options["tol"], truth)
    except Exception as exc:  # a crash inside a method is a failure to converge, recorded with its type
        return NOCONV, f"{type(exc).__name__}: {str(exc)[:100]}"


def _serve(conn, work=None) -> None:
    """A worker: ``work(task) -> (class, detail)`` (default ``classify``) on every task it receives."""
    work = classify if work is None else work
    # the native solvers print warnings on the C streams; keep the benchmark log readable
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    while True:
        task = conn.recv()
        if task is None:
            return
        t0 = time.perf_counter()
        out = work(task)
        conn.send((*out, time.perf_counter() - t0))


class Pool:
    """Forked worker processes that classify points (``work``, default ``classify``), each under a time limit.

    A worker that overruns (or dies) is killed, by its own handle, and replaced;
    its point is recorded as no convergence. Workers forked after earlier
    sections inherit the CasADi structures those built.
    """

    def __init__(self, jobs: int, work=None):
        self._ctx = multiprocessing.get_context("fork")
        self._work = work  # a module-level function task -> (class, detail); default classify
        self.timeout_class = NOCONV  # the class of a point whose worker overran or died
        self.workers = [self._spawn() for _ in range(max(1, jobs))]

    def _spawn(self):
        conn, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_serve, args=(child, self._work), daemon=True)
        proc.start()
        child.close()
        return {"conn": conn, "proc": proc, "task": None, "t0": 0.0}

    def _replace(self, i):
        w = self.workers[i]
        w["proc"].kill()
        w["proc"].join()
        w["conn"].close()
        self.workers[i] = self._spawn()

    def map(self, tasks: list, timeout: float) -> list:
        """(class, detail, seconds) of every task, in order."""
        from multiprocessing.connection import wait

        results = [None] * len(tasks)
        todo = list(range(len(tasks)))[::-1]
        while todo or any(w["task"] is not None for w in self.workers):
            for w in self.workers:
                if w["task"] is None and todo:
                    k = todo.pop()
                    w["task"], w["t0"] = k, time.perf_counter()
                    w["conn"].send(tasks[k])
            busy = [w["conn"] for w in self.workers if w["task"] is not None]
            ready = wait(busy, timeout=0.05)
            now = time.perf_counter()
            for i, w in enumerate(self.workers):
                if w["task"] is None:
                    continue
                k = w["task"]
                if w["conn"] in ready:
                    try:
                        results[k] = w["conn"].recv()
                        w["task"] = None
                        continue
                    except EOFError:
                        pass  # the worker died: fall through and replace it
                elif now - w["t0"] <= timeout and w["proc"].is_alive():
                    continue
                results[k] = (self.timeout_class, f"timeout (> {timeout:g} s) or crash", now - w["t0"])
                self._replace(i)
        return results

    def close(self):
        for w in self.workers:
            try:
                w["conn"].send(None)
            except OSError:
                pass
        for w in self.workers:
            w["proc"].join(5)
            if w["proc"].is_alive():
                w["proc"].kill()
                w["proc"].join()


# ------------------------------------------------------------------ the maps
def truth_for(fam: dict, strains, dTs) -> dict:
    datas = [ChainData.from_scene(family_scene(fam, float(e), float(d))) for d in dTs for e in strains]
    eq = equilibria(datas)
    out = {}
    i = 0
    for d in dTs:
        for e in strains:
            out[(float(e), float(d))] = {"exists": bool(eq.exists[i]), "F": float(eq.force[i]),
                                         "Q": float(eq.heat[i]), "G": float(eq.conductance[i])}
            i += 1
    return out


def run(cfg: Config, ctx: Context) -> Section:
    t_start = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    from thermoopt.io import atomic_savefig

    pool = Pool(cfg.jobs)
    maps, images, seconds = [], [], Counter()
    try:
        for spec in families(cfg):
            n = spec["n"]
            strains, dTs = grid(cfg, n)
            timeout = 5.0 if cfg.quick else (10.0 if n <= 100 else 20.0)
            truth = truth_for(spec, strains, dTs)
            fam = dict(spec, strains=strains.tolist(), dTs=dTs.tolist(), cells={},
                       exists=sum(t["exists"] for t in truth.values()))
            t_fam = time.perf_counter()
            keys = [(m, mode) for m in methods_for(n) for mode in MODES]
            points = [(i, j, float(d), float(e)) for i, d in enumerate(dTs) for j, e in enumerate(strains)]
            tasks = [{"family": spec, "strain": e, "dT": d, "method": m, "mode": mode, "truth": truth[(e, d)]}
                     for m, mode in keys for (_, _, d, e) in points]
            answers = iter(pool.map(tasks, timeout))
            for m, mode in keys:
                codes = np.zeros((len(dTs), len(strains)), int)
                notes = []
                for i, j, d, e in points:
                    cls, detail, dt = next(answers)
                    seconds[(m, mode, n)] += dt
                    codes[i, j] = cls
                    if cls not in SUCCESS:
                        notes.append({"strain": e, "dT": d, "class": LABELS[cls], "detail": detail})
                fam["cells"][(m, mode)] = {"codes": codes, "notes": notes}
            cfg.log(f"  stability {label(spec)}: {time.perf_counter() - t_fam:.1f} s")
            maps.append(fam)
            images.append(_plot_family(cfg, fam, plt, ListedColormap, BoundaryNorm, Patch, atomic_savefig))
    finally:
        pool.close()
    md, data = _summary(cfg, maps, images, seconds)
    return Section("Stability maps", md, images=images, data=data, seconds=time.perf_counter() - t_start)


def _plot_family(cfg, fam, plt, ListedColormap, BoundaryNorm, Patch, atomic_savefig):
    keys = list(fam["cells"])
    rows = sorted({m for m, _ in keys}, key=[m for m, _ in keys].index)
    height = 1.45 * len(rows) + 0.9
    fig, axes = plt.subplots(len(rows), 2, figsize=(7.2, height), squeeze=False, sharex=True, sharey=True)
    cmap = ListedColormap(COLOURS)
    norm = BoundaryNorm(np.arange(-0.5, len(COLOURS) + 0.5), cmap.N)
    e, d = np.array(fam["strains"]), np.array(fam["dTs"])
    # cells on a linear axis in log10(strain) (matplotlib's log axes are slow to lay out by the dozen);
    # edges at midpoints, geometric in strain and arithmetic in dT
    le = np.log10(e)
    half = lambda v: np.concatenate(([v[0] - (v[1] - v[0]) / 2], (v[:-1] + v[1:]) / 2, [v[-1] + (v[-1] - v[-2]) / 2]))
    ex, dy = half(le), half(d)
    decades = np.arange(math.ceil(ex[0]), math.floor(ex[-1]) + 1)
    for r, m in enumerate(rows):
        for c, mode in enumerate(MODES):
            ax = axes[r][c]
            codes = fam["cells"][(m, mode)]["codes"]
            ax.pcolormesh(ex, dy, codes, cmap=cmap, norm=norm, edgecolors="white", linewidth=0.3)
            ok = np.isin(codes, SUCCESS).mean() * 100
            ax.set_title(f"{m}, {mode}: {ok:.0f} %", fontsize=8)
            if c == 0:
                ax.set_ylabel("dT (K)", fontsize=8)
            if r == len(rows) - 1:
                ax.set_xlabel("strain", fontsize=8)
            ax.tick_params(labelsize=7)
    # the axes are shared: one call sets the ticks of all
    axes[0][0].set_xticks(decades, [f"1e{k:d}" for k in decades])
    axes[0][0].set_yticks(d[:: max(1, len(d) // 4)])
    fig.suptitle(f"{fam['material']}, h_wall = {fam['h']:g} W/m²K, N = {fam['n']}, {fam['kind']} "
                 f"(t_ref = {T_BASE[fam['kind']]:g} K at the {'cold' if fam['kind'] == 'heated' else 'hot'} wall)",
                 fontsize=9, y=1 - 0.08 / height, va="top")
    fig.legend(handles=[Patch(color=COLOURS[i], label=LABELS[i]) for i in range(len(LABELS))], loc="upper center",
               bbox_to_anchor=(0.5, 1 - 0.28 / height), ncol=3, fontsize=7, frameon=False)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.45 / height, top=1 - 0.95 / height, hspace=0.55,
                        wspace=0.08)
    path = cfg.image(f"stability_{fam['material']}_h{fam['h']:g}_N{fam['n']}_{fam['kind']}")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


def label(f: dict) -> str:
    return f"{f['material']} h={f['h']:g} N={f['n']}" + (" cooled" if f["kind"] == "cooled" else "")


def _summary(cfg, maps, images, seconds):
    col = label
    keys = []
    for f in maps:
        for k in f["cells"]:
            if k not in keys:
                keys.append(k)
    rows, data = [], {"families": [], "success": {}}
    for m, mode in keys:
        cells = [f["cells"].get((m, mode)) for f in maps]
        total = sum(c["codes"].size for c in cells if c)
        good = sum(int(np.isin(c["codes"], SUCCESS).sum()) for c in cells if c)
        counts = Counter()
        for c in cells:
            if c:
                counts.update(c["codes"].ravel().tolist())
        rate = 100.0 * good / total
        data["success"][f"{m}/{mode}"] = rate
        breakdown = ", ".join(f"{LABELS[k]} {v}" for k, v in sorted(counts.items()) if k not in SUCCESS) or "–"
        spent = sum(v for (mm, md, _), v in seconds.items() if mm == m and md == mode)
        rows.append([f"{m}", mode, f"**{rate:.1f} %**" if m == "auto" else f"{rate:.1f} %"]
                    + [("–" if c is None else f"{100 * np.isin(c['codes'], SUCCESS).mean():.0f}")
                       for c in cells] + [breakdown, f"{spent:.1f}"])
    for f in maps:
        data["families"].append({"material": f["material"], "h": f["h"], "n": f["n"], "kind": f["kind"],
                                 "exists": f["exists"],
                                 "points": len(f["strains"]) * len(f["dTs"])})
    auto_ok = all(np.isin(f["cells"][("auto", "default")]["codes"], SUCCESS).all() for f in maps)
    fails = []
    for m, mode in keys:
        if mode != "default" and m != "auto":
            continue  # cold starts fail by design (the false root); the default strategy should not
        got = [(f, note) for f in maps for note in f["cells"].get((m, mode), {"notes": []})["notes"]]
        for f, note in got[:3]:
            fails.append(f"- {m}/{mode}, {col(f)}, strain {note['strain']:.3g}, dT {note['dT']:g} K: "
                         f"{note['class']} ({note['detail']})")
        if len(got) > 3:
            fails.append(f"- {m}/{mode}: {len(got) - 3} more")
    sizes = sorted({f["n"] for f in maps})
    grids = ", ".join(f"{len(grid(cfg, n)[0])} x {len(grid(cfg, n)[1])} at N = {n}" for n in sizes)
    n_heat = sum(len(f["strains"]) * len(f["dTs"]) for f in maps if f["kind"] == "heated")
    n_heat_exist = sum(f["exists"] for f in maps if f["kind"] == "heated")
    n_cool = sum(len(f["strains"]) * len(f["dTs"]) for f in maps if f["kind"] == "cooled")
    n_cool_exist = sum(f["exists"] for f in maps if f["kind"] == "cooled")
    mats = ", ".join(sorted({f["material"] for f in maps}))
    walls = " and ".join(f"{h:g}" for h in sorted({f["h"] for f in maps}))
    md = (f"Grid: strain log-spaced 1e-4 .. 0.3 x dT 0 .. 1000 K ({grids}), R = 1 mm, {mats}, h_wall = {walls} "
          "W/(m^2 K). *Heated* maps: t_cold = t_ref = 300 K, t_hot = 300 K + dT; every radius grows, so the "
          f"gap always demands a positive overlap and the reference finds an equilibrium at {n_heat_exist} of "
          f"{n_heat} points (a ContactLost there is always false). *Cooled* maps (N = 10, h_wall = 1e7): "
          "t_hot = t_ref = 1300 K, t_cold = 1300 K - dT; thermal contraction opens the chain at small strain, "
          f"and the reference finds no equilibrium at {n_cool - n_cool_exist} of {n_cool} points, where a "
          "ContactLost is the right answer. 'cold' = the method from the uniform cold state with continuation "
          "off; 'default' = `thermoopt.solve(scene, method=m)`; newton 'cold' is the plain cold-start Newton. "
          "Success = the true equilibrium (verified, and within 1e-6 of the reference) or a correct "
          "ContactLost. Target: auto 100 % on every map — " + ("**met**." if auto_ok else "**not met**.")
          + " The time column sums the solve times over all points (two worker processes share the run).\n\n"
          + md_table(["method", "mode", "success (all maps)"] + [col(f) for f in maps] + ["failures", "time (s)"],
                     rows)
          + ("\n\nFailures of the default strategy (and of auto from a cold start):\n\n" + "\n".join(fails)
             if fails else "\n\nThe default strategy of every method succeeded at every point.")
          + "\n\n" + "\n".join(f"![{p.stem}](img/{p.name})" for p in images))
    return md, data
