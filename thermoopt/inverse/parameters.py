"""Free parameters of a fit: names, bounds, search parametrisation, and where they go.

A free parameter (``h_wall``, ``alpha:SS304``, ``E[3]``, ...) sets one or
more entries of the engine's parameter mapping (``chain.parameters``). It is
searched in internal units: ln(value) for quantities that span decades (h,
E, k, strain), value / unit_scale for the others (alpha, nu, t_ref). This
module resolves names against a scene, writes values into the engine's
parameter mapping (and its CasADi parameter vector), and writes fitted values
back into a scene.
"""
from __future__ import annotations

import math
import re
import types
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .. import chain, contacts, laws, registry
from ..errors import InvalidScene
from ..scene import Scene, nearest


#: The fit's names of the registry's parameters, in the order messages list them.
FREE_NAMES = ("h_wall", "h_cold", "h_hot", "alpha", "E", "k", "nu", "p_y", "t_ref", "strain")
assert set(FREE_NAMES) == set(registry.fit_names()), "every fit name of the registry is listed once"
_ARRAY_FIELDS = tuple(n for n in FREE_NAMES if registry.BY_FIT_NAME[n].per_particle)
_NAME_RE = re.compile(r"^(?:load\.|chain\.)?(\w+)(?::([^@]+)|\[(\d+)\])?(?:@(.+))?$")


@dataclass(frozen=True)
class FreeParameter:
    """One fitted quantity: which entries of the parameter mapping it sets, and how it is searched.

    ``field``: the mapping key (``h_cold``, ``alpha``, ...); ``targets``: the
    scalar fields it sets, or the 0-based particles of an array field;
    ``log``: searched in ln(value); ``lo``/``hi``: bounds in natural units;
    ``unit_scale``: internal unit of a linear parameter (natural units).
    """

    name: str
    kind: str
    field: str | None
    targets: tuple
    log: bool
    lo: float
    hi: float
    unit_scale: float
    spread: float
    floor: float

    def to_internal(self, value: float) -> float:
        return math.log(value) if self.log else value / self.unit_scale

    def to_natural(self, s: float) -> float:
        return math.exp(s) if self.log else s * self.unit_scale

    def dnatural(self, s: float) -> float:
        """d(natural value)/d(internal value)."""
        return math.exp(s) if self.log else self.unit_scale

    @property
    def unit(self) -> str:
        return entry_of(self.name).unit


def entry_of(name: str) -> registry.Parameter:
    """The registry entry of a free parameter's name: ``alpha:SS304``, ``alpha[3]``, ``k@500`` -> chain.alpha, k."""
    return registry.BY_FIT_NAME[re.split(r"[:\[@]", name)[0]]


def parse_free(scene: Scene, names: Sequence[str], bounds: Mapping[str, Sequence[float]] | None = None
               ) -> list[FreeParameter]:
    """Resolve free-parameter names against ``scene``; InvalidScene names the culprit and the choices."""
    if isinstance(names, str):
        names = [names]
    if not names:
        raise InvalidScene("no free parameter given; name at least one of " + ", ".join(FREE_NAMES), key="free")
    if getattr(scene, "load_path", ()):
        raise InvalidScene("a fit compares the [load] state loaded from the reference state; it follows no "
                           "load.path (remove it)", key="load.path")
    bounds = dict(bounds or {})
    out, used = [], {}
    for raw in names:
        m = _NAME_RE.match(str(raw).strip())
        base = m.group(1) if m else str(raw)
        if not m or base not in FREE_NAMES:
            hint = nearest(str(base), FREE_NAMES)
            raise InvalidScene(f"unknown free parameter {raw!r}" + (f"; did you mean '{hint}'?" if hint else "")
                               + f" (allowed: {', '.join(FREE_NAMES)}; per material 'alpha:NAME', per particle "
                                 "'alpha[m]', for alpha, E, k, nu)", key="free")
        material, particle, knot = m.group(2), m.group(3), m.group(4)
        if base not in ("h_wall", "h_cold", "h_hot", "t_ref", "strain") and base not in chain.ARRAYS \
                and base not in chain.law_arrays(scene.contact)[0]:
            raise InvalidScene(f"free parameter {raw!r}: {base} does not enter the model.contact = "
                               f"{scene.contact!r} law (p_y is the thornton-ning law's)", key="free")
        entry = registry.BY_FIT_NAME[base]
        kind = entry.kind
        if knot is not None:
            fld = chain.KNOTS
            targets, name = _knot_target(scene, base, material, particle, knot, raw)
        elif not entry.per_particle:
            if material or particle:
                raise InvalidScene(f"free parameter {raw!r}: only {', '.join(_ARRAY_FIELDS[:-1])} and "
                                   f"{_ARRAY_FIELDS[-1]} take a material or particle selector", key="free")
            targets, fld, name = entry.slots, None, base
        else:
            fld = entry.slots[0]
            if particle:
                i = int(particle)
                if not 1 <= i <= scene.n:
                    raise InvalidScene(f"free parameter {raw!r}: particle {i} is outside 1..{scene.n}", key="free")
                targets, name = (i - 1,), f"{base}[{i}]"
            elif material:
                targets, mat = _material_particles(scene, material.strip(), raw)
                name = f"{base}:{mat}"
            else:
                targets, name = tuple(range(scene.n)), base
        entries = [(fld or t, None if fld is None else t) for t in targets]
        for e in entries:
            if e in used:
                raise InvalidScene(f"free parameters {used[e]!r} and {name!r} both set "
                                   f"{e[0] if e[1] is None else f'{e[0]} of particle {e[1] + 1}' if fld != chain.KNOTS else 'one entry of a table'}; "
                                   "give each quantity once", key="free")
            used[e] = name
        lo, hi = entry.bounds
        if name in bounds or str(raw) in bounds:
            lo, hi = _check_bounds(name, bounds.pop(name, None) or bounds.pop(str(raw)), entry.log)
        start = start_value(scene, entry, fld, targets)
        unit_scale = 1.0
        if not entry.log:
            unit_scale = entry.unit_scale or max(abs(start), entry.floor)
        out.append(FreeParameter(name=name, kind=kind, field=fld, targets=tuple(targets), log=entry.log,
                                 lo=lo, hi=hi, unit_scale=unit_scale, spread=entry.spread,
                                 floor=entry.floor if not entry.log else 0.0))
    if bounds:
        raise InvalidScene(f"bounds given for {', '.join(map(repr, bounds))}, which is not a free parameter "
                           f"(free: {', '.join(p.name for p in out)})", key="bounds")
    return out


def _knot_target(scene: Scene, base: str, material: str | None, particle: str | None, knot: str, raw
                 ) -> tuple[tuple, str]:
    """((index into the knot corrections,), name) of ``base@T``: the entry at knot T (K) of the one table of
    ``base`` (``base:NAME@T``: of material NAME's table); InvalidScene naming what is there otherwise."""
    if particle is not None:
        raise InvalidScene(f"free parameter {raw!r}: a table entry belongs to a material's table, which every "
                           f"particle of that material shares; name it {base}@T or {base}:NAME@T", key="free")
    try:
        t_knot = float(knot)
    except ValueError:
        raise InvalidScene(f"free parameter {raw!r}: {knot!r} is not a temperature (K) of a table's knot",
                           key="free") from None
    tables = chain.used_tables(scene)
    pick = set(range(scene.n)) if material is None else set(_material_particles(scene, material.strip(), raw)[0])
    per = dict(tables).get(base, ())
    mine = []
    for i, e in enumerate(per):
        if i in pick and e is not None and e[0] not in mine:
            mine.append(e[0])
    where = "" if material is None else f" of material {material.strip()!r}"
    if not mine:
        raise InvalidScene(f"free parameter {raw!r}: {base}{where} is not tabulated in this scene (a table entry "
                           f"needs a table of [T, value] pairs; '{base}' fits a constant or a table's scale)",
                           key="free")
    if len(mine) > 1:
        raise InvalidScene(f"free parameter {raw!r}: {len(mine)} different tables of {base}{where}; name one "
                           f"with {base}:NAME@T", key="free")
    tab = mine[0]
    hits = [j for j, t in enumerate(tab.t) if abs(t - t_knot) <= 1e-9 * max(abs(t), 1.0)]
    if not hits:
        raise InvalidScene(f"free parameter {raw!r}: the table of {base}{where} has no knot at {t_knot:g} K "
                           f"(knots: {', '.join(f'{t:g}' for t in tab.t)} K)", key="free")
    sl = chain.knot_slices(tables)[(base, tab)]
    label = base if material is None else f"{base}:{_material_particles(scene, material.strip(), raw)[1]}"
    return (sl.start + hits[0],), f"{label}@{tab.t[hits[0]]:g}"


def knot_values(tables) -> np.ndarray:
    """The values of every knot of a structure's tables, in the layout of ``chain.KNOTS`` (natural units)."""
    parts = [np.asarray(t.v, dtype=float) for _, t in chain.table_knots(tables)]
    return np.concatenate(parts) if parts else np.zeros(0)


def _material_particles(scene: Scene, material: str, raw) -> tuple[tuple, str]:
    names = scene.material_names
    hits = tuple(i for i, n in enumerate(names) if n.lower() == material.lower())
    if not hits:
        from ..materials import ALIASES

        canon = ALIASES.get(material.lower())
        hits = tuple(i for i, n in enumerate(names) if canon and n == canon)
        material = canon or material
    if not hits:
        present = sorted(set(names))
        raise InvalidScene(f"free parameter {raw!r}: no particle of material {material!r} in the chain "
                           f"(materials present: {', '.join(present)})", key="free")
    return hits, names[hits[0]]


def _check_bounds(name: str, pair, log: bool) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise InvalidScene(f"bounds of {name}: {pair!r} must be two numbers (lower, upper)", key="bounds") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidScene(f"bounds of {name}: ({lo:g}, {hi:g}) must be finite with lower < upper", key="bounds")
    if log and lo <= 0:
        raise InvalidScene(f"bounds of {name}: it is searched in log scale, so the lower bound must be > 0 "
                           f"(got {lo:g})", key="bounds")
    return lo, hi


def start_value(scene: Scene, entry: registry.Parameter, fld: str | None, targets) -> float:
    """The scene's own value of a parameter (geometric mean where several entries differ)."""
    if fld is None:
        vals = np.array([getattr(scene, t) for t in targets], dtype=float)
    elif fld == chain.KNOTS:  # the table's entry as the scene gives it
        vals = knot_values(chain.used_tables(scene))[list(targets)]
    else:
        vals = np.asarray(getattr(scene, fld), dtype=float)[list(targets)]
    if entry.kind == "h":
        finite = vals[np.isfinite(vals) & (vals > 0)]
        if len(finite) < len(vals):
            return crossover_h(scene, targets)  # a perfect or insulating wall has no usable h start
        return float(np.exp(np.mean(np.log(finite))))
    if entry.log:
        return float(np.exp(np.mean(np.log(vals))))
    return float(np.mean(vals))


def crossover_h(scene: Scene, walls=("h_cold", "h_hot")) -> float:
    """4k/(pi a) (W/(m^2 K)): where the wall's convection equals its contact conductance.

    There the data are most sensitive to h, so it is the start of a fit whose
    scene gives no finite h. ``a`` is the wall contact's radius at the affine
    overlap 2 R eps under the scene's law (R sqrt(eps) for Hertz).
    """
    i = [0 if w == "h_cold" else scene.n - 1 for w in walls if w in ("h_cold", "h_hot")] or [0]
    R = scene.radius[i]
    a = contacts.get(scene.contact).radius(2 * R * scene.strain,
                                           {"R_star": R / 2, "E_star": laws.ghost_modulus(scene.E[i], scene.nu[i])})
    return float(np.mean(4 * scene.k[i] / (math.pi * a)))


# ------------------------------------------------------------------ the engine's parameters
def base_parameters(scene: Scene, free: Sequence[FreeParameter]) -> dict:
    """The engine's parameter mapping of ``scene`` (with scales), from which a fit moves ``free``.

    A fresh mapping, not ``solve.scene_parameters``' cached one: a free wall's h is changed here.
    """
    base = chain.parameters(scene, chain.scales_for(scene))
    for p in free:  # a free wall is searched at finite h, so its structure is never 'perfect'
        if p.field is None:
            for t in p.targets:
                if t in ("h_cold", "h_hot") and not (0 < base[t] < math.inf):
                    base[t] = 1.0
    return base


def selection_matrix(free: Sequence[FreeParameter], n: int, law: str = "hertz", tables: tuple = ()) -> np.ndarray:
    """S (n_p x k): column j adds free parameter j's value to every entry of the parameter vector it sets
    (a table entry: to its knot's correction, the last entries of the vector)."""
    n_s = len(chain.SCALARS)
    per_particle = chain.ARRAYS + chain.law_arrays(law)[0]  # the layout of chain.parameter_vector
    n_p = chain.parameter_count(n, law, tables)
    S = np.zeros((n_p, len(free)))
    for j, p in enumerate(free):
        if p.field == chain.KNOTS:
            S[n_p - chain.knot_count(tables) + p.targets[0], j] = 1.0
        elif p.field is None:
            for t in p.targets:
                S[chain.SCALARS.index(t), j] = 1.0
        else:
            off = n_s + per_particle.index(p.field) * n
            S[[off + i for i in p.targets], j] = 1.0
    return S


def parameter_mapping(base: dict, free: Sequence[FreeParameter], values) -> dict:
    """``base`` with the free parameters set to ``values`` (natural units), and scales re-estimated for it."""
    P = dict(base)
    for p, v in zip(free, values):
        if p.field == chain.KNOTS:  # a table entry: its correction from the value the scene gives
            d = np.array(P[chain.KNOTS], dtype=float)
            d[p.targets[0]] = v - knot_values(P["tables"])[p.targets[0]]
            P[chain.KNOTS] = d
        elif p.field is None:
            for t in p.targets:
                P[t] = float(v)
        else:
            arr = np.array(P[p.field], dtype=float)
            arr[list(p.targets)] = v
            P[p.field] = arr
    view = types.SimpleNamespace(n=len(base["radius"]), dT=P["t_hot"] - P["t_cold"],
                                 **{k: P[k] for k in ("strain", "t_cold", "t_hot", "t_ref", "h_cold", "h_hot")},
                                 **{k: P[k] for k in chain.ARRAYS + chain.law_arrays(P["law"])[0]},
                                 contact=P["law"].name)
    sc = chain.scales_for(view)
    P.update(F_s=sc.F_s, Q_s=sc.Q_s, ell=sc.ell, T_s=sc.T_s)
    return P


# ------------------------------------------------------------------ back into a scene
def fitted_scene_for(scene: Scene, params: list[FreeParameter], values) -> Scene:
    """The scene with the fitted values written in (validated, so the engine can solve it)."""
    data = scene.to_dict()
    load = data.setdefault("load", {})
    chain_tab = data["chain"]
    per_particle, entries = {}, {}
    for p, v in zip(params, values):
        if p.field == chain.KNOTS:
            entries[p.targets[0]] = float(v)
        elif p.field is None:
            if p.name == "h_wall":
                load.pop("h_cold", None)
                load.pop("h_hot", None)
                load["h_wall"] = float(v)
            else:
                load[p.name] = float(v)
        elif len(p.targets) == scene.n:
            per_particle.setdefault(p.field, np.array(getattr(scene, p.field), float))[:] = v
        else:
            per_particle.setdefault(p.field, np.array(getattr(scene, p.field), float))[list(p.targets)] = v
    tabs = dict(getattr(scene, "tables", ()))
    if entries:  # fitted table entries: the tables with those entries replaced
        new = {}
        for (f, tab), sl in chain.knot_slices(chain.used_tables(scene)).items():
            t2 = tab
            for k, v in entries.items():
                if sl.start <= k < sl.stop:
                    t2 = t2.with_entry(k - sl.start, v)
            new[(f, tab)] = t2
        tabs = {f: tuple(None if e is None else (new.get((f, e[0]), e[0]), e[1]) for e in per)
                for f, per in tabs.items()}
    if per_particle or entries:
        if tabs:  # tabulated properties: a fitted value scales its table (the slot is its value at t_ref)
            arrays = {f: np.array(getattr(scene, f), float) for f in _ARRAY_FIELDS}
            arrays.update(per_particle)
            for key in ("material", "materials", *_ARRAY_FIELDS):
                chain_tab.pop(key, None)

            def entry(f, i):
                e = tabs.get(f, (None,) * scene.n)[i]
                if e is None:
                    return float(arrays[f][i])
                tab, ref = e
                return tab.scaled(float(arrays[f][i]) / ref).to_list()

            chain_tab["materials"] = [{"name": scene.material_names[i],
                                       **{f: entry(f, i) for f in _ARRAY_FIELDS
                                          if f in tabs or math.isfinite(arrays[f][i])}} for i in range(scene.n)]
        elif all(len(p.targets) == scene.n for p in params if p.field):
            for f, arr in per_particle.items():  # one value for the whole chain: the [chain] override key
                chain_tab[f] = float(arr[0])
        else:  # per material or particle: write every particle's material out
            arrays = {f: np.array(getattr(scene, f), float) for f in _ARRAY_FIELDS}
            arrays.update(per_particle)
            for key in ("material", "materials", *_ARRAY_FIELDS):
                chain_tab.pop(key, None)
            chain_tab["materials"] = [{"name": scene.material_names[i],
                                       **{f: float(arrays[f][i]) for f in _ARRAY_FIELDS
                                          if math.isfinite(arrays[f][i])}} for i in range(scene.n)]
    return Scene.from_dict(data, source=scene.source)
