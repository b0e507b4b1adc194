"""The geometry of a packing: sphere centres and radii at t_ref in a box between two walls.

This is the one description every packing source produces (lattices, CSV
files, LAMMPS/LIGGGHTS dumps, random packings) and every packing solver,
writer and plot consumes. Lengths in m. The cold wall is the plane z = 0,
the hot wall z = H0 at zero strain; laterally the box is periodic with
periods Lx, Ly, or bounded by frictionless, adiabatic side walls at
x = 0, Lx and y = 0, Ly. A 2-D packing (``dim = 2``) is a monolayer in the
x-z plane: every centre has the same y, the motion is in x and z only, and
Ly is the layer depth used for stress and k_eff (the mean diameter).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidScene
from ..materials import Material

SIDES = ("periodic", "walls")


@dataclass(frozen=True, eq=False)
class Packing:
    """Spheres in a box, at the reference temperature.

    ``centres``: (N, 3) m; ``radii``: (N,) m; ``material``: (N,) index into
    ``materials``; ``Lx``, ``Ly``: lateral periods or side-wall spacings (m);
    ``H0``: reference wall gap (m); ``sides``: 'periodic' or 'walls';
    ``dim``: 3, or 2 for a monolayer in the x-z plane; ``source``: where it
    came from (a file name or a lattice description), for messages.
    Arrays are read-only.
    """

    centres: np.ndarray
    radii: np.ndarray
    material: np.ndarray
    materials: tuple[Material, ...]
    Lx: float
    Ly: float
    H0: float
    sides: str = "periodic"
    dim: int = 3
    source: str = ""
    names: tuple[str, ...] = field(default=(), repr=False)

    def __post_init__(self):
        c = np.array(self.centres, dtype=float)
        r = np.array(self.radii, dtype=float)
        m = np.array(self.material, dtype=int)
        where = self.source or "packing"
        if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0:
            raise InvalidScene(f"{where}: centres must be an (N, 3) array with N >= 1, not shape {c.shape}",
                               key="packing")
        if r.shape != (len(c),) or m.shape != (len(c),):
            raise InvalidScene(f"{where}: {len(c)} centres but {r.size} radii and {m.size} material indices",
                               key="packing")
        bad = np.flatnonzero(~np.isfinite(c).all(axis=1) | ~np.isfinite(r) | ~(r > 0))
        if len(bad):
            raise InvalidScene(f"{where}: sphere {bad[0]} has a non-finite centre or a radius that is not > 0",
                               key="packing")
        if not (len(self.materials) and m.min() >= 0 and m.max() < len(self.materials)):
            raise InvalidScene(f"{where}: material indices must lie in 0..{len(self.materials) - 1}", key="packing")
        for name, v in (("Lx", self.Lx), ("Ly", self.Ly), ("H0", self.H0)):
            if not (math.isfinite(v) and v > 0):
                raise InvalidScene(f"{where}: box {name} = {v!r}; allowed: a finite length > 0 (m)", key="packing.box")
        if self.sides not in SIDES:
            raise InvalidScene(f"packing.sides = {self.sides!r}; allowed: {', '.join(SIDES)}", key="packing.sides")
        if self.dim not in (2, 3):
            raise InvalidScene(f"{where}: dim = {self.dim!r}; allowed: 2 or 3", key="packing")
        if self.dim == 2 and np.ptp(c[:, 1]) > 0:
            raise InvalidScene(f"{where}: a 2-D packing needs every y equal", key="packing")
        for a in (c, r, m):
            a.setflags(write=False)
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "material", m)

    @property
    def n(self) -> int:
        """Number of spheres."""
        return len(self.radii)

    @property
    def periodic(self) -> bool:
        return self.sides == "periodic"

    @property
    def area(self) -> float:
        """Wall area Lx Ly (m^2) that stress and k_eff are referred to (2-D: Ly is the layer depth)."""
        return self.Lx * self.Ly

    def per_particle(self, field_name: str) -> np.ndarray:
        """A material constant (E, nu, k, alpha, ...) of every sphere, from its material."""
        values = np.array([np.nan if getattr(mat, field_name) is None else getattr(mat, field_name)
                           for mat in self.materials], dtype=float)  # an optional constant (p_y) may be absent
        return values[self.material]
