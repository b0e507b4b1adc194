"""Cost of a plastic path state at N = 1000: ``python -m benchmarks.plastic_path_speed [--against SRC ...]``.

Solves SS304 Thornton-Ning chains of N = 1000 (R = 1 mm, h_wall = 1e6 W/(m^2 K)) through the heat-cool
cycle of ``stability_plastic`` (loaded at 300 K, heated by dT, cooled back) and times every frozen-history
state (each ``methods.run`` of the path follower), with the closure evaluations of the reduced march it
made. ``--against SRC``: also run the same cases with the package at SRC (e.g. an export of main), in
subprocesses interleaved with this tree's, so that both see the same machine load; prints medians per
state and the ratio, with the load average. Each run has a time limit (``--limit``, s). Then a path that
stays below yield (p_y high), timed under Hertz and Thornton-Ning side by side at N = 10 and 1000 (medians
of 7, with the frozen-history states each solves), and the same scene without its path (one solve of the
same scene object, timed over many, medians of 15 interleaved rounds), in each tree; ``--elastic-only``
skips the plastic cycles.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = [(0.0158, 200.0), (0.00251, 100.0), (0.1, 400.0)]  # (strain, dT): points the map timed out at


def worker(strain: float, dT: float) -> dict:
    """One cycle in this process: per-state seconds and closure counts, the outcome, the total."""
    import thermoopt
    from thermoopt import paths, reduced

    from benchmarks.stability_plastic import cycle_scene

    closures = [0]
    closure = reduced.closure

    def counting(*a, **k):
        closures[0] += 1
        return closure(*a, **k)

    reduced.closure = counting
    states, run = [], paths.methods.run

    def timed(method, scene, P, opts):
        t, c = time.perf_counter(), closures[0]
        try:
            return run(method, scene, P, opts)
        finally:
            states.append((time.perf_counter() - t, closures[0] - c))

    paths.methods.run = timed
    fam = dict(material="SS304", n=1000, properties="constant")
    t = time.perf_counter()
    r = thermoopt.solve(cycle_scene(fam, strain, dT), on_failure="return")
    total = time.perf_counter() - t
    outcome = "solved" if r.converged else type(r.error).__name__
    return {"states": states, "total": total, "outcome": outcome, "package": str(Path(thermoopt.__file__).parent)}


def _elastic_scenes(n: int, path: bool) -> list:
    """The scene below yield (p_y = 50 GPa) under Hertz and under Thornton-Ning, with or without its path."""
    import thermoopt

    load = {"strain": 0.004, "t_cold": 300.0, "t_hot": 500.0, "h_wall": 1e7}
    if path:
        load["path"] = [{"t_hot": 450.0}, {"strain": 0.0035}, {"t_hot": 520.0, "strain": 0.0042}]
    data = {"chain": {"n": n, "radius": 1e-3,
                      "material": {"E": 193e9, "nu": 0.29, "k": 16.2, "alpha": 17.3e-6, "p_y": 5e10}},
            "load": load}
    return [thermoopt.Scene.from_dict(dict(data, model={"contact": law})) for law in ("hertz", "thornton-ning")]


def elastic_paths(repeat: int = 7) -> dict:
    """Median seconds of a path that stays below yield, under Hertz and Thornton-Ning (p_y high), at N = 10
    and 1000, interleaved in this process, and the frozen-history states each solve took (``_Follower.solve_at``
    and the first load's elastic route): {"N=10": (hertz, thornton-ning, states hertz, states tn), ...}."""
    import thermoopt
    from thermoopt import paths

    states = [0]
    for name in ("solve_at", "elastic_first_load"):
        if hasattr(paths._Follower, name):
            def counted(self, *a, _f=getattr(paths._Follower, name), **k):
                states[0] += 1
                return _f(self, *a, **k)
            setattr(paths._Follower, name, counted)
    out = {}
    for n in (10, 1000):
        scenes = _elastic_scenes(n, path=True)
        count = []
        for sc in scenes:
            thermoopt.solve(sc)  # warm: structures built, generated code loaded
            states[0] = 0
            thermoopt.solve(sc)
            count.append(states[0])
        times = [[], []]
        for _ in range(repeat):
            for k, sc in enumerate(scenes):
                t = time.perf_counter()
                r = thermoopt.solve(sc)
                times[k].append(time.perf_counter() - t)
                assert r.converged
        out[f"N={n}"] = tuple(statistics.median(t) for t in times) + tuple(count)
    return out


def elastic_scenes(rounds: int = 15) -> dict:
    """Median seconds of one solve of the scene below yield without a path (the same scene object solved
    ``number`` times a round, Hertz and Thornton-Ning rounds interleaved): {"N=10": (hertz, tn), ...}."""
    import timeit

    import thermoopt

    out = {}
    for n, number in ((10, 300), (1000, 5)):
        scenes = _elastic_scenes(n, path=False)
        for sc in scenes:
            for _ in range(20):  # the generated C code is built in the background and switched to
                thermoopt.solve(sc)
            time.sleep(0.5 if n == 10 else 0)
            thermoopt.solve(sc)
        times = [[], []]
        for _ in range(rounds):
            for k, sc in enumerate(scenes):
                times[k].append(timeit.timeit(lambda: thermoopt.solve(sc), number=number) / number)
        out[f"N={n}"] = tuple(statistics.median(t) for t in times)
    return out


def _run(src: str | None, strain: float, dT: float, limit: float) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = src or str(Path(__file__).resolve().parents[1])  # that tree's thermoopt (and benchmarks)
    try:
        out = subprocess.run([sys.executable, __file__, "--worker", repr(strain), repr(dT)], env=env,
                             capture_output=True, text=True, timeout=limit)
    except subprocess.TimeoutExpired:
        return {"states": [], "total": limit, "outcome": "timeout"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", action="append", default=[], help="another source tree to time alongside")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--limit", type=float, default=120.0)
    ap.add_argument("--worker", nargs=2, type=float, help=argparse.SUPPRESS)
    ap.add_argument("--elastic-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--elastic-only", action="store_true", help="only the paths and scenes below yield")
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(*a.worker)))
        return
    if a.elastic_worker:
        print(json.dumps({"paths": elastic_paths(), "scenes": elastic_scenes()}))
        return
    trees = [None] + a.against
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    for strain, dT in [] if a.elastic_only else CASES:
        res = {t: [] for t in trees}
        for _ in range(a.repeat):
            for t in trees:  # interleaved: the trees see the same load
                res[t].append(_run(t, strain, dT, a.limit))
        meds = {}
        for t in trees:
            per = [s for r in res[t] for s, _ in r["states"]]
            cl = [c for r in res[t] for _, c in r["states"]]
            meds[t] = statistics.median(per) if per else float("nan")
            print(f"strain {strain:g} dT {dT:g} {t or 'this tree'} ({res[t][0].get('package', '-')}): "
                  f"{res[t][0]['outcome']}, "
                  f"{len(res[t][0]['states'])} states, total {statistics.median(r['total'] for r in res[t]):.2f} s, "
                  f"per state median {1e3 * meds[t]:.1f} ms (max {1e3 * max(per, default=0):.0f} ms), "
                  f"closures per state median {statistics.median(cl) if cl else 0:g}")
        for t in a.against:
            print(f"  ratio {t} / this tree per state: {meds[t] / meds[None]:.1f}x")
    runs = {t: [] for t in trees}  # a Thornton-Ning path and scene below yield against the same under Hertz
    for _ in range(a.repeat):
        for t in trees:  # interleaved: the trees see the same load
            env = dict(os.environ, PYTHONPATH=t or str(Path(__file__).resolve().parents[1]))
            out = subprocess.run([sys.executable, __file__, "--elastic-worker"], env=env, capture_output=True,
                                 text=True)
            runs[t].append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = lambda t, kind, key, i: statistics.median(r[kind][key][i] for r in runs[t])
    for t in trees:
        name = t or "this tree"
        for key, first in runs[t][0]["paths"].items():
            hz, tn = med(t, "paths", key, 0), med(t, "paths", key, 1)
            print(f"elastic path {key} {name}: hertz {1e3 * hz:.2f} ms, thornton-ning {1e3 * tn:.2f} ms "
                  f"({tn / hz:.2f}x; states {first[2]} and {first[3]})")
        for key in runs[t][0]["scenes"]:
            hz, tn = med(t, "scenes", key, 0), med(t, "scenes", key, 1)
            print(f"elastic scene {key} {name}: hertz {1e6 * hz:.1f} us, thornton-ning {1e6 * tn:.1f} us "
                  f"({tn / hz:.2f}x)")
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
