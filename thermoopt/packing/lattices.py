"""Regular packings: sc, bcc, fcc (3-D) and square, hex (2-D monolayers in x-z) between two walls.

Every lattice is built at t_ref with its bottom layer touching the cold wall
(z = R) and H0 the height at which its top layer just touches the hot wall.
``clearance`` stretches the lateral lattice constants by (1 + clearance); the
layers then stack so that contacts between layers still just touch. For sc,
square, fcc and hex this opens a gap of clearance * D between lateral
neighbours (D the diameter); bcc has no in-layer contacts, its in-layer
neighbours sit at 2 D / sqrt(3) (1 + clearance). A cell holds 1 (sc, square),
2 (bcc, hex: two layers or rows) or 4 (fcc) spheres. Spheres are numbered x
fastest, then y, then z (INTERFACE.md). Lengths in m.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..errors import InvalidScene
from ..materials import Material
from .geometry import Packing
from .keys import LATTICES, LATTICES_2D

#: Largest clearance of each lattice (exclusive): beyond it layers no longer touch.
MAX_CLEARANCE = {"sc": 1.0, "square": 1.0, "hex": 1.0, "fcc": math.sqrt(2) - 1, "bcc": math.sqrt(1.5) - 1}

# per lattice: lateral constant (in D, before clearance), in-layer sites per layer parity (fractions of
# the lateral constant, (x, y)), layers per cell, and the lateral offset between layers (in lateral constants)
_SITES = {
    "sc": (1.0, ([(0.0, 0.0)], [(0.0, 0.0)]), 1),
    "square": (1.0, ([(0.0, 0.0)], [(0.0, 0.0)]), 1),
    "bcc": (2 / math.sqrt(3), ([(0.0, 0.0)], [(0.5, 0.5)]), 2),
    "fcc": (math.sqrt(2), ([(0.0, 0.0), (0.5, 0.5)], [(0.5, 0.0), (0.0, 0.5)]), 2),
    "hex": (1.0, ([(0.0, 0.0)], [(0.5, 0.0)]), 2),
}


def layer_spacing(kind: str, diameter: float, clearance: float) -> float:
    """Vertical distance (m) between layers such that contacts between layers just touch."""
    a = _SITES[kind][0] * diameter * (1 + clearance)
    if kind in ("sc", "square"):
        return diameter
    # the nearest site of the next layer is offset laterally by (a/2, a/2) (bcc), (a/2, 0) (fcc, hex)
    lateral2 = 2 * (a / 2) ** 2 if kind == "bcc" else (a / 2) ** 2
    return math.sqrt(diameter**2 - lateral2)


def lattice(kind: str, cells: Sequence[int], radius: float, materials: Sequence[Material],
            clearance: float = 0.0, sides: str = "periodic", material_index: np.ndarray | None = None,
            radius_spread: float = 0.0, seed: int = 0) -> Packing:
    """A ``kind`` lattice of ``cells`` cells ([nx, ny, nz]; 2-D: [nx, nz]) of spheres of ``radius`` (m).

    ``materials``: the materials; ``material_index`` (N,) picks one per sphere
    (default: sphere p gets ``materials[p % len(materials)]``, so a list of
    nx * ny materials gives one per sc column). ``radius_spread`` > 0 shrinks
    each radius by a uniform random fraction in [0, spread) (seeded), which
    leaves every lattice site in place and opens some contacts.
    With ``sides = "walls"`` the side walls stand half a clearance off the
    outermost spheres. Raises InvalidScene naming ``packing.*`` keys.
    """
    if kind not in LATTICES:
        raise InvalidScene(f"packing.lattice = {kind!r}; allowed: {', '.join(LATTICES)}", key="packing.lattice")
    dim = 2 if kind in LATTICES_2D else 3
    cells = [int(c) for c in cells]
    if len(cells) != dim or min(cells) < 1:
        raise InvalidScene(f"packing.cells = {cells!r}; allowed: {dim} integers >= 1 for a {kind} lattice "
                           f"({'[nx, nz]' if dim == 2 else '[nx, ny, nz]'})", key="packing.cells")
    if not (0 <= clearance < MAX_CLEARANCE[kind]):
        raise InvalidScene(f"packing.clearance = {clearance!r} is out of range; allowed: 0 <= clearance < "
                           f"{MAX_CLEARANCE[kind]:.4g} for {kind} (beyond it layers do not touch)",
                           key="packing.clearance")
    nx, ny, nz = (cells[0], 1, cells[1]) if dim == 2 else cells
    D = 2 * radius
    const, parities, per_cell = _SITES[kind]
    a = const * D * (1 + clearance)
    h = layer_spacing(kind, D, clearance)
    pts = []
    for layer in range(nz * per_cell):
        for fx, fy in parities[layer % 2]:
            ix, iy = np.meshgrid(np.arange(nx), np.arange(ny if dim == 3 else 1), indexing="ij")
            x = (ix.ravel() + fx) * a
            y = (iy.ravel() + fy) * a if dim == 3 else np.zeros(ix.size)
            pts.append(np.column_stack([x, y, np.full(x.size, radius + layer * h)]))
    c = np.concatenate(pts)
    n_layers = nz * per_cell
    H0 = 2 * radius + (n_layers - 1) * h
    gap = clearance * D
    if sides == "walls":
        # outermost spheres half a clearance off each side wall
        Lx = np.ptp(c[:, 0]) + D + gap
        c[:, 0] += radius + gap / 2 - c[:, 0].min()
        if dim == 3:
            Ly = np.ptp(c[:, 1]) + D + gap
            c[:, 1] += radius + gap / 2 - c[:, 1].min()
    else:
        Lx = nx * a
        c[:, 0] += a / 2 if kind in ("sc", "square") else a / 4
        if dim == 3:
            Ly = ny * a
            c[:, 1] += a / 2 if kind == "sc" else a / 4
    if dim == 2:
        Ly = D  # the layer depth: stress and k_eff of a monolayer
        c[:, 1] = radius
    order = np.lexsort((c[:, 0], c[:, 1], np.rint((c[:, 2] - radius) / h)))
    c = c[order]
    n = len(c)
    r = np.full(n, float(radius))
    if radius_spread:
        r = r * (1 - radius_spread * np.random.default_rng(seed).random(n))
    idx = np.arange(n) % len(materials) if material_index is None else np.asarray(material_index)
    desc = f"{kind} lattice {'x'.join(map(str, cells))}, R = {radius:g} m, clearance {clearance:g}, {sides}"
    return Packing(centres=c, radii=r, material=idx, materials=tuple(materials), Lx=float(Lx), Ly=float(Ly),
                   H0=float(H0), sides=sides, dim=dim, source=desc)
