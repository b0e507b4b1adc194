"""The [sweep] table: its keys and values checked, and expanded into a grid of points in sweep order.

Each key is a dotted scene key, each value a list or a range ``{start, stop,
num, log = false}``; several keys make their product, the last key varying
fastest (row-major, like ``numpy.ndindex``).
"""
from __future__ import annotations

import itertools
import json
import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .. import registry, scene as scene_mod
from ..errors import InvalidCombination, InvalidScene
from ..scene import Scene

#: Keys whose values vary inside one batch, and the parameters (``chain.parameters``) they set.
VECTOR_KEYS = registry.batch_keys()
_H_KEYS = registry.H_KEYS
#: Largest grid ``sweep`` accepts (points) unless told otherwise (``max_points=``, ``--max-points``): every
#: axis is expanded in memory, so a slip such as ``num = 1e9`` is refused before it is built.
MAX_POINTS = 10_000_000
_RANGE_KEYS = ("start", "stop", "num", "log")


@dataclass(frozen=True)
class Axis:
    """One swept key: its values in sweep order, and their spec as written (for the fingerprint)."""

    key: str
    values: tuple
    spec: Any

    @property
    def numbers(self) -> np.ndarray | None:
        """The values as floats (h words such as 'inf' as inf), or None if some value is not a number."""
        out = []
        for v in self.values:
            # the words a scene reads as a perfect wall (scene.h_value)
            if isinstance(v, str) and self.key in _H_KEYS and v.strip().lower() in scene_mod.INF_WORDS:
                out.append(math.inf)
            elif isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)):
                out.append(float(v))
            else:
                return None
        return np.array(out, dtype=float)


@dataclass(frozen=True)
class Grid:
    """The product of the axes, the last varying fastest (row-major, like ``numpy.ndindex``)."""

    axes: tuple

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.axes]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def spec(self) -> list:
        return [[a.key, a.spec] for a in self.axes]


def plain(v: Any) -> Any:
    """A value as plain Python (numpy scalars and arrays unwrapped, frozen tables thawed)."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, Mapping):
        return {str(k): plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    return v


def all_ints(values) -> bool:
    """True if every value is an integer (bools are not)."""
    return all(isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)) for v in values)


def expand_axis(key: str, spec: Any, max_points: int = MAX_POINTS) -> tuple[tuple, Any]:
    """The values of one [sweep] entry (a list, or a range table), and its spec as plain data.

    A range of more than ``max_points`` values is refused before it is expanded."""
    where = f"sweep.{key}" if not key.startswith("sweep.") else key
    allowed = "a non-empty list of values, or a table {start, stop, num, log = false}"
    if isinstance(spec, np.ndarray):
        spec = spec.tolist()
    if isinstance(spec, (list, tuple)):
        if len(spec) == 0:
            raise InvalidScene(f"[sweep] {key!r} is an empty list; allowed: {allowed}", key=where)
        values = tuple(plain(v) for v in spec)
        return values, list(values)
    if isinstance(spec, Mapping):
        for k in spec:
            if k not in _RANGE_KEYS:
                hint = scene_mod.nearest(str(k), _RANGE_KEYS)
                raise InvalidScene(f"[sweep] {key!r}: unknown range key {str(k)!r}"
                                   + (f"; did you mean '{hint}'?" if hint else "")
                                   + f" (allowed: {', '.join(_RANGE_KEYS)})", key=f"{where}.{k}")
        for k in ("start", "stop", "num"):
            if k not in spec:
                raise InvalidScene(f"[sweep] {key!r}: the range needs start, stop and num (missing {k})",
                                   key=f"{where}.{k}")
        vals = {}
        for k in ("start", "stop"):
            v = spec[k]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not math.isfinite(float(v)):
                raise InvalidScene(f"[sweep] {key!r}: {k} = {v!r} is not a finite number", key=f"{where}.{k}")
            vals[k] = float(v)
        num = spec["num"]
        if isinstance(num, (bool, np.bool_)) or not isinstance(num, numbers.Real) or not float(num).is_integer():
            raise InvalidScene(f"[sweep] {key!r}: num = {num!r} is not an integer; allowed: num >= 1",
                               key=f"{where}.num")
        num = int(num)
        if num > max_points:
            raise InvalidScene(_too_many(f"[sweep] {key!r}: num = {num:,}", max_points), key=f"{where}.num")
        if num < 1:
            raise InvalidScene(f"[sweep] {key!r}: num = {num} is out of range; allowed: num >= 1 (points in the range)",
                               key=f"{where}.num")
        log = spec.get("log", False)
        if not isinstance(log, (bool, np.bool_)):
            raise InvalidScene(f"[sweep] {key!r}: log = {log!r} must be true or false", key=f"{where}.log")
        start, stop = vals["start"], vals["stop"]
        if log:
            if start == 0 or stop == 0 or (start < 0) != (stop < 0):
                raise InvalidScene(f"[sweep] {key!r}: a log range cannot reach or cross zero (start = {start:g}, "
                                   f"stop = {stop:g}); allowed: start and stop of one sign, both nonzero",
                                   key=f"{where}.log")
            values = np.geomspace(start, stop, num)
        else:
            values = np.linspace(start, stop, num)
        return tuple(float(v) for v in values), {"start": start, "stop": stop, "num": num, "log": bool(log)}
    raise InvalidScene(f"[sweep] {key!r} = {spec!r}; allowed: {allowed}", key=where)


def _check_key(key: Any) -> str:
    """A sweep key must name a scene key (``set_dotted`` knows them all)."""
    if not isinstance(key, str):
        raise InvalidScene(f"[sweep] key {key!r} is not a string; allowed: a dotted scene key such as load.t_hot",
                           key="sweep")
    try:
        scene_mod.set_dotted({}, key, None)
    except InvalidScene as exc:
        raise InvalidScene(f"[sweep] {exc.detail}", key=f"sweep.{key}") from None
    if key == "title":
        raise InvalidScene("[sweep] 'title' cannot be swept; allowed: a dotted scene key such as load.t_hot",
                           key="sweep.title")
    return key


def _length(spec: Any) -> int | None:
    """The number of values of a [sweep] entry, or None where it is malformed (``expand_axis`` says why)."""
    if isinstance(spec, (list, tuple, np.ndarray)):
        return len(spec)
    n = spec.get("num") if isinstance(spec, Mapping) else None
    if isinstance(n, numbers.Real) and not isinstance(n, (bool, np.bool_)) and math.isfinite(n) \
            and float(n).is_integer() and n >= 1:
        return int(n)
    return None


def _too_many(what: str, max_points: int) -> str:
    return (f"{what} points, more than the bound of {max_points:,} grid points; allowed: up to {max_points:,} "
            "(raise it with --max-points N, or max_points= in Python)")


def parse_grid(table: Mapping, base: Scene, max_points: int = MAX_POINTS) -> Grid:
    """Validate a [sweep] table against ``base`` and expand it into a Grid.

    Raises InvalidScene (naming the key) for an unknown key, an empty list, a
    range with num < 1 or a log range through zero, for a value that is out
    of range for its key, for more than ``max_points`` points in all (before
    they are built), and when no probed point of the grid is a valid
    scene. A value that is only invalid together with others (e.g. a large
    chain.alpha at a high load.t_hot) is left to its points: failed rows.
    """
    if not isinstance(table, Mapping):
        raise InvalidScene(f"[sweep] must be a table of keys, not {type(table).__name__}", key="sweep")
    if not table:
        raise InvalidScene("the [sweep] table is empty; allowed: dotted scene keys with a list of values or a "
                           "range {start, stop, num, log}", key="sweep")
    lengths = [_length(spec) for spec in table.values()]  # the grid's size, before any axis is expanded
    size = int(np.prod([n for n in lengths if n], dtype=object))
    if size > max_points:
        shape = " x ".join(str(n or "?") for n in lengths)
        raise InvalidScene(_too_many(f"the [sweep] grid has {shape} = {size:,}", max_points), key="sweep")
    axes = []
    probes = []
    for key, spec in table.items():
        key = _check_key(key)
        values, spec_plain = expand_axis(key, spec, max_points)
        axes.append(Axis(key=key, values=values, spec=spec_plain))
        probes.append(_validate_values(base, axes[-1]))
    grid = Grid(axes=tuple(axes))
    _require_a_valid_point(base, grid, probes)
    return grid


#: Most grid points tried when looking for one valid point before the sweep starts.
PROBE_POINTS = 4096


def _require_a_valid_point(base: Scene, grid: Grid, probes: list) -> None:
    """Refuse a grid none of whose probed points is a scene (every combination of each key's probe values,
    at most PROBE_POINTS of them): such a sweep would be all failed rows."""
    first = None
    for combo in itertools.islice(itertools.product(*probes), PROBE_POINTS):
        try:
            base.replace(dict(zip(grid.keys, combo)))
            return
        except InvalidScene as exc:
            first = first or exc
    point = ", ".join(f"{k} = {p[0]!r}" for k, p in zip(grid.keys, probes))
    raise InvalidScene(f"[sweep] no point of the grid is a valid scene; e.g. at {point}: {first.detail}",
                       key=first.key or "sweep") from None


def _validate_values(base: Scene, axis: Axis) -> list:
    """Each value must be valid for its key; returns the values probed (for ``_require_a_valid_point``).

    Errors that name the swept key are the value's fault and stop the sweep;
    errors about another key, and combinations (``InvalidCombination``: e.g.
    alpha (T - t_ref) too large only together with the base t_hot, or with
    another swept value) are left to the points they concern.
    """
    nums = axis.numbers
    if nums is not None and len(axis.values) > 64 and axis.key in VECTOR_KEYS:
        if not np.all(np.isfinite(nums) | (np.isinf(nums) & (axis.key in _H_KEYS))):
            bad = axis.values[int(np.argmax(~np.isfinite(nums)))]
            raise InvalidScene(f"[sweep] {axis.key} = {bad!r} is not a finite number", key=axis.key)
        # every allowed set of these keys is an interval: its ends decide
        probe = [axis.values[int(np.argmin(nums))], axis.values[int(np.argmax(nums))]]
    else:
        seen, probe = set(), []
        for v in axis.values:
            tag = json.dumps(v, sort_keys=True, default=repr)
            if tag not in seen:
                seen.add(tag)
                probe.append(v)
    for v in probe:
        try:
            base.replace({axis.key: v})
        except InvalidCombination:
            continue
        except InvalidScene as exc:
            if exc.key is None or exc.key == axis.key or exc.key.startswith(axis.key + "[") \
                    or exc.key.startswith(axis.key + "."):
                raise InvalidScene(f"[sweep] {exc.detail}", key=axis.key) from None
    if len(axis.values) > 64 and len(probe) == 2:  # an interval's ends, and a point inside it
        return probe + [axis.values[len(axis.values) // 2]]
    return probe[:: max(1, len(probe) // 16)] + probe[-1:] if len(probe) > 16 else probe
