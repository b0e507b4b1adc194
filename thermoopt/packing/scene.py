"""Packing scenes: a validated, frozen ``[packing]`` table with its ``[load]``, ``[solve]`` and ``[model]``.

``thermoopt.Scene.from_toml`` / ``from_dict`` return a ``PackingScene`` for a
scene with a ``[packing]`` table (INTERFACE.md, "Packings"); ``[load]``,
``[solve]`` and ``[model]`` mean what they mean for chains, with ``strain``
compressing the packing's reference height H0. Every bad key raises
``InvalidScene`` naming the key and its allowed range.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .. import contacts as contact_laws
from .. import scene as chain_scene
from ..errors import InvalidScene
from ..loads import WallLoad
from ..materials import Material
from .geometry import SIDES, Packing
from .keys import LATTICES, LATTICES_2D, PACKING_KEYS
from .lattices import lattice

#: Methods of the packing solver ([solve] method).
PACKING_METHODS = ("auto", "newton", "staggered")
#: Largest packing accepted (memory of the contact search and the sparse factorisation).
MAX_SPHERES = 2_000_000
_LIMIT_CELLS = 100_000


@dataclass(frozen=True, eq=False)
class PackingScene(WallLoad):
    """A validated packing between two walls, its load and how to solve it; frozen.

    ``packing``: the geometry at t_ref (``thermoopt.packing.Packing``); the
    load: the fields of ``loads.WallLoad``, whose ``strain`` compresses the
    packing's H0; ``contact``:
    the contact law's name. ``spec``: the validated ``[packing]`` keys (for
    the chain reduction of ``auto``); ``data``: the tables as given.
    """

    title: str
    packing: Packing
    solve_options: Mapping = field(repr=False)
    spec: Mapping = field(repr=False)
    data: Mapping = field(repr=False)
    source: str | None = field(default=None, repr=False)
    contact: str = contact_laws.DEFAULT
    sweep_table: Mapping | None = field(default=None, repr=False)
    cma_options: Mapping = field(default_factory=dict, repr=False)
    #: The [load] path entries (each some of strain, t_cold, t_hot), followed in order after the load.
    load_path: tuple = field(default=(), repr=False)
    #: The contact history (``network.ContactHistory``) a step of a load path starts from; None: unloaded.
    history: Any = field(default=None, repr=False)

    is_packing = True

    def path_states(self) -> list[tuple[float, float, float]]:
        """(strain, t_cold, t_hot) after each entry of the load path, in order (empty without a path)."""
        return chain_scene._states(self.load_path, (self.strain, self.t_cold, self.t_hot))

    @property
    def n(self) -> int:
        """Number of spheres."""
        return self.packing.n

    @property
    def H(self) -> float:
        """Wall gap (1 - strain) H0 (m)."""
        return (1 - self.strain) * self.packing.H0

    @classmethod
    def from_dict(cls, data: Mapping, source: str | None = None) -> "PackingScene":
        """Validate a packing scene (the TOML's tables); use ``thermoopt.Scene.from_dict`` for any scene."""
        return chain_scene.Scene.from_dict(data, source=source)

    @classmethod
    def from_packing(cls, packing: Packing, load: Mapping, solve: Mapping | None = None,
                     model: Mapping | None = None, title: str = "") -> "PackingScene":
        """A scene of a ready-made ``Packing`` (e.g. a random packing) with [load], [solve], [model] tables.

        ``replace`` keeps the packing and re-validates the changed tables.
        """
        if not isinstance(packing, Packing):
            raise InvalidScene(f"from_packing needs a thermoopt.packing.Packing, not {type(packing).__name__}",
                               key="packing")
        data = {"title": title, "load": dict(load), **({"solve": dict(solve)} if solve else {}),
                **({"model": dict(model)} if model else {})}
        return cls._build(data, None, packing=packing)

    @classmethod
    def _build(cls, data: dict, source: str | None, packing: Packing | None = None) -> "PackingScene":
        for name in ("load", "solve", "model"):
            chain_scene.check_keys(data.get(name, {}), name)
        if "cma" in data:
            raise InvalidScene("[cma] applies to chains; the continuum model is not defined for packings",
                               key="cma")
        if "chain" in data:
            raise InvalidScene("a scene has [chain] or [packing], not both", key="packing")
        pk = data.get("packing", {})
        for key in pk:
            if key not in PACKING_KEYS:
                raise chain_scene.unknown_key(key, "[packing]", list(PACKING_KEYS))
        if "load" not in data:
            raise InvalidScene("missing table [load] (it needs strain, t_cold, t_hot)", key="load")
        for key in ("strain", "t_cold", "t_hot"):
            if key not in data["load"]:
                raise InvalidScene(f"missing required key load.{key}: {chain_scene.SCHEMA['load'][key]}",
                                   key=f"load.{key}")
        title = data.get("title", "")
        if not isinstance(title, str):
            raise InvalidScene(f"title = {chain_scene.show_value(title)} must be a string", key="title")
        load = _load(data["load"])
        solve = dict(chain_scene.SOLVE_DEFAULTS)
        solve.update(data.get("solve", {}))
        solve = validate_packing_options(solve, prefix="solve.")
        contact = chain_scene.choose(data.get("model", {}).get("contact", contact_laws.DEFAULT), "model.contact",
                                      tuple(contact_laws.LAWS))
        packing, spec = (packing, {"sides": packing.sides}) if packing is not None else _packing(pk, source)
        alpha = packing.per_particle("alpha")
        load_path = chain_scene._load_path(data["load"].get("path", []), (load["strain"], load["t_cold"], load["t_hot"]))
        for _, t_cold, t_hot in [(None, load["t_cold"], load["t_hot"])] + chain_scene._states(
                load_path, (load["strain"], load["t_cold"], load["t_hot"])):
            chain_scene.check_thermal_change(alpha, t_cold, t_hot, load["t_ref"], False)
        law = contact_laws.get(contact)
        for name in law.material_fields:  # a constant the law needs and a material lacks: named here, not mid-solve
            missing = sorted({m.name for m in packing.materials if getattr(m, name, None) is None})
            if missing:
                raise InvalidScene(f"[model] contact = {contact!r} needs the material constant {name} (Pa), which "
                                   f"material {missing[0]!r} does not give; allowed: a material with {name} > 0, "
                                   f"e.g. an inline table {{ E = ..., nu = ..., k = ..., alpha = ..., {name} = ... }}",
                                   key="model.contact")
        frozen = chain_scene.freeze(data)
        return cls(title=title, packing=packing, solve_options=chain_scene.freeze(solve),
                   spec=chain_scene.freeze(spec), data=frozen, source=source, contact=contact,
                   sweep_table=frozen.get("sweep"), load_path=load_path, **load)

    def replace(self, overrides: Mapping[str, Any] | None = None, **dotted: Any) -> "PackingScene":
        """A new, validated scene with dotted keys changed, e.g. ``{"load.t_hot": 900}``."""
        changes = dict(overrides or {})
        changes.update({k.replace("__", "."): v for k, v in dotted.items()})
        data = chain_scene.thaw(self.data)
        for key, value in changes.items():
            chain_scene.set_dotted(data, key, value)
        if "packing" not in data:  # a scene made from_packing: same spheres, changed tables
            for name in data:
                if name not in ("title", "load", "solve", "model"):
                    raise InvalidScene(f"[{name}] cannot be set on a scene made from a Packing", key=name)
            return PackingScene._build(data, self.source, packing=self.packing)
        return chain_scene.Scene.from_dict(data, source=self.source)

    def without_sweep(self) -> "PackingScene":
        data = {k: v for k, v in chain_scene.thaw(self.data).items() if k != "sweep"}
        return chain_scene.Scene.from_dict(data, source=self.source)

    def to_dict(self) -> dict:
        """The scene's tables as given, as plain mutable dicts."""
        return chain_scene.thaw(self.data)

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        if "packing" not in self.data:
            return (_from_packing, (self.packing, self.to_dict()))
        return (chain_scene.rebuild_scene, (self.to_dict(), self.source))

    def __repr__(self) -> str:
        return f"PackingScene({self.title!r}: {self.describe()})"

    def describe(self) -> str:
        """One line: the packing, strain, wall temperatures and coefficients."""
        p = self.packing
        h = lambda v: "inf" if math.isinf(v) else f"{v:g}"
        mats = sorted({m.name for m in p.materials})
        r = f"R={p.radii[0]:g} m" if np.all(p.radii == p.radii[0]) else f"R={p.radii.min():g}..{p.radii.max():g} m"
        kind = self.spec.get("lattice") or ("file" if "file" in self.spec else "given")
        return (f"{p.dim}-D packing of N={p.n} ({kind}; {'/'.join(mats)}), {r}, "
                f"{p.sides} sides, eps={self.strain:g}, T={self.t_cold:g}->{self.t_hot:g} K, "
                f"h={h(self.h_cold)}/{h(self.h_hot)} W/m2K")


def _from_packing(packing: Packing, data: dict) -> PackingScene:
    return PackingScene._build(data, None, packing=packing)


def validate_packing_options(opts: Mapping, prefix: str = "") -> dict:
    """[solve] options of a packing: as for chains, with the packing solver's methods."""
    out = chain_scene.validate_solve_options(opts, prefix=prefix)
    if out["method"] not in PACKING_METHODS:
        raise InvalidScene(f"{prefix}method = {out['method']!r} does not solve packings; allowed: "
                           f"{', '.join(PACKING_METHODS)}", key=prefix + "method")
    return out


def _load(load: Mapping) -> dict:
    n = chain_scene.number_value
    temp = "a temperature > 0 K"
    t_cold = n(load["t_cold"], "load.t_cold", temp, lambda v: v > 0)
    out = {
        "strain": n(load["strain"], "load.strain", "0 < strain < 1", lambda v: 0 < v < 1),
        "t_cold": t_cold,
        "t_hot": n(load["t_hot"], "load.t_hot", temp, lambda v: v > 0),
        "t_ref": n(load.get("t_ref", t_cold), "load.t_ref", temp, lambda v: v > 0),
    }
    h_wall = chain_scene.h_value(load.get("h_wall", math.inf), "load.h_wall")
    out["h_cold"] = chain_scene.h_value(load["h_cold"], "load.h_cold") if "h_cold" in load else h_wall
    out["h_hot"] = chain_scene.h_value(load["h_hot"], "load.h_hot") if "h_hot" in load else h_wall
    if out["h_cold"] == 0 and out["h_hot"] == 0:
        raise InvalidScene("load.h_wall: both walls are insulating (h = 0), so the temperatures are undetermined; "
                           "allowed: h > 0 at one wall at least", key="load.h_wall")
    return out


def _materials(pk: Mapping) -> list[Material]:
    # packings take no [T, value] tables: a table is refused rather than ignored
    return chain_scene.materials_of(pk, "packing", PACKING_KEYS["materials"], PACKING_KEYS["material"])


def _packing(pk: Mapping, source: str | None) -> tuple[Packing, dict]:
    """The Packing of a [packing] table and its validated keys."""
    n = chain_scene.number_value
    sides = chain_scene.choose(pk.get("sides", "periodic"), "packing.sides", SIDES)
    if ("lattice" in pk) == ("file" in pk):
        key = "packing.lattice" if "file" not in pk else "packing.file"
        raise InvalidScene(f"{key}: [packing] needs exactly one of packing.lattice (" + ", ".join(LATTICES)
                           + ") or packing.file", key=key)
    if "file" in pk:
        for key in ("lattice", "cells", "clearance", "radius", "radius_spread", "seed"):
            if key in pk:
                raise InvalidScene(f"packing.{key} applies to lattices, not to packing.file", key=f"packing.{key}")
        mats = _materials(pk) if ("material" in pk or "materials" in pk) else []
        p = _from_file(pk, mats, sides if "sides" in pk else None, source)
        return p, {"file": pk["file"], "sides": p.sides}
    mats = _materials(pk)
    if "box" in pk:
        raise InvalidScene("packing.box applies to packing.file; a lattice sets its own box", key="packing.box")
    kind = chain_scene.choose(pk["lattice"], "packing.lattice", LATTICES)
    dim = 2 if kind in LATTICES_2D else 3
    if "cells" not in pk:
        raise InvalidScene(f"missing required key packing.cells: {PACKING_KEYS['cells']}", key="packing.cells")
    cells = pk["cells"]
    if not isinstance(cells, (list, tuple)) or len(cells) != dim:
        raise InvalidScene(f"packing.cells = {chain_scene.show_value(cells)}; allowed: {dim} integers >= 1 for a "
                           f"{kind} lattice ({'[nx, nz]' if dim == 2 else '[nx, ny, nz]'})", key="packing.cells")
    cells = [n(c, "packing.cells", f"{dim} integers, 1 <= each <= {_LIMIT_CELLS:,}",
               lambda v: 1 <= v <= _LIMIT_CELLS, integer=True) for c in cells]
    per_cell = {"sc": 1, "square": 1, "bcc": 2, "hex": 2, "fcc": 4}[kind]
    if math.prod(cells) * per_cell > MAX_SPHERES:
        raise InvalidScene(f"packing.cells = {cells} gives {math.prod(cells) * per_cell:,} spheres; allowed: at most "
                           f"{MAX_SPHERES:,}", key="packing.cells")
    if "radius" not in pk:
        raise InvalidScene(f"missing required key packing.radius: {PACKING_KEYS['radius']}", key="packing.radius")
    radius = n(pk["radius"], "packing.radius", "radius > 0 (m)", lambda v: v > 0)
    clearance = n(pk.get("clearance", 0.0), "packing.clearance", PACKING_KEYS["clearance"], lambda v: v >= 0)
    spread = n(pk.get("radius_spread", 0.0), "packing.radius_spread", "0 <= radius_spread < 0.5",
               lambda v: 0 <= v < 0.5)
    seed = n(pk.get("seed", 0), "packing.seed", "an integer >= 0", lambda v: v >= 0, integer=True)
    p = lattice(kind, cells, radius, mats, clearance=clearance, sides=sides, radius_spread=spread, seed=seed)
    spec = {"lattice": kind, "cells": cells, "radius": radius, "clearance": clearance, "sides": sides,
            "radius_spread": spread, "seed": seed, "n_materials": len(mats)}
    return p, spec


def _from_file(pk: Mapping, mats: list[Material], sides: str, source: str | None) -> Packing:
    """A packing read by ``thermoopt.packing.files`` (CSV or LAMMPS/LIGGGHTS dump)."""
    path = pk["file"]
    if not isinstance(path, str) or not path.strip():
        raise InvalidScene(f"packing.file = {chain_scene.show_value(path)}; allowed: {PACKING_KEYS['file']}",
                           key="packing.file")
    if source and not os.path.isabs(path):
        path = os.path.join(os.path.dirname(os.path.abspath(source)), path)
    try:
        from . import files
    except ImportError:
        raise InvalidScene("packing.file: the packing file readers (thermoopt.packing.files) are not installed",
                           key="packing.file") from None
    box = pk.get("box")
    if box is not None:
        if not isinstance(box, (list, tuple)) or len(box) != 3:
            raise InvalidScene(f"packing.box = {chain_scene.show_value(box)}; allowed: {PACKING_KEYS['box']}",
                               key="packing.box")
        box = [n_ for n_ in (chain_scene.number_value(b, "packing.box", PACKING_KEYS["box"], lambda v: v >= 0)
                             for b in box)]
    if len(mats) == 1 and "material" in pk:  # one material for every sphere
        table, default = None, mats[0]
    elif mats:  # a dump's types (type 1 first) or a CSV's material column by name
        is_dump = not path.lower().endswith(".csv")
        table, default = (mats if is_dump else {m.name: m for m in mats}), None
    else:
        table, default = None, None
    return files.read(path, box=box, materials=table, default_material=default, source=pk["file"], sides=sides)
