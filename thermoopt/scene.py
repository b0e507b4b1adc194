"""Scenes: what is solved. A validated, frozen description of one chain and its load.

A scene is built from the TOML tables of INTERFACE.md (``Scene.from_toml`` /
``Scene.from_dict``); every key is checked against its allowed range and the
result cannot be changed afterwards (``replace`` makes a new, re-validated one).
"""
from __future__ import annotations

import copy
import math
import numbers
import os
import reprlib
import stat
import tomllib
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from . import contacts as contact_laws, properties, registry
from .errors import InvalidCombination, InvalidScene
from .hints import nearest
from .loads import WallLoad
from .materials import LIBRARY, Material, RANGES, lookup, temperature_dependent
from .packing.keys import PACKING_KEYS

METHODS = ("auto", "newton", "kinsol", "ipopt", "staggered", "reduced", "scipy")
CONTINUATION = ("auto", "none", "dT", "strain")
CMA_CONSTANTS = ("paper", "derived")
CMA_CONDUCTIVITY = ("batchelor", "chan-tien", "siu-lee")
PROPERTIES = ("constant", "temperature")
#: [model] keys of chain scenes only (a packing refuses them as unknown rather than ignoring them).
CHAIN_MODEL_KEYS = {"properties": "material properties: 'constant' (default, the paper's) or 'temperature' (the "
                                  "library's handbook tables of E, k, alpha, p_y as functions of T)"}

#: Every key a scene file may hold, per table; None marks a free-form table.
SCHEMA: dict[str, dict[str, str] | None] = {
    # the model's numbers (radius, E, nu, k, alpha; strain, temperatures, h) come from the parameter registry
    "chain": {
        "n": "number of spheres, an integer, 1 <= n <= 10,000,000",
        "radius": registry.BY_KEY["chain.radius"].allowed,
        "material": "a library name (SS304, Al, PTFE) or an inline table {E, nu, k, alpha[, p_y]}",
        "materials": "per-particle names or inline tables, repeated to length n",
        **{k: v for k, v in registry.schema("chain").items() if k != "radius"},
    },
    "load": {
        **registry.schema("load"),
        "path": "a list of tables, each changing some of strain, t_cold, t_hot, followed in order after the load",
    },
    "solve": {
        "method": "one of " + ", ".join(METHODS),
        "tol": "tolerance on the scaled per-particle residual, 1e-15 <= tol <= 1e-3",
        "max_iter": "iteration limit, an integer, 1 <= max_iter <= 100000",
        "continuation": "one of " + ", ".join(CONTINUATION),
        "validity": "bound on a/R above which a validity warning is given, > 0",
    },
    "model": {
        "contact": "contact law of every contact: " + ", ".join(contact_laws.LAWS) + " (default hertz)",
    },
    "cma": {
        "c_sigma": "stress constant: 'paper' (0.306), 'derived' (1/6) or a number > 0",
        "conductivity": "effective conductivity fit: " + ", ".join(CMA_CONDUCTIVITY),
    },
    "packing": PACKING_KEYS,  # a packing scene instead of [chain] (thermoopt.packing.scene)
    "sweep": None,
}
TOP_LEVEL = {"title"} | set(SCHEMA)
REQUIRED = {"chain": ("n", "radius"), "load": ("strain", "t_cold", "t_hot")}

SOLVE_DEFAULTS = {
    "method": "auto",
    "tol": 1e-10,
    "max_iter": 100,
    "continuation": "auto",
    "validity": 0.1,
}
CMA_DEFAULTS = {"c_sigma": "paper", "conductivity": "batchelor"}


#: Largest chain accepted: the arrays of a longer one no longer fit comfortably in memory.
MAX_N = 10_000_000
#: Bound on the relative thermal change of any radius, |alpha (T - t_ref)|, over
#: the temperatures between the walls: beyond it "small strain" is meaningless.
MAX_THERMAL_CHANGE = 0.5

_LIBRARY_HINT = "a library name (" + ", ".join(LIBRARY) + ") or an inline table {E, nu, k, alpha}"


def show_value(value: Any) -> str:
    """A value for an error message: repr, shortened so a message stays one line."""
    return _REPR.repr(value)


_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxdict = 40, 40, 6, 4


def _home_of(key: str) -> str | None:
    """The table whose schema holds ``key``, if any (for 'it belongs in [load]' hints)."""
    for table, keys in SCHEMA.items():
        if keys and key in keys:
            return table
    return None


def unknown_key(key: Any, where: str, allowed, prefix: str | None = None) -> InvalidScene:
    """The error for an unknown key: nearest valid name, or the table it belongs to.

    ``where`` is "[table]" or a dotted key such as "chain.material"; the
    error's ``key`` is ``prefix`` + the name (default: where's dotted form).
    """
    name = str(key)
    if prefix is None:
        prefix = (where.strip("[]") if where.startswith("[") else where) + "."
    hint = nearest(name, allowed)
    home = _home_of(name)
    text = f"unknown key {name!r} in {where}"
    if hint:
        text += f"; did you mean '{hint}'?"
    elif home:
        text += f"; it belongs in [{home}]"
    return InvalidScene(text + f" (allowed: {', '.join(map(str, allowed))})", key=prefix + name)


def number_value(value: Any, key: str, allowed: str, ok, integer: bool = False) -> float:
    """``value`` as a float (or int) in its allowed range; InvalidScene naming ``key`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidScene(f"{key} = {show_value(value)} is not a number; allowed: {allowed}", key=key)
    if integer:
        if isinstance(value, numbers.Integral):
            v = int(value)
        else:
            f = float(value)
            if not f.is_integer():
                raise InvalidScene(f"{key} = {show_value(value)} is not an integer; allowed: {allowed}", key=key)
            v = int(f)
    else:
        try:
            v = float(value)
        except OverflowError:  # an int beyond double range
            v = math.inf if value > 0 else -math.inf
        if not math.isfinite(v):
            raise InvalidScene(f"{key} = {show_value(value)} is not a finite number; allowed: {allowed}", key=key)
    if not ok(v):
        raise InvalidScene(f"{key} = {show_value(value)} is out of range; allowed: {allowed}", key=key)
    return v


def choose(value: Any, key: str, choices, extra: str = "") -> str:
    """The one of ``choices`` that ``value`` names (any case), else InvalidScene with the nearest one."""
    if isinstance(value, str):
        for c in choices:
            if value.strip().lower() == c.lower():
                return c
    hint = nearest(value, choices) if isinstance(value, str) else None
    raise InvalidScene(f"{key} = {show_value(value)}" + (f" (did you mean '{hint}'?)" if hint else "")
                       + f"; allowed: {', '.join(choices)}{extra}", key=key)


INF_WORDS = ("inf", "infinite", "infinity", "perfect")


def h_value(value: Any, key: str) -> float:
    allowed = "h >= 0 (W/(m^2 K)) or 'inf' for a perfectly conducting wall"
    if isinstance(value, str):
        if value.strip().lower() in INF_WORDS:
            return math.inf
        raise InvalidScene(f"{key} = {show_value(value)} is not a number; allowed: {allowed}", key=key)
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and value == math.inf:
        return math.inf
    return number_value(value, key, allowed, lambda v: v >= 0)


_MATERIAL_KEYS = ("E", "nu", "k", "alpha", "p_y", "name")
#: The load keys a path entry may change.
PATH_KEYS = ("strain", "t_cold", "t_hot")


def _material(value: Any, where: str, tables_ok: bool = False) -> Material:
    """A Material from a library name or an inline table; ``tables_ok``: its constants may be [T, value]
    tables (chain scenes; elsewhere, e.g. packings, a table is refused rather than ignored)."""
    if isinstance(value, str):
        return lookup(value, where)
    if isinstance(value, Mapping):
        for key in value:
            if key not in _MATERIAL_KEYS:
                raise unknown_key(key, where, _MATERIAL_KEYS)
        missing = [f for f in ("E", "nu", "k", "alpha") if f not in value]
        if missing:
            raise InvalidScene(f"{where} is missing {', '.join(missing)} (an inline material needs E, nu, k, alpha; "
                               f"allowed: {'; '.join(RANGES[f][1] for f in missing)})", key=f"{where}.{missing[0]}")
        vals, tables = {}, []
        for f in ("E", "nu", "k", "alpha", "p_y"):
            if f not in value:
                continue
            if isinstance(value[f], (list, tuple)):  # a table of [T, value] pairs
                if not tables_ok:
                    raise InvalidScene(f"{where}.{f} is a table; temperature-dependent properties are supported in "
                                       f"[chain] scenes only; allowed here: {RANGES[f][1]}", key=f"{where}.{f}")
                tab = properties.parse(value[f], f"{where}.{f}", RANGES[f][0], RANGES[f][1])
                tables.append((f, tab))
                vals[f] = tab.v[0]
            else:
                vals[f] = number_value(value[f], f"{where}.{f}", RANGES[f][1], RANGES[f][0])
        name = value.get("name", "custom")
        if not isinstance(name, str):
            raise InvalidScene(f"{where}.name = {show_value(name)} must be a string", key=f"{where}.name")
        return Material(name=name, tables=tuple(tables), **vals)
    extra = "; for one material per particle use chain.materials" if isinstance(value, list) else ""
    raise InvalidScene(f"{where} = {show_value(value)} is not a material; allowed: {_LIBRARY_HINT}{extra}", key=where)


def materials_of(table: Mapping, name: str, many: str, one: str, tables_ok: bool = False) -> list[Material]:
    """The materials of a [chain] or [packing] table (``name``): its ``material`` or its ``materials`` list.

    ``many`` and ``one`` say what ``materials`` and ``material`` allow (the
    error messages); ``tables_ok`` as for ``_material``. Raises InvalidScene.
    """
    if "material" in table and "materials" in table:
        raise InvalidScene(f"give {name}.material or {name}.materials, not both", key=f"{name}.materials")
    if "materials" in table:
        spec = table["materials"]
        if not isinstance(spec, (list, tuple)) or not spec:
            raise InvalidScene(f"{name}.materials = {show_value(spec)}; allowed: {many}", key=f"{name}.materials")
        return [_material(m, f"{name}.materials[{i}]", tables_ok) for i, m in enumerate(spec)]
    if "material" in table:
        return [_material(table["material"], f"{name}.material", tables_ok)]
    raise InvalidScene(f"missing required key {name}.material (or {name}.materials): {one}", key=f"{name}.material")


def check_keys(table: Mapping, name: str, extra: Mapping | None = None) -> None:
    allowed = {**SCHEMA[name], **(extra or {})}
    for key in table:
        if key not in allowed:
            raise unknown_key(key, f"[{name}]", allowed)


# ------------------------------------------------------------ frozen tables
def _blocked(self, *args, **kwargs):
    raise TypeError("a Scene is frozen after validation; use scene.replace({'table.key': value}) "
                    "for a changed, re-validated copy")


class _ReadOnly:
    """How both read-only containers copy: ``copy.copy`` is the object itself (it cannot change),
    ``copy.deepcopy`` plain, mutable dicts and lists (a copy is yours to change), and a pickle
    rebuilds the read-only container from a shallow plain copy (``_plain``: dict or list)."""

    __slots__ = ()
    _plain: type = object

    def __reduce__(self):
        return (type(self), (self._plain(self),))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return thaw(self)


class FrozenDict(_ReadOnly, dict):
    """A read-only dict: the tables of a validated Scene.

    Reading works as for any dict; changing raises TypeError. Copies as ``_ReadOnly``.
    """

    __slots__ = ()
    _plain = dict
    __setitem__ = __delitem__ = __ior__ = clear = pop = popitem = setdefault = update = _blocked


class FrozenList(_ReadOnly, list):
    """A read-only list (see FrozenDict)."""

    __slots__ = ()
    _plain = list
    __setitem__ = __delitem__ = __iadd__ = __imul__ = _blocked
    append = extend = insert = pop = remove = clear = sort = reverse = _blocked


def frozen_array(a: np.ndarray) -> np.ndarray:
    """A read-only view of a private read-only copy of ``a``: numpy refuses to make a view writable
    while its base is not, so ``setflags(write=True)`` on a scene's array raises instead of
    letting the scene (and answers cached for it) change behind its back."""
    owner = np.array(a, copy=True)
    owner.setflags(write=False)
    view = owner.view()
    view.setflags(write=False)
    return view


def is_frozen(a: np.ndarray) -> bool:
    """True while neither ``a`` nor any array it is a view of can be written."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return True


def freeze(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return FrozenDict({k: freeze(v) for k, v in obj.items()})
    if isinstance(obj, (list, tuple, np.ndarray)):
        return FrozenList(freeze(v) for v in (obj.tolist() if isinstance(obj, np.ndarray) else obj))
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def thaw(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: thaw(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [thaw(v) for v in obj]
    return copy.deepcopy(obj)


@dataclass(frozen=True, eq=False)
class Scene(WallLoad):
    """A validated chain between two walls, and how to solve it; frozen after validation.

    Arrays are per particle, cold wall first, read-only: ``radius`` (m, at
    ``t_ref``), ``E`` (Pa), ``nu``, ``k`` (W/(m K)), ``alpha`` (1/K). Loads:
    the fields of ``loads.WallLoad`` (strain, t_cold, t_hot, t_ref, h_cold, h_hot).
    ``contact``: the contact law's name ([model] contact, default ``hertz``);
    ``p_y`` (Pa): each particle's limiting contact pressure (NaN where its
    material has none); ``load_path``: the [load] path entries, each a
    mapping of some of strain, t_cold, t_hot (``path_states`` gives the
    loads they lead to).
    ``solve_options``, ``cma_options``, ``sweep_table`` and ``data`` (the
    tables as given) are read-only mappings. ``replace`` makes a changed,
    re-validated copy.
    """

    title: str
    n: int
    radius: np.ndarray
    E: np.ndarray
    nu: np.ndarray
    k: np.ndarray
    alpha: np.ndarray
    material_names: tuple[str, ...]
    p_y: np.ndarray = field(repr=False)
    load_path: tuple = field(repr=False)
    solve_options: Mapping = field(repr=False)
    cma_options: Mapping = field(repr=False)
    sweep_table: Mapping | None = field(repr=False)
    data: Mapping = field(repr=False)
    source: str | None = field(default=None, repr=False)
    contact: str = contact_laws.DEFAULT
    #: tabulated properties ((field, per-particle Table or None), ...); empty: every property constant
    tables: tuple = field(default=(), repr=False)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> "Scene":
        """Read and validate a scene file (TOML, INTERFACE.md).

        Raises InvalidScene (one line, naming the file, the key and its
        allowed range) for a missing, unreadable, empty or malformed file and
        for any key that is unknown, missing or out of range.
        """
        try:
            p = os.fspath(path)
        except TypeError:
            raise InvalidScene(f"a scene file path must be a string or path, not {type(path).__name__}") from None
        if not os.path.exists(p):
            raise InvalidScene(f"scene file not found: {p}")
        if os.path.isdir(p):
            raise InvalidScene(f"{p} is a directory, not a scene file")
        raw = _read_scene_file(p)
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise InvalidScene("not a text (UTF-8) file; a scene is a TOML file", source=p) from None
        if not text.strip():
            raise InvalidScene("the scene file is empty; it needs [chain] and [load] tables", source=p)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InvalidScene(f"TOML syntax error: {exc}", source=p) from None
        except RecursionError:
            raise InvalidScene(f"TOML nested too deeply to read; allowed: tables and lists nested at most "
                               f"{MAX_DEPTH} deep", source=p) from None
        if not data:
            raise InvalidScene("the scene file is empty (only comments); it needs [chain] and [load] tables",
                               source=p)
        try:
            return cls.from_dict(data, source=p)
        except InvalidScene as exc:
            if exc.source is None:
                raise type(exc)(exc.detail, key=exc.key, source=p) from None
            raise

    @classmethod
    def from_dict(cls, data: Mapping, source: str | None = None) -> "Scene":
        """Validate a scene given as nested tables with the TOML file's keys.

        ``source`` (a file name) prefixes error messages. Raises InvalidScene.
        """
        if not isinstance(data, Mapping):
            raise InvalidScene(f"a scene must be a table of tables, not {type(data).__name__}", source=source)
        _check_depth(data, source)
        data = copy.deepcopy(dict(data))
        for key in data:
            if key not in TOP_LEVEL:
                home = _home_of(str(key))
                hint = nearest(str(key), TOP_LEVEL)
                raise InvalidScene(
                    f"unknown table {str(key)!r}" + (f"; did you mean '{hint}'?" if hint else "")
                    + (f"; '{key}' belongs in [{home}]" if home and not hint else "")
                    + f" (allowed: {', '.join(sorted(TOP_LEVEL))})", key=str(key), source=source)
        for name in SCHEMA:
            if name in data and not isinstance(data[name], Mapping):
                raise InvalidScene(f"[{name}] must be a table, not {show_value(data[name])}", key=name, source=source)
        try:
            if "packing" in data:
                from .packing.scene import PackingScene

                return PackingScene._build(data, source)
            return cls._build(data, source)
        except InvalidScene as exc:
            if exc.source is None and source is not None:
                raise type(exc)(exc.detail, key=exc.key, source=source) from None
            raise

    @classmethod
    def _build(cls, data: dict, source: str | None) -> "Scene":
        for name in ("chain", "load", "solve", "cma", "model"):
            check_keys(data.get(name, {}), name, CHAIN_MODEL_KEYS if name == "model" else None)
        for name, keys in REQUIRED.items():
            if name not in data:
                extra = " (or a [packing] table instead)" if name == "chain" else ""
                raise InvalidScene(f"missing table [{name}] (it needs {', '.join(keys)}){extra}", key=name)
            for key in keys:
                if key not in data[name]:
                    raise InvalidScene(f"missing required key {name}.{key}: {SCHEMA[name][key]}",
                                       key=f"{name}.{key}")
        title = data.get("title", "")
        if not isinstance(title, str):
            raise InvalidScene(f"title = {show_value(title)} must be a string", key="title")

        chain, load = data["chain"], data["load"]
        n = number_value(chain["n"], "chain.n", f"an integer, 1 <= n <= {MAX_N:,}", lambda v: 1 <= v <= MAX_N,
                    integer=True)
        radius = _radii(chain["radius"], n)

        mats = materials_of(chain, "chain", "a non-empty list of library names or inline tables, repeated to "
                            "length n", _LIBRARY_HINT, tables_ok=True)
        idx = np.arange(n) % len(mats)  # chain.materials repeats along the chain
        props = choose(data.get("model", {}).get("properties", "constant"), "model.properties",
                        PROPERTIES)
        if props == "temperature":
            mats = [temperature_dependent(m, "chain.material" if "material" in chain else f"chain.materials[{i}]")
                    for i, m in enumerate(mats)]
        arrays, tabled = {}, {}
        for f in ("E", "nu", "k", "alpha", "p_y"):
            if f in chain and isinstance(chain[f], (list, tuple)):  # one table for every particle
                tab = properties.parse(chain[f], f"chain.{f}", RANGES[f][0], RANGES[f][1])
                tabled[f] = ((tab,) * n, [f"chain.{f}"] * n)
                arrays[f] = np.full(n, tab.v[0])
            elif f in chain:
                arrays[f] = np.full(n, number_value(chain[f], f"chain.{f}", RANGES[f][1], RANGES[f][0]))
            else:
                arrays[f] = np.array([math.nan if getattr(m, f) is None else getattr(m, f) for m in mats],
                                     dtype=float)[idx]
                if any(m.table(f) is not None for m in mats):
                    wheres = ["chain.material" if "material" in chain else f"chain.materials[{int(i)}]"
                              for i in idx]
                    tabled[f] = (tuple(mats[int(i)].table(f) for i in idx), [f"{w}.{f}" for w in wheres])
        names = tuple(mats[i].name for i in idx) if len(mats) > 1 else (mats[0].name,) * n

        strain = number_value(load["strain"], "load.strain", "0 < strain < 1", lambda v: 0 < v < 1)
        temp = "a temperature > 0 K"
        t_cold = number_value(load["t_cold"], "load.t_cold", temp, lambda v: v > 0)
        t_hot = number_value(load["t_hot"], "load.t_hot", temp, lambda v: v > 0)
        t_ref = number_value(load.get("t_ref", t_cold), "load.t_ref", temp, lambda v: v > 0)
        h_wall = h_value(load.get("h_wall", math.inf), "load.h_wall")
        h_cold = h_value(load["h_cold"], "load.h_cold") if "h_cold" in load else h_wall
        h_hot = h_value(load["h_hot"], "load.h_hot") if "h_hot" in load else h_wall
        if h_cold == 0 and h_hot == 0:
            which = "load.h_wall" if "h_cold" not in load and "h_hot" not in load else "load.h_cold, load.h_hot"
            raise InvalidCombination(f"{which}: both walls are insulating (h = 0), so the temperatures are undetermined; "
                               "allowed: h > 0 at one wall at least", key="load.h_wall")
        tables = _tables(tabled, arrays, t_cold, t_hot, t_ref)
        check_thermal_change(arrays["alpha"], t_cold, t_hot, t_ref, "alpha" in chain, tables)

        solve = dict(SOLVE_DEFAULTS)
        solve.update(data.get("solve", {}))
        solve = validate_solve_options(solve, prefix="solve.")
        cma = dict(CMA_DEFAULTS)
        cma.update(data.get("cma", {}))
        if isinstance(cma["c_sigma"], str) or isinstance(cma["c_sigma"], bool):
            cma["c_sigma"] = choose(cma["c_sigma"], "cma.c_sigma", CMA_CONSTANTS, " or a number > 0")
        else:
            cma["c_sigma"] = number_value(cma["c_sigma"], "cma.c_sigma", "'paper', 'derived' or a number > 0",
                                     lambda v: v > 0)
        cma["conductivity"] = choose(cma["conductivity"], "cma.conductivity", CMA_CONDUCTIVITY)
        contact = choose(data.get("model", {}).get("contact", contact_laws.DEFAULT), "model.contact",
                          tuple(contact_laws.LAWS))
        _check_law_fields(contact, arrays, mats, idx, chain)
        load_path = _load_path(load.get("path", []), (strain, t_cold, t_hot))
        for s_, tc, th in _states(load_path, (strain, t_cold, t_hot)):
            check_thermal_change(arrays["alpha"], tc, th, t_ref, "alpha" in chain, tables)
            _tables(tabled, None, tc, th, t_ref, where="a load.path state's ")
        arrays = {f: frozen_array(a) for f, a in arrays.items()}
        radius = frozen_array(radius)
        frozen = freeze(data)
        scene = cls(title=title, n=n, radius=radius, material_names=names, strain=strain,
                    t_cold=t_cold, t_hot=t_hot, t_ref=t_ref, h_cold=h_cold, h_hot=h_hot,
                    solve_options=freeze(solve), cma_options=freeze(cma), sweep_table=frozen.get("sweep"),
                    data=frozen, source=source, contact=contact, load_path=load_path, tables=tables, **arrays)
        _check_magnitudes(scene)
        return scene

    # ------------------------------------------------------------ derived
    @property
    def L0(self) -> float:
        """Reference gap between the walls, sum of diameters (m)."""
        return float(2 * self.radius.sum())

    @property
    def uniform(self) -> bool:
        """One material and one radius along the whole chain."""
        return all(np.all(a == a[0]) for a in (self.radius, self.E, self.nu, self.k, self.alpha))

    def path_states(self) -> list[tuple[float, float, float]]:
        """(strain, t_cold, t_hot) after each entry of the load path, in order (empty without a path)."""
        return _states(self.load_path, (self.strain, self.t_cold, self.t_hot))

    def replace(self, overrides: Mapping[str, Any] | None = None, **dotted: Any) -> "Scene":
        """A new, validated scene with dotted keys changed, e.g. ``{"load.t_hot": 900}``.

        Keyword form: ``scene.replace(load__t_hot=900)``. Raises InvalidScene
        for an unknown key or a value out of range.
        """
        changes = dict(overrides or {})
        changes.update({k.replace("__", "."): v for k, v in dotted.items()})
        data = thaw(self.data)
        for key, value in changes.items():
            set_dotted(data, key, value)
        return Scene.from_dict(data, source=self.source)

    def without_sweep(self) -> "Scene":
        """The same scene without its [sweep] table."""
        data = {k: v for k, v in thaw(self.data).items() if k != "sweep"}
        return Scene.from_dict(data, source=self.source)

    def to_dict(self) -> dict:
        """The scene's tables, as given (plus nothing invented), as plain mutable dicts."""
        return thaw(self.data)

    # a Scene is immutable: copies are the scene itself; pickling re-validates
    def __copy__(self) -> "Scene":
        return self

    def __deepcopy__(self, memo) -> "Scene":
        return self

    def __reduce__(self):
        return (rebuild_scene, (self.to_dict(), self.source))

    def __repr__(self) -> str:
        return f"Scene({self.title!r}: {self.describe()})"

    def describe(self) -> str:
        """One line: N, material, radius, strain, wall temperatures and coefficients."""
        mat = self.material_names[0] if len(set(self.material_names)) == 1 else "mixed"
        h = lambda v: "inf" if math.isinf(v) else f"{v:g}"
        r = f"R={self.radius[0]:g} m" if np.all(self.radius == self.radius[0]) else \
            f"R={self.radius.min():g}..{self.radius.max():g} m"
        return (f"N={self.n} {mat}, {r}, eps={self.strain:g}, "
                f"T={self.t_cold:g}->{self.t_hot:g} K, h={h(self.h_cold)}/{h(self.h_hot)} W/m2K")


#: Largest scene file read (bytes): a chain of 10 million listed radii fits; /dev/zero does not.
MAX_SCENE_BYTES = 256 * 2**20
#: Deepest nesting of tables and lists in a scene (a [sweep] range of a per-particle list needs 4).
MAX_DEPTH = 32


def _read_scene_file(p: str) -> bytes:
    """The bytes of a regular file of at most MAX_SCENE_BYTES; a device, FIFO or socket is refused unread
    (opened without blocking, so a FIFO with no writer cannot hang us)."""
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InvalidScene(f"cannot read scene file {p}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InvalidScene(f"{p} is not a regular file (a device, FIFO or socket); a scene is a TOML file")
        if st.st_size > MAX_SCENE_BYTES:
            raise InvalidScene(f"{p} is {st.st_size:,} bytes; allowed: a scene file of at most "
                               f"{MAX_SCENE_BYTES:,} bytes")
        try:
            raw = fh.read(MAX_SCENE_BYTES + 1)
        except OSError as exc:
            raise InvalidScene(f"cannot read scene file {p}: {exc.strerror or exc}") from None
    if len(raw) > MAX_SCENE_BYTES:  # it grew while we read
        raise InvalidScene(f"{p} is more than {MAX_SCENE_BYTES:,} bytes; allowed: a scene file of at most "
                           f"{MAX_SCENE_BYTES:,} bytes")
    return raw


def _check_depth(data: Mapping, source: str | None) -> None:
    """Refuse nesting deeper than MAX_DEPTH before anything recursive (deepcopy, freezing) meets it."""
    stack = [(data, 0, "")]
    while stack:
        obj, depth, where = stack.pop()
        if depth > MAX_DEPTH:
            raise InvalidScene(f"{where or 'the scene'} is nested more than {MAX_DEPTH} deep; allowed: tables and "
                               f"lists nested at most {MAX_DEPTH} deep", key=where.split("[")[0] or None,
                               source=source)
        if isinstance(obj, Mapping):
            stack.extend((v, depth + 1, f"{where}.{k}" if where else str(k)) for k, v in obj.items())
        elif isinstance(obj, (list, tuple)):
            stack.extend((v, depth + 1, f"{where}[{i}]") for i, v in enumerate(obj))


def _tables(tabled: dict, arrays: dict | None, t_cold: float, t_hot: float, t_ref: float,
            where: str = "") -> tuple:
    """The scene's tabulated properties ((field, per-particle (Table, value at t_ref) or None), ...), each
    checked to cover the wall temperatures and t_ref; ``arrays`` (if given) get each tabulated property's
    value at t_ref (the parameter slot that scales its table)."""
    out = []
    temps = {f"{where}load.t_cold": t_cold, f"{where}load.t_hot": t_hot, "load.t_ref": t_ref}
    for f, (per, keys) in tabled.items():
        seen = set()
        for tab, key in zip(per, keys):
            if tab is not None and id(tab) not in seen:
                seen.add(id(tab))
                properties.check_covers(tab, key, temps)
                if float(tab.value(t_ref)) == 0:
                    raise InvalidScene(f"{key} is 0 at load.t_ref = {t_ref:g} K; allowed: a table whose value "
                                       "at t_ref is non-zero (it is the table's scale)", key=key)
        if arrays is not None:
            arrays[f] = np.array([arrays[f][i] if tab is None else float(tab.value(t_ref))
                                  for i, tab in enumerate(per)])
        out.append((f, tuple(None if tab is None else (tab, float(tab.value(t_ref))) for tab in per)))
    return tuple(out)


def rebuild_scene(data: dict, source: str | None) -> Scene:
    return Scene.from_dict(data, source=source)


def _check_law_fields(contact: str, arrays: dict, mats: list, idx, chain: Mapping) -> None:
    """Every material constant the contact law needs (e.g. p_y) is known for every particle."""
    for f in contact_laws.get(contact).material_fields:
        missing = np.flatnonzero(~np.isfinite(arrays[f]))
        if len(missing):
            m = mats[int(idx[missing[0]])]
            where = "chain.material" if "material" in chain else f"chain.materials[{int(idx[missing[0]])}]"
            raise InvalidScene(f"{where}.{f} is missing: model.contact = {contact!r} needs the material constant "
                               f"{f} (Pa, > 0) of every particle and {m.name} has none; add it to the inline "
                               f"material or set chain.{f}", key=f"{where}.{f}")


def _load_path(spec: Any, start: tuple) -> tuple:
    """The validated load.path entries, each a frozen mapping of some of strain, t_cold, t_hot."""
    if not isinstance(spec, (list, tuple)):
        raise InvalidScene(f"load.path = {show_value(spec)} is not a list; allowed: a list of tables such as "
                           "[{ t_hot = 900.0 }, { t_hot = 300.0 }]", key="load.path")
    out = []
    for i, entry in enumerate(spec):
        where = f"load.path[{i}]"
        if not isinstance(entry, Mapping) or not entry:
            raise InvalidScene(f"{where} = {show_value(entry)}; allowed: a table changing some of "
                               f"{', '.join(PATH_KEYS)}", key=where)
        vals = {}
        for key, value in entry.items():
            if key not in PATH_KEYS:
                raise unknown_key(key, where, PATH_KEYS, prefix=where + ".")
            if key == "strain":
                vals[key] = number_value(value, f"{where}.strain", "0 < strain < 1", lambda v: 0 < v < 1)
            else:
                vals[key] = number_value(value, f"{where}.{key}", "a temperature > 0 K", lambda v: v > 0)
        out.append(FrozenDict(vals))
    return tuple(out)


def _states(entries, start: tuple) -> list[tuple[float, float, float]]:
    state = dict(zip(PATH_KEYS, start))
    out = []
    for e in entries:
        state.update(e)
        out.append(tuple(state[k] for k in PATH_KEYS))
    return out


def _radii(r: Any, n: int) -> np.ndarray:
    """Reference radii (m), one per particle, from a number or a list of n."""
    if isinstance(r, (list, tuple, np.ndarray)):
        r = list(np.asarray(r).ravel().tolist()) if isinstance(r, np.ndarray) else list(r)
        if len(r) != n:
            raise InvalidScene(f"chain.radius has {len(r)} entries but chain.n = {n}; allowed: one radius > 0 (m) "
                               "or a list of n", key="chain.radius")
        return np.array([number_value(v, f"chain.radius[{i}]", "radius > 0 (m)", lambda v: v > 0)
                         for i, v in enumerate(r)])
    return np.full(n, number_value(r, "chain.radius", "radius > 0 (m), or a list of n", lambda v: v > 0))


def check_thermal_change(alpha: np.ndarray, t_cold: float, t_hot: float, t_ref: float, override: bool,
                          tables: tuple = ()) -> None:
    """Every radius changes by less than MAX_THERMAL_CHANGE between the wall temperatures.

    Particle temperatures lie between the walls' (no heat sources), so the
    extremes of alpha (T - t_ref) are at the two wall temperatures.
    """
    entries = dict(tables).get("alpha")
    if entries is not None:  # a tabulated alpha: its integral from t_ref (monotone in T when alpha keeps its sign)
        n = len(alpha)
        change = np.maximum(*[np.abs(properties.per_particle_growth(entries, alpha, np.full(n, t), t_ref))
                              for t in (t_cold, t_hot)])
    else:
        change = np.maximum(np.abs(alpha * (t_cold - t_ref)), np.abs(alpha * (t_hot - t_ref)))
    i = int(np.argmax(change))
    if not change[i] < MAX_THERMAL_CHANGE:
        key = "chain.alpha" if override else "chain.material"
        raise InvalidCombination(
            f"particle {i + 1}: alpha (T - t_ref) reaches {change[i]:.3g} (alpha = {alpha[i]:g} 1/K, walls at "
            f"{t_cold:g} and {t_hot:g} K, t_ref = {t_ref:g} K), so a radius would change by more than half; "
            f"allowed: |alpha (T - t_ref)| < {MAX_THERMAL_CHANGE} for T between the wall temperatures", key=key)


#: Characteristic force (N), heat flow (W) and overlap (m) must lie within these
#: bounds, or the answer would be lost to floating-point under/overflow.
MAGNITUDE_BOUNDS = (1e-250, 1e250)


def _span(a: np.ndarray) -> str:
    lo, hi = float(a.min()), float(a.max())
    return f"{lo:g}" if lo == hi else f"{lo:g}..{hi:g}"


def _check_magnitudes(scene: Scene) -> None:
    """Each key may be in range and yet their combination beyond double precision (e.g. radius 1e-300 m)."""
    from . import chain  # the scales are the solver's; computed the same way here

    lo, hi = MAGNITUDE_BOUNDS
    with np.errstate(all="ignore"):
        try:
            sc = chain.scales_for(scene)
            values = {"force": sc.F_s, "heat flow": sc.Q_s, "overlap": sc.ell}
        except ArithmeticError:
            values = {"force": 0.0}
    bad = {k: v for k, v in values.items() if not (math.isfinite(v) and lo <= abs(v) <= hi)}
    if not bad:
        return
    what = ", ".join(f"{k} {v:.3g}" for k, v in bad.items())
    h = lambda v: "inf" if math.isinf(v) else f"{v:g}"
    if set(bad) == {"heat flow"}:
        inputs = (f"chain.radius {_span(scene.radius)} m, chain.k {_span(scene.k)} W/(m K), "
                  f"load.h_cold {h(scene.h_cold)}, load.h_hot {h(scene.h_hot)} W/(m^2 K)")
        tiny_h = min(v for v in (scene.h_cold, scene.h_hot) if v > 0) < 1e-100
        key = "load.h_wall" if tiny_h else "chain.k"
    else:
        inputs = f"chain.radius {_span(scene.radius)} m, chain.E {_span(scene.E)} Pa, load.strain {scene.strain:g}"
        key = "chain.E" if not 1e-100 < float(scene.E.min()) <= float(scene.E.max()) < 1e100 else "chain.radius"
    raise InvalidCombination(f"the scene's magnitudes are beyond double precision: its characteristic {what} (from "
                       f"{inputs}) falls outside {lo:g}..{hi:g}; allowed: values of physical size", key=key)


def validate_solve_options(opts: Mapping, prefix: str = "") -> dict:
    """Check [solve] options (also used for keyword options of ``solve``); missing ones get defaults."""
    out = dict(SOLVE_DEFAULTS)
    out.update(opts)
    for key in out:
        if key not in SCHEMA["solve"] and key != "on_failure":
            raise unknown_key(key, "[solve]" if prefix else "the solve options", list(SCHEMA["solve"]), prefix=prefix)
    out["method"] = choose(out["method"], prefix + "method", METHODS)
    out["tol"] = number_value(out["tol"], prefix + "tol", "1e-15 <= tol <= 1e-3", lambda v: 1e-15 <= v <= 1e-3)
    out["max_iter"] = number_value(out["max_iter"], prefix + "max_iter", "an integer, 1 <= max_iter <= 100000",
                              lambda v: 1 <= v <= 100_000, integer=True)
    out["continuation"] = choose(out["continuation"], prefix + "continuation", CONTINUATION)
    out["validity"] = number_value(out["validity"], prefix + "validity", "validity > 0 (bound on a/R)",
                              lambda v: v > 0)
    if "on_failure" in out:
        out["on_failure"] = choose(out["on_failure"], "on_failure", ("raise", "return"))
    return out


def set_dotted(data: dict, key: str, value: Any) -> None:
    """Set ``data["a"]["b"] = value`` for ``key = "a.b"``, checking the names.

    Setting ``load.h_wall`` drops ``h_cold``/``h_hot``; setting
    ``chain.material`` or ``chain.materials`` drops the other, so an override
    always means what it says.
    """
    if not isinstance(key, str):
        raise InvalidScene(f"a scene key must be a dotted string such as load.t_hot, not {show_value(key)}")
    parts = key.split(".")
    if len(parts) == 1:
        if key != "title":
            home = _home_of(key)
            hint = f"; did you mean {home}.{key}?" if home else ""
            raise InvalidScene(f"cannot set {key!r}: use a dotted key such as load.t_hot{hint}", key=key)
        data[key] = value
        return
    table, name = parts[0], ".".join(parts[1:])
    if table not in SCHEMA or table == "sweep":
        hint = nearest(table, [t for t in SCHEMA if t != "sweep"])
        raise InvalidScene(f"unknown table {table!r} in key {key!r}" + (f"; did you mean '{hint}'?" if hint else "")
                           + " (allowed: chain, packing, load, solve, model, cma)", key=key)
    allowed = {**SCHEMA[table], **(CHAIN_MODEL_KEYS if table == "model" else {})}
    if name not in allowed:
        exc = unknown_key(name, f"[{table}]", allowed)
        raise InvalidScene(exc.detail, key=key)
    tab = data.setdefault(table, {})
    if not isinstance(tab, dict):
        raise InvalidScene(f"[{table}] must be a table, not {show_value(tab)}", key=table)
    if table == "load" and name == "h_wall":
        tab.pop("h_cold", None)
        tab.pop("h_hot", None)
    if table in ("chain", "packing") and name in ("material", "materials"):
        tab.pop("material", None)
        tab.pop("materials", None)
    tab[name] = value


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax where it parses (numbers, lists, tables, inf), else the string."""
    if "\n" in text or "\r" in text:
        return text
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise InvalidScene(f"--set value {show_value(text)} is nested too deeply; allowed: lists and tables nested "
                           f"at most {MAX_DEPTH} deep") from None
