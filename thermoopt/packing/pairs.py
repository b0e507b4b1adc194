"""Near pairs of spheres in a box, through scipy's KD-tree, with periodic images where the sides are periodic.

Used by the file readers (overlap checks) and the random packing generator
(overlap removal). Lengths in m, or any consistent unit.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def near_pairs(centres: np.ndarray, cutoff: float, lengths: tuple[float, float] | None,
               dims: int = 3) -> np.ndarray:
    """Index pairs (i < j), shape (P, 2), whose centres lie closer than ``cutoff``.

    ``lengths = (Lx, Ly)`` makes x and y periodic (minimum image); ``None``
    means no periodic direction. z is never periodic. ``dims = 2`` ignores y
    (a monolayer in x-z).
    """
    pts, box = _tree_data(np.asarray(centres, dtype=float), cutoff, lengths, dims)
    tree = cKDTree(pts, boxsize=box)
    return tree.query_pairs(cutoff, output_type="ndarray")


def separations(centres: np.ndarray, pairs: np.ndarray, lengths: tuple[float, float] | None,
                dims: int = 3) -> np.ndarray:
    """Minimum-image vectors x_j - x_i (P, 3) of ``pairs`` (periodic in x, y when ``lengths`` is given;
    ``dims = 2``: periodic in x only, y being the monolayer's plane)."""
    d = centres[pairs[:, 1]] - centres[pairs[:, 0]]
    if lengths is not None:
        for axis, L in enumerate(lengths[: 1 if dims == 2 else 2]):
            d[:, axis] -= L * np.round(d[:, axis] / L)
    return d


def _tree_data(c: np.ndarray, cutoff: float, lengths, dims: int):
    """Points and cKDTree boxsize: periodic axes wrapped into [0, L); a bounded axis gets a period
    longer than its extent plus the cutoff, so no pair is ever found through it."""
    axes = (0, 2) if dims == 2 else (0, 1, 2)
    pts = c[:, axes].copy()
    if lengths is None:
        return pts, None
    box = np.empty(len(axes))
    for k, axis in enumerate(axes):
        if axis < 2:
            L = float(lengths[axis])
            pts[:, k] = np.mod(pts[:, k], L)
            pts[:, k][pts[:, k] >= L] = 0.0  # np.mod can round up to L itself
            box[k] = L
        else:
            lo = pts[:, k].min()
            pts[:, k] -= lo
            box[k] = pts[:, k].max() + 2.0 * cutoff + 1.0
    return pts, box
