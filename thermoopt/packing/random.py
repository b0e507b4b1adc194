"""Random packings of polydisperse spheres between the two walls, and their CSV files.

Two generators, chosen by ``method``:

- ``"ls"``: the event-driven Lubachevsky-Stillinger algorithm of the
  ``spheropack`` package (optional extra ``thermoopt[pack]``): hard spheres
  grow in a box of fixed shape, walls at z = 0 and z = H0 (and side walls
  if asked), until the packing jams (spheropack's quasi-static ``Jammed``
  protocol). Jammed means the contact network spans the box: the top layer
  touches the hot wall, the contacts close to round-off (gaps ~1e-11 R).
  Equal spheres reach a packing fraction near 0.62 between walls in 3-D.
- ``"relax"`` (no extra dependency): random placement in a box about 2.5
  times too tall, then compression of the wall gap in 5 % steps, each
  followed by minimisation of a soft harmonic overlap energy (FIRE, neighbours
  by KD-tree) until the minimised energy no longer vanishes (jamming, after
  O'Hern et al., PRE 68, 011306, 2003), bisected on the gap to 1e-3. It
  returns the first jammed state: a spanning network whose contacts overlap
  by at most about 1e-3 R (contacts at t_ref; their force is the solver's
  business), rattlers left where they are. Packing fractions come out below
  the LS ones (0.59 to 0.62 for 100 to 1000 equal spheres in 3-D, periodic sides).

``"auto"`` takes ``ls`` when spheropack is installed and no fixed lateral
``box`` is asked for, else ``relax``. Both are deterministic for a seed.
The packing's ``source`` names the algorithm and the packing fraction
reached; ``packing_fraction(packing)`` computes it.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from ..errors import InvalidScene
from ..io import atomic_write
from ..materials import Material, lookup
from .geometry import SIDES, Packing
from .pairs import near_pairs, separations

METHODS = ("auto", "ls", "relax")

#: Packing fractions used to size a box before packing (the packing then decides the height).
_PHI_GUESS = {3: 0.61, 2: 0.82}


def random_packing(n: int, radius: float, spread: float = 0.0, box: Sequence[float] | None = None,
                   aspect: float = 1.0, sides: str = "periodic", seed: int = 0, *, dim: int = 3,
                   material: Material | str = "SS304", method: str = "auto") -> Packing:
    """A jammed random packing of ``n`` spheres between the walls z = 0 and z = H0.

    ``radius``: mean radius (m) at t_ref; ``spread``: radii uniform in radius * (1 +- spread),
    0 <= spread < 1, rescaled so that their mean is exactly ``radius``. The box: either ``aspect``
    = H0 / Lx (and Ly = Lx in 3-D; the size follows from n and the radii), or ``box = (Lx, Ly)``
    (m; a 2-D packing takes ``(Lx,)`` or ``(Lx, 0)``), the lateral size kept exactly, the height
    following from the packing (method ``relax`` only). ``sides``: 'periodic' or 'walls';
    ``dim``: 3, or 2 for a monolayer in x-z (Ly is then the mean diameter). ``seed`` makes it
    reproducible. ``method``: 'auto', 'ls' (spheropack) or 'relax' (see the module docstring).
    """
    n, radius, spread, aspect, seed, dim, method = _check(n, radius, spread, aspect, seed, dim, method, sides)
    mat = material if isinstance(material, Material) else lookup(material, where="material")
    rng = np.random.default_rng(seed)
    ratios = 1.0 + spread * rng.uniform(-1.0, 1.0, n)
    ratios /= ratios.mean()
    lateral = _lateral(box, dim) if box is not None else None
    if method == "auto":
        method = "ls" if lateral is None and _has_spheropack() else "relax"
    if method == "ls":
        if lateral is not None:
            raise InvalidScene("a fixed lateral box needs method = 'relax' (Lubachevsky-Stillinger grows the "
                               "spheres in a box of fixed shape: give aspect instead)", key="box")
        centres, radii, L, status = _pack_ls(ratios, aspect, sides, seed, dim)
        label = f"spheropack Lubachevsky-Stillinger ({status})"
    else:
        units = None if lateral is None else [v / radius for v in lateral]
        if units is not None and min(units) <= 2.0 * ratios.max():
            raise InvalidScene(f"box = {tuple(box)!r}: the largest sphere (diameter {2 * radius * ratios.max():.4g} m) "
                               "does not fit between the sides; allowed: lateral sizes above it", key="box")
        centres, radii, L, status = _pack_relax(ratios, aspect, units, sides, rng, dim)
        label = f"random placement + soft-sphere compression to jamming ({status})"
    scale = radius  # every length above is in units of the mean radius
    centres, radii, L = centres * scale, radii * scale, [float(v) * scale for v in L]
    Lx, Ly, H0 = L
    if dim == 2:
        centres[:, 1] = radius
        Ly = 2.0 * float(radii.mean())
    phi = _fraction(radii, Lx, Ly, H0, dim)
    source = (f"random packing: {n} spheres, spread {spread:g}, {sides} sides, {dim}-D, seed {seed}; "
              f"{label}, packing fraction {phi:.4f}")
    return Packing(centres=centres, radii=radii, material=np.zeros(n, dtype=int), materials=(mat,),
                   Lx=Lx, Ly=Ly, H0=H0, sides=sides, dim=dim, source=source, names=(mat.name,))


def packing_fraction(packing: Packing) -> float:
    """Solid volume over box volume Lx Ly H0 (2-D: disc area over Lx H0)."""
    return _fraction(packing.radii, packing.Lx, packing.Ly, packing.H0, packing.dim)


def write_csv(packing: Packing, path: str | os.PathLike) -> None:
    """Write ``packing`` as the CSV ``read_csv`` reads (x, y, z, radius, material; m, full precision),
    atomically. A comment line gives the box to pass back (``Ly = 0`` for a 2-D packing). Material
    names are the packing's labels; a material not in the library needs the scene's table to read."""
    names = packing.names if len(packing.names) == len(packing.materials) else \
        tuple(m.name for m in packing.materials)
    Lx, Ly, H0 = csv_box(packing)
    with atomic_write(path) as fh:
        fh.write(f"# box = [{Lx!r}, {Ly!r}, {H0!r}]  # m; sides = {packing.sides}\n")
        fh.write("x,y,z,radius,material\n")
        for (x, y, z), r, m in zip(packing.centres.tolist(), packing.radii.tolist(), packing.material.tolist()):
            fh.write(f"{x!r},{y!r},{z!r},{r!r},{names[m]}\n")


def csv_box(packing: Packing) -> list[float]:
    """The ``box = [Lx, Ly, H0]`` (m) a scene gives with this packing's CSV (Ly = 0 in 2-D)."""
    return [float(packing.Lx), 0.0 if packing.dim == 2 else float(packing.Ly), float(packing.H0)]


# ------------------------------------------------------------------ checks
def _check(n, radius, spread, aspect, seed, dim, method, sides):
    def number(key, value, ok, text):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                or not math.isfinite(value) or not ok(value):
            raise InvalidScene(f"{key} = {value!r} is out of range; allowed: {text}", key=key)
        return value

    n = int(number("n", n, lambda v: v >= 1 and v == int(v), "an integer >= 1"))
    radius = float(number("radius", radius, lambda v: v > 0, "a radius > 0 (m)"))
    spread = float(number("spread", spread, lambda v: 0 <= v < 1, "0 <= spread < 1"))
    aspect = float(number("aspect", aspect, lambda v: v > 0, "H0 / Lx > 0"))
    seed = int(number("seed", seed, lambda v: v >= 0 and v == int(v), "an integer >= 0"))
    if dim not in (2, 3):
        raise InvalidScene(f"dim = {dim!r}; allowed: 2 or 3", key="dim")
    if method not in METHODS:
        raise InvalidScene(f"method = {method!r}; allowed: {', '.join(METHODS)}", key="method")
    if sides not in SIDES:
        raise InvalidScene(f"sides = {sides!r}; allowed: {', '.join(SIDES)}", key="sides")
    return n, radius, spread, aspect, seed, dim, method


def _lateral(box, dim):
    try:
        values = [float(v) for v in box]
    except (TypeError, ValueError):
        values = []
    if dim == 2 and len(values) == 2 and values[1] == 0:
        values = values[:1]
    if len(values) != (1 if dim == 2 else 2) or not all(math.isfinite(v) and v > 0 for v in values):
        raise InvalidScene(f"box = {box!r}; allowed: the lateral size (Lx, Ly) in m, > 0 "
                           "((Lx,) or (Lx, 0) in 2-D); the height follows from the packing", key="box")
    return values


def _has_spheropack() -> bool:
    import importlib.util

    return importlib.util.find_spec("spheropack") is not None


def _fraction(radii, Lx, Ly, H0, dim) -> float:
    if dim == 2:
        return float(np.pi * np.sum(radii ** 2) / (Lx * H0))
    return float(4.0 / 3.0 * np.pi * np.sum(radii ** 3) / (Lx * Ly * H0))


# ------------------------------------------------------------------ Lubachevsky-Stillinger (spheropack)
def _pack_ls(ratios, aspect, sides, seed, dim):
    try:
        import spheropack as sp
    except ImportError:
        raise InvalidScene("method = 'ls' needs the spheropack package: pip install 'thermoopt[pack]' "
                           "(or use method = 'relax')", key="method") from None
    import warnings

    periodic = sides == "periodic"
    shape = [1.0, aspect] if dim == 2 else [1.0, 1.0, aspect]
    box = sp.Box(shape, periodic=[periodic] * (dim - 1) + [False])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a run that stops short is reported through its status below
        result = sp.pack(radii=ratios, container=box, density="max", seed=seed)
    if not result.success:
        raise InvalidScene(f"spheropack stopped without jamming (status {result.status!r}, packing fraction "
                           f"{result.density:.3f}); try another seed or method = 'relax'", key="method")
    to_unit = 1.0 / float(np.mean(result.radii))
    pos = np.asarray(result.positions, dtype=float) * to_unit
    centres = np.column_stack([pos[:, 0], np.zeros(len(pos)), pos[:, 1]]) if dim == 2 else pos
    L = [to_unit, to_unit if dim == 3 else 0.0, aspect * to_unit]
    return centres, np.asarray(result.radii, dtype=float) * to_unit, L, result.status


# ------------------------------------------------------------------ soft-sphere compression
def _pack_relax(ratios, aspect, lateral, sides, rng, dim, tol=1e-3):
    """Compress the wall gap until a minimised soft-overlap energy stays positive; units of the mean radius."""
    n = len(ratios)
    solid = (4.0 / 3.0 * np.pi * np.sum(ratios ** 3)) if dim == 3 else np.pi * np.sum(ratios ** 2)
    if lateral is None:
        width = (solid / (_PHI_GUESS[dim] * aspect)) ** (1.0 / dim)
        Lx, Ly = width, (width if dim == 3 else 0.0)
    else:
        Lx, Ly = lateral[0], (lateral[1] if dim == 3 else 0.0)
    Lx_, Ly_ = Lx, Ly
    area = Lx_ * (Ly_ if dim == 3 else 1.0)
    H = solid / (0.4 * _PHI_GUESS[dim] * area)
    axes = [0, 2] if dim == 2 else [0, 1, 2]
    pos = np.zeros((n, 3))
    for k, axis in enumerate(axes):
        span = H if axis == 2 else (Lx_ if axis == 0 else Ly_)
        pad = ratios if (axis == 2 or sides == "walls") else 0.0
        pos[:, axis] = pad + rng.uniform(0.0, 1.0, n) * np.maximum(span - 2 * pad, 0.0)
    energy = _Energy(ratios, Lx_, Ly_, sides, dim)
    pos, e = energy.minimise(pos, H, H)
    if e > energy.jammed:
        raise InvalidScene("could not place the spheres without overlap in the starting box; "
                           "use fewer or smaller spheres per lateral area", key="n")
    hi, hi_pos = H, pos
    lo = None
    while lo is None:  # compress in steps until jammed
        trial = hi * 0.95
        p, e = energy.minimise(hi_pos, hi, trial)
        if e > energy.jammed:
            lo, lo_pos = trial, p
        else:
            hi, hi_pos = trial, p
    while (hi - lo) > tol * hi:  # bisect to the jamming gap
        mid = 0.5 * (hi + lo)
        p, e = energy.minimise(hi_pos, hi, mid)
        if e > energy.jammed:
            lo, lo_pos = mid, p
        else:
            hi, hi_pos = mid, p
    status = f"jammed at a largest overlap of {energy.largest_overlap(lo_pos, lo):.1e} R"
    return lo_pos, ratios.copy(), [Lx_, Ly_, lo], status


class _Energy:
    """E = 1/2 sum over pairs and walls of max(overlap, 0)^2 (units of the mean radius), minimised by FIRE
    (Bitzek et al., PRL 97, 170201, 2006) on a Verlet neighbour list."""

    #: Minimised energy per sphere above which the packing is jammed (mean overlap ~1e-4 R).
    jammed_per_sphere = 1e-9
    #: FIRE steps per minimisation; a state still above the jamming energy then counts as jammed.
    max_steps = 4000
    skin = 0.3

    def __init__(self, radii, Lx, Ly, sides, dim):
        self.r, self.Lx, self.Ly, self.dim = radii, Lx, Ly, dim
        self.periodic = sides == "periodic"
        self.lengths = (Lx, Ly) if self.periodic else None
        self.axes = [0, 2] if dim == 2 else [0, 1, 2]
        self.jammed = self.jammed_per_sphere * len(radii)
        self.cutoff = 2.0 * float(radii.max())

    def forces(self, pos, pairs, H):
        """Energy and forces -dE/dx (N, 3) with the candidate ``pairs``."""
        r = self.r
        force = np.zeros_like(pos)
        e = 0.0
        if len(pairs):
            d = separations(pos, pairs, self.lengths, self.dim)
            dist = np.linalg.norm(d, axis=1)
            delta = r[pairs[:, 0]] + r[pairs[:, 1]] - dist
            on = delta > 0
            if on.any():
                p, d, dist, delta = pairs[on], d[on], dist[on], delta[on]
                e += 0.5 * float(np.sum(delta ** 2))
                f = (delta / np.maximum(dist, 1e-300))[:, None] * d  # pushes j away from i
                for axis in self.axes:
                    force[:, axis] -= np.bincount(p[:, 0], f[:, axis], len(r))
                    force[:, axis] += np.bincount(p[:, 1], f[:, axis], len(r))
        walls = [(2, H)]
        if not self.periodic:
            walls += [(0, self.Lx)] + ([(1, self.Ly)] if self.dim == 3 else [])
        for axis, hi in walls:
            below = np.maximum(r - pos[:, axis], 0.0)
            above = np.maximum(pos[:, axis] + r - hi, 0.0)
            e += 0.5 * float(np.sum(below ** 2) + np.sum(above ** 2))
            force[:, axis] += below - above
        return e, force

    def minimise(self, pos, H_from, H):
        """The relaxed positions and energy at wall gap H, starting from ``pos`` (at gap H_from) squeezed
        affinely, which keeps the spheres in order and the minimiser's work small."""
        x = pos.copy()
        x[:, 2] *= H / H_from
        v = np.zeros_like(x)
        dt, dt_max, alpha, since = 0.05, 0.5, 0.1, 0
        pairs, anchor = near_pairs(x, self.cutoff + self.skin, self.lengths, self.dim), x.copy()
        e, f = self.forces(x, pairs, H)
        previous = np.inf
        for step in range(self.max_steps):
            # only jammed or not matters: stop once that is clear (well below the bound, or stalled above it)
            if e < 1e-3 * self.jammed or np.abs(f).max() < 1e-12:
                break
            if step % 250 == 0:
                if e > self.jammed and e > 0.98 * previous:
                    break
                previous = e
            power = float(np.sum(f * v))
            if power > 0:
                fn, vn = np.linalg.norm(f), np.linalg.norm(v)
                v = (1 - alpha) * v + alpha * vn * f / max(fn, 1e-300)
                since += 1
                if since > 5:
                    dt, alpha = min(dt * 1.1, dt_max), alpha * 0.99
            else:
                v[:] = 0.0
                dt, alpha, since = dt * 0.5, 0.1, 0
            v += dt * f
            x += dt * v
            if np.abs(x - anchor).max() > 0.5 * self.skin:
                pairs, anchor = near_pairs(x, self.cutoff + self.skin, self.lengths, self.dim), x.copy()
            e, f = self.forces(x, pairs, H)
        if self.periodic:
            x[:, 0] = np.mod(x[:, 0], self.Lx)
            if self.dim == 3:
                x[:, 1] = np.mod(x[:, 1], self.Ly)
        return x, e

    def largest_overlap(self, pos, H) -> float:
        pairs = near_pairs(pos, self.cutoff, self.lengths, self.dim)
        worst = 0.0
        if len(pairs):
            d = separations(pos, pairs, self.lengths, self.dim)
            worst = float((self.r[pairs[:, 0]] + self.r[pairs[:, 1]] - np.linalg.norm(d, axis=1)).max())
        return max(worst, float(np.max(self.r - pos[:, 2])), float(np.max(pos[:, 2] + self.r - H)))
