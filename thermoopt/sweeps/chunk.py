"""Chunks, the unit of work: how the grid is cut, how one chunk is solved, and how chunks are kept in order.

In a chunk, points that share a structure (number of particles, perfect
walls) and the keys that cannot vary inside one batch are solved together by
``batch.solve``, each warm-started from a neighbour along the sweep, then
verified by the full per-particle residual. A point the batch does not
verify is retried on its own with ``thermoopt.solve``; a point that still
fails is a row with ``converged = false`` and the reason. A chunk's rows
depend on the plan and its range alone, so threads and Dask workers (which
import ``run_chunk`` from here) give identical rows.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from .. import batch, existence
from ..model import chain_model
from ..verify import Status
from ..errors import InvalidScene, NoEquilibrium
from .plan import Plan

#: Along the last key, every SEED_EVERY-th point is solved from scratch and the points
#: around it start from its solution (continuation along the sweep).
SEED_EVERY = 8


@dataclass
class Chunk:
    """The rows of grid points lo..hi-1: CSV text (UTF-8 bytes), and the columns if asked for."""

    lo: int
    hi: int
    text: bytes
    columns: dict | None
    ok: np.ndarray  # converged, per row
    cut: bool = False  # stopped early (Ctrl-C): holds only the rows before ``hi`` of the range asked for


def ranges(plan: Plan, start: int) -> list[tuple[int, int]]:
    """Chunks from the one holding point ``start``; the first may begin mid-chunk on resume."""
    c0 = (start // plan.chunk) * plan.chunk
    return [(lo, min(lo + plan.chunk, plan.size)) for lo in range(c0, plan.size, plan.chunk)]


def in_order(submit: Callable, todo, window: int) -> Iterator:
    """Results of ``submit(lo, hi)`` (a future) for each range of ``todo``, in order, at most ``window``
    in flight (memory stays flat); the futures not yet collected are cancelled when the caller stops."""
    pending: deque = deque()
    it = iter(todo)
    try:
        for lo, hi in it:
            pending.append(submit(lo, hi))
            if len(pending) >= window:
                break
        while pending:
            chunk = pending.popleft().result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append(submit(nxt[0], nxt[1]))
            yield chunk
    finally:
        for f in pending:
            f.cancel()


def run_chunk(plan: Plan, lo: int, hi: int, columns: bool = True, threads: int = 1,
              stop: Callable[[], bool] | None = None) -> Chunk:
    """Solve grid points lo..hi-1 (batched, then one by one for the failures); deterministic.

    ``threads``: threads for the mapped CasADi Newton. The rows depend on
    (plan, lo, hi) only, so local and Dask runs agree exactly. ``stop``: when
    it returns true the chunk ends early with the rows finished so far, in
    order (``cut``); a point without an equilibrium can take tens of ms, so
    a chunk of them would otherwise hold a Ctrl-C for minutes.
    """
    stopped = stop if stop is not None else (lambda: False)
    if stopped():
        return _cut(plan, lo, columns)
    from .. import fastpaths
    from ..model import model_of
    from ..solve import solve as solve_one

    flat = np.arange(lo, hi, dtype=np.int64)
    idx = np.unravel_index(flat, plan.shape)
    m = hi - lo
    out = {"converged": np.zeros(m, dtype=bool), "force": np.full(m, np.nan), "heat": np.full(m, np.nan),
           "stress": np.full(m, np.nan), "k_eff": np.full(m, np.nan), "iterations": np.zeros(m, dtype=np.int64),
           "residual": np.full(m, np.nan), "message": np.full(m, "", dtype=object)}
    n_last = plan.shape[-1]
    retry: list[int] = []
    if plan.groups:
        gshape = tuple(plan.shape[a] for a in plan.groups)
        gid = np.ravel_multi_index(tuple(idx[a] for a in plan.groups), gshape)
        _, first, inverse = np.unique(gid, return_index=True, return_inverse=True)
        order = np.argsort(first)
    else:
        inverse, order = np.zeros(m, dtype=np.int64), np.array([0])
    last_varies = len(plan.shape) - 1 not in plan.groups  # warm starts run along the last key
    for g in order:
        if stopped():
            return _cut(plan, lo, columns)
        sel = np.flatnonzero(inverse == g)
        gidx = tuple(int(idx[a][sel[0]]) for a in plan.groups)
        gscene = plan.group_scene(gidx)
        if isinstance(gscene, InvalidScene):
            out["message"][sel] = f"invalid scene: {gscene.detail}"
            continue
        # packings have no batched route: each point through thermoopt.solve, which reports its failure
        if getattr(gscene, "is_packing", False) or gscene.solve_options["method"] != "auto" \
                or not fastpaths.FIXED_POINT.applies(model_of(gscene)):
            # the batched path is auto's, and it needs an elastic power law: otherwise each point on its own,
            # by the method the scene names
            retry.extend(sel.tolist())
            continue
        # each point's seed: the nearest point of its line with position a multiple of SEED_EVERY,
        # solved here even when it lies outside this chunk, so rows never depend on the chunking
        f = flat[sel]
        seed_flat = _seed_of(f, n_last) if last_varies else f
        extra = np.setdiff1d(seed_flat, f)
        f_all = np.concatenate((f, extra))
        P = plan.params(gscene, np.unravel_index(f_all, plan.shape))
        bad = plan.invalid(P)
        retry.extend(sel[bad[: len(sel)]].tolist())
        tol = float(gscene.solve_options["tol"])
        pc, ph = np.isinf(P["h_cold"]), np.isinf(P["h_hot"])
        codes = np.unique(2 * pc[~bad].astype(int) + ph[~bad].astype(int))
        seed_all = np.concatenate((seed_flat, extra))
        for walls in [(bool(c_ // 2), bool(c_ % 2)) for c_ in codes.tolist()]:
            s_ = np.flatnonzero(~bad & (pc == walls[0]) & (ph == walls[1]))
            Pb = batch.take(P, s_)
            for name, perfect in zip(("h_cold", "h_hot"), walls):
                if perfect:
                    Pb[name] = math.inf  # a perfect wall is part of the structure, not a parameter
            with np.errstate(all="ignore"):
                Pb.update(batch.scales(Pb))
            beyond = plan.beyond_precision(Pb)
            if beyond.any():  # Scene rejects these: the per-point path reports its message
                retry.extend(sel[s_[beyond & (s_ < len(sel))]].tolist())
                s_ = s_[~beyond]
                Pb = batch.take(Pb, ~beyond)
                if len(s_) == 0:
                    continue
            # the seed's index in this batch (-1: the seed is invalid or of another structure: start cold)
            order_ = np.argsort(f_all[s_])
            pos = np.searchsorted(f_all[s_], seed_all[s_], sorter=order_)
            pos = np.minimum(pos, len(s_) - 1)
            found = f_all[s_][order_[pos]] == seed_all[s_]
            seed_idx = np.where(found, order_[pos], -1)
            sol = batch.solve(Pb, tol, seed_idx, sys=_system_getter(gscene.n, walls, gscene.contact),
                              threads=threads)
            mine = s_ < len(sel)  # extra seeds are not rows of this chunk
            rows = sel[s_[mine]]
            okm = sol.ok[mine]
            good = rows[okm]
            out["converged"][good] = True
            for name in ("force", "heat", "stress", "k_eff"):
                out[name][good] = sol.quantities[name][mine][okm]
            out["iterations"][good] = sol.iterations[mine][okm]
            out["residual"][good] = sol.residual[mine][okm]
            # proved without equilibrium by the batched existence test: the single solve's reason, no retry
            none = ~okm & (sol.status[mine] == Status.NO_EQUILIBRIUM)
            for j, b in zip(rows[none], np.flatnonzero(mine)[none]):
                out["message"][j] = existence.message(float(Pb["strain"][b]), float(sol.threshold[b]),
                                                      float(sol.t_fold[b]), float(np.broadcast_to(
                                                          Pb["t_ref"], Pb["strain"].shape)[b]))
            retry.extend(rows[~okm & ~none].tolist())
    cut = False
    warm = _WarmStarts(plan, last_varies, solve_one)
    for j in sorted(retry):
        if stopped():  # rows before j are final: the batch did them, or they were retried already
            cut, m = True, j
            idx, out, hi = tuple(a[:m] for a in idx), {k: v[:m] for k, v in out.items()}, lo + m
            break
        if getattr(plan.group_scene(tuple(int(idx[a][j]) for a in plan.groups)), "is_packing", False):
            _fill_row(out, j, warm.result(int(flat[j])))
        else:
            _solve_alone(plan, int(flat[j]), j, out, solve_one)
    text = plan.format_rows(idx, out)
    cols = None
    if columns:
        cols = {ax.key: plan.axis_column(a, idx[a]) for a, ax in enumerate(plan.grid.axes)}
        cols.update(out)
    return Chunk(lo=lo, hi=hi, text=text, columns=cols, ok=out["converged"], cut=cut)


def _cut(plan: Plan, lo: int, columns: bool) -> Chunk:
    """An empty chunk that stopped before its first row."""
    cols = None
    if columns:
        cols = {ax.key: plan.axis_column(a, np.zeros(0, dtype=np.int64)) for a, ax in enumerate(plan.grid.axes)}
        cols.update({"converged": np.zeros(0, dtype=bool), "message": np.zeros(0, dtype=object),
                     "iterations": np.zeros(0, dtype=np.int64)})
        cols.update({k: np.zeros(0) for k in ("force", "heat", "stress", "k_eff", "residual")})
    return Chunk(lo=lo, hi=lo, text=b"", columns=cols, ok=np.zeros(0, dtype=bool), cut=True)


def _seed_of(flat: np.ndarray, n_last: int) -> np.ndarray:
    """The seed of each grid point: the nearest point of its line whose position is a multiple of SEED_EVERY."""
    pos = flat % n_last
    near = ((pos + SEED_EVERY // 2) // SEED_EVERY) * SEED_EVERY
    near = np.where(near > n_last - 1, near - SEED_EVERY, near)
    return flat - pos + near


def _system_getter(n: int, walls: tuple, law: str):
    def get():
        with batch.casadi_lock():
            return chain_model(n, walls, law).casadi

    return get


#: Packing points start from the answer of their neighbour towards their seed (``_WarmStarts``).
PACKING_WARM_STARTS = True


class _WarmStarts:
    """Packing points solved one by one, each from the answer of its nearest neighbour along the last key.

    Along the last key, a point's neighbour is the next point towards its
    seed (``_seed_of``: the nearest position that is a multiple of
    SEED_EVERY); the seed itself starts cold. So each point's start depends on
    the grid alone, never on where a chunk begins: a neighbour outside the
    chunk is solved here too (at most SEED_EVERY / 2 of them per chunk edge),
    and any chunking gives the same rows. A neighbour without an equilibrium
    gives no start (the point starts cold); a warm start that fails falls
    back to the solver's own continuation (``solve_packing``).
    """

    def __init__(self, plan: Plan, along_last: bool, solve_one):
        self.plan, self.along_last, self.solve_one = plan, along_last and PACKING_WARM_STARTS, solve_one
        self.memo: dict = {}

    def result(self, flat: int):
        """The point's result (a PackingResult, possibly a failure) or an ``invalid scene`` message."""
        if flat in self.memo:
            return self.memo[flat]
        n_last = self.plan.shape[-1]
        seed = int(_seed_of(np.array([flat]), n_last)[0])
        guess = None
        if self.along_last and flat != seed:
            near = self.result(flat - 1 if flat > seed else flat + 1)  # at most SEED_EVERY / 2 deep
            guess = near if getattr(near, "converged", False) else None
        res = _point_result(self.plan, flat, self.solve_one, guess)
        for old in [f for f in self.memo if f < flat - SEED_EVERY]:  # never a start again: points go in order
            del self.memo[old]
        self.memo[flat] = res
        return res


def _point_result(plan: Plan, flat: int, solve_one, guess=None):
    """``thermoopt.solve`` of one grid point (with continuation; a warm start ``guess`` if given): its result,
    or the message of a point without one (invalid scene, solver error)."""
    try:
        scene = plan.point_scene(flat)
    except InvalidScene as exc:
        return f"invalid scene: {exc.detail}"
    with batch.casadi_lock():
        try:
            return solve_one(scene, on_failure="return", **({"guess": guess} if guess is not None else {}))
        except NoEquilibrium as exc:  # pragma: no cover - on_failure="return" reports instead
            return str(exc).replace("\n", " ")
        except Exception as exc:  # noqa: BLE001 - one point's solver crash is that row's reason, not the sweep's end
            return f"solver error: {type(exc).__name__}: {exc}".replace("\n", " ")


def _solve_alone(plan: Plan, flat: int, j: int, out: dict, solve_one) -> None:
    """The per-point fallback: ``thermoopt.solve`` with continuation; its failure becomes the row's message."""
    _fill_row(out, j, _point_result(plan, flat, solve_one))


def _fill_row(out: dict, j: int, r) -> None:
    """Row j from a point's result, or its message (a str)."""
    if isinstance(r, str):
        out["message"][j] = r
        return
    if r.converged:
        out["converged"][j] = True
        for name in ("force", "heat", "stress", "k_eff"):
            out[name][j] = float(getattr(r, name))
        out["residual"][j] = float(r.residual)
    else:
        out["message"][j] = (r.message or "no equilibrium").replace("\n", " ")
        out["residual"][j] = float(r.residual) if r.residual is not None and math.isfinite(r.residual) else np.nan
    out["iterations"][j] = int(r.iterations)
