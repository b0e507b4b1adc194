"""A sweep's plan: the grid bound to its base scene, and everything a chunk of it needs.

The scene and the batched parameters (``chain.parameters`` layout) of each
grid point, the points no scene would allow, the layout of a row (the swept
keys, then COLUMNS) and the fingerprint that tells one sweep from another.
A Plan is picklable: it is what a Dask worker receives.
"""
from __future__ import annotations

import hashlib
import json
import math
import threading
from typing import Any

import numpy as np

from .. import chain, scene as scene_mod
from ..errors import InvalidScene
from ..scene import Scene
from .csvtext import csv_field, row_bytes, text_chars
from .grid import VECTOR_KEYS, Grid, all_ints, plain

#: The result columns, after the swept keys (INTERFACE.md).
COLUMNS = ("converged", "force", "heat", "stress", "k_eff", "iterations", "residual", "message")
#: Grid points per chunk: the unit of work, of writing (one fsync each) and of what a kill can lose.
CHUNK = 8192
#: Version of the sweep record and of the fingerprint it holds.
RECORD_VERSION = 1


def digest(obj: Any) -> str:
    """SHA-256 of ``obj`` as canonical JSON."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()


class Plan:
    """Everything a chunk needs: the base scene, the grid, and how each key enters a batch.

    Picklable (it is what a Dask worker receives); caches are rebuilt there.
    """

    def __init__(self, scene: Scene, grid: Grid, chunk: int = CHUNK):
        self.base = scene
        self.grid = grid
        self.chunk = int(chunk)
        self.shape = grid.shape
        self.size = grid.size
        keys = grid.keys
        # per axis: its values as floats (None if not all numbers) and whether they are all integers
        self.nums = [ax.numbers for ax in grid.axes]
        self.ints = [nums is not None and all_ints(ax.values) for ax, nums in zip(grid.axes, self.nums)]
        self.vector, self.groups = [], []
        for i, ax in enumerate(grid.axes):
            if ax.key in VECTOR_KEYS and self.nums[i] is not None:
                self.vector.append((i, VECTOR_KEYS[ax.key], self.nums[i]))
            else:
                self.groups.append(i)
        self.follow_tref = "t_ref" not in scene.data.get("load", {}) and "load.t_ref" not in keys
        self.header = ",".join(csv_field(k) for k in keys + list(COLUMNS)) + "\n"
        base_data = {k: plain(v) for k, v in scene.to_dict().items() if k != "sweep"}
        self.scene_hash = digest(base_data)
        self.grid_hash = digest(grid.spec())
        # the chunk size is not part of it: rows do not depend on how the grid is cut
        self.fingerprint = digest({"v": RECORD_VERSION, "scene": self.scene_hash, "grid": self.grid_hash,
                                   "columns": list(COLUMNS)})
        self._init_caches()

    def _init_caches(self):
        self._groups: dict = {}
        self._lock = threading.Lock()
        self._fc = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_groups", None)
        state.pop("_lock", None)
        state.pop("_fc", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._init_caches()

    # ------------------------------------------------------------ scenes
    def values_at(self, flat: int) -> dict:
        """{key: value} of grid point ``flat`` (0-based, sweep order)."""
        idx = np.unravel_index(int(flat), self.shape)
        return {ax.key: ax.values[int(i)] for ax, i in zip(self.grid.axes, idx)}

    def point_scene(self, flat: int) -> Scene:
        """The validated scene of one grid point (raises InvalidScene where the combination is invalid)."""
        return self.base.replace(self.values_at(flat))

    def group_scene(self, gidx: tuple) -> Scene | InvalidScene:
        """The base scene with the group keys set (cached); the InvalidScene itself if that is invalid."""
        with self._lock:
            if gidx in self._groups:
                return self._groups[gidx]
        changes = {self.grid.axes[a].key: self.grid.axes[a].values[i] for a, i in zip(self.groups, gidx)}
        try:
            out: Scene | InvalidScene = self.base.replace(changes) if changes else self.base
        except InvalidScene as exc:
            out = exc
        with self._lock:
            if len(self._groups) > 256:
                self._groups.clear()
            self._groups[gidx] = out
        return out

    def params(self, gscene: Scene, idx: tuple) -> dict:
        """Batched parameters (``batch`` layout, no scales yet) of grid points ``idx`` (index arrays) of a group."""
        P0 = chain.parameters(gscene, chain.scales_for(gscene))
        b = len(idx[0])
        n = gscene.n
        P = {s: np.full(b, float(P0[s])) for s in chain.SCALARS}
        P["law"] = P0["law"]  # the batch solver declines a law it cannot solve (by its capabilities)
        for a in chain.ARRAYS:
            P[a] = np.asarray(P0[a], dtype=float)[:, None]
        # in key order, as Scene.replace applies them (h_wall then h_cold differs from the reverse)
        for i, targets, nums in self.vector:
            v = nums[idx[i]]
            for t in targets:
                P[t] = np.broadcast_to(v, (n, b)) if t in chain.ARRAYS else v
            if self.grid.axes[i].key == "load.t_cold" and self.follow_tref:
                P["t_ref"] = v  # t_ref defaults to t_cold
        return P

    def invalid(self, P: dict) -> np.ndarray:
        """Points whose combination of values Scene would reject (each key alone was checked up front)."""
        limit = getattr(scene_mod, "MAX_THERMAL_CHANGE", 0.5)
        with np.errstate(invalid="ignore"):
            change = np.maximum(np.abs(P["alpha"] * (P["t_cold"] - P["t_ref"])),
                                np.abs(P["alpha"] * (P["t_hot"] - P["t_ref"])))
            bad = ~(np.max(change, axis=0) < limit)
        bad = bad | ((P["h_cold"] == 0) & (P["h_hot"] == 0))
        return np.broadcast_to(bad, np.shape(P["strain"]))

    @staticmethod
    def beyond_precision(P: dict) -> np.ndarray:
        """Points whose characteristic force, heat flow or overlap leave the range Scene accepts."""
        lo, hi = getattr(scene_mod, "MAGNITUDE_BOUNDS", (0.0, math.inf))
        out = np.zeros(np.shape(P["strain"]), dtype=bool)
        with np.errstate(invalid="ignore"):
            for name in ("F_s", "Q_s", "ell"):
                v = np.abs(P[name])
                out |= ~(np.isfinite(v) & (v >= lo) & (v <= hi))
        return out

    # ------------------------------------------------------------ output
    def format_rows(self, idx: tuple, cols: dict) -> bytes:
        """CSV bytes of a chunk's rows (header excluded), built as one character matrix."""
        if len(cols["converged"]) == 0:
            return b""
        return row_bytes([self._axis_chars(a, idx[a]) for a in range(len(self.shape))], cols)

    def field(self, a: int, i: int) -> str:
        """The CSV text of value ``i`` of axis ``a``: numbers as numbers ('perfect' walls as inf), so the
        file reads back as floats; ints as ints; anything else as given (quoted where needed)."""
        ax = self.grid.axes[a]
        v = ax.values[i] if self.nums[a] is None or self.ints[a] else float(self.nums[a][i])
        return csv_field(v)

    def _axis_chars(self, a: int, ia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Character matrix of axis ``a``'s values at indices ``ia``: precomputed for axes of up to
        65,536 values, formatted per chunk for longer ones (memory stays flat)."""
        if self._fc is None:
            self._fc = [text_chars([self.field(a_, i) for i in range(len(ax.values))])
                        if len(ax.values) <= 65_536 else None for a_, ax in enumerate(self.grid.axes)]
        fc = self._fc[a]
        if fc is None:
            u, inv = np.unique(ia, return_inverse=True)
            M, K = text_chars([self.field(a, int(i)) for i in u])
            return M[inv], K[inv]
        return fc[0][ia], fc[1][ia]

    def axis_column(self, a: int, ia: np.ndarray) -> np.ndarray:
        """The table column of axis ``a`` at indices ``ia``: int64, float64, or text (tables as JSON)."""
        ax = self.grid.axes[a]
        if self.nums[a] is not None:
            return self.nums[a][ia].astype(np.int64) if self.ints[a] else self.nums[a][ia]
        u, inv = np.unique(ia, return_inverse=True)
        vals = np.empty(len(u), dtype=object)
        vals[:] = [v if isinstance(v, str) else json.dumps(plain(v), sort_keys=True)
                   for v in (ax.values[int(i)] for i in u)]
        return vals[inv]
