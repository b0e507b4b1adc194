"""Temperature-dependent material properties: a property is a function of T, a constant its simplest case.

A ``Table`` is a list of (T, value) pairs, linearly interpolated. Its value is
written as a sum of ramps on the clamped temperature,

    value(T) = v_0 + s_0 (Tc - t_0) + sum_{j>=1} (s_j - s_{j-1}) max(Tc - t_j, 0),
    Tc = min(max(T, t_0), t_n),

so one expression serves numpy arrays and CasADi SX/MX symbols alike (no
``ca.interpolant``, which is MX-only). Outside the table the value is held at
the end value (clamped). A scene refuses a table that does not cover both wall
temperatures and t_ref; since a steady chain without heat sources has every
particle between the wall temperatures, a solved state never leaves a table
that passes that check, and an iterate that strays outside it on the way only
sees the end value (``Table.covers`` tells). Clamping rather than an error keeps
Newton's trial steps, which may overshoot the walls' range, harmless.

``integral(t_a, T)``: the integral of the table from t_a to T, exact for the
piecewise-linear (and clamped) function; radii follow
R = R_ref (1 + integral of alpha from t_ref to T), with alpha the
instantaneous (differential) expansion coefficient.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import InvalidScene
from .laws import is_symbolic

#: The material fields that may be tables.
FIELDS = ("E", "nu", "k", "alpha", "p_y")


def _max(a, b):
    return ca.fmax(a, b) if is_symbolic(a, b) else np.maximum(a, b)


def _min(a, b):
    return ca.fmin(a, b) if is_symbolic(a, b) else np.minimum(a, b)


@dataclass(frozen=True)
class Table:
    """Knots ``t`` (K, strictly increasing, at least two) and ``v`` (the property's values there).

    Hashable (tuples), so it can be part of a model's structure key.
    """

    t: tuple[float, ...]
    v: tuple[float, ...]

    @property
    def slopes(self) -> tuple[float, ...]:
        return tuple((self.v[j + 1] - self.v[j]) / (self.t[j + 1] - self.t[j]) for j in range(len(self.t) - 1))

    @property
    def span(self) -> tuple[float, float]:
        return self.t[0], self.t[-1]

    def covers(self, *temps: float) -> bool:
        return all(self.t[0] <= float(x) <= self.t[-1] for x in temps)

    def scaled(self, factor: float) -> "Table":
        return Table(self.t, tuple(factor * x for x in self.v))

    def _ramps(self, Tc):
        s = self.slopes
        out = self.v[0] + s[0] * (Tc - self.t[0])
        for j in range(1, len(s)):
            if s[j] != s[j - 1]:
                out = out + (s[j] - s[j - 1]) * _max(Tc - self.t[j], 0)
        return out

    def clamp(self, T):
        return _min(_max(T, self.t[0]), self.t[-1])

    def value(self, T):
        """The interpolated value at T (numbers, numpy arrays or CasADi symbols); clamped outside."""
        return self._ramps(self.clamp(T))

    def antiderivative(self, T):
        """G(T) = integral of value from t_0 to T (exact: piecewise quadratic, linear outside)."""
        Tc = self.clamp(T)
        s = self.slopes
        quad = s[0] * (Tc - self.t[0]) ** 2 / 2
        for j in range(1, len(s)):
            if s[j] != s[j - 1]:
                quad = quad + (s[j] - s[j - 1]) * _max(Tc - self.t[j], 0) ** 2 / 2
        return self.v[0] * (T - self.t[0]) + quad + (self._ramps(Tc) - self.v[0]) * (T - Tc)

    def integral(self, t_a, T):
        """The integral of the table from t_a to T."""
        return self.antiderivative(T) - self.antiderivative(t_a)

    def hat(self, j: int) -> "Table":
        """The table's j-th hat function: 1 at knot j, 0 at the others (what a change of entry j adds)."""
        return Table(self.t, tuple(1.0 if i == j else 0.0 for i in range(len(self.t))))

    def with_entry(self, j: int, value: float) -> "Table":
        """The table with entry j's value replaced (a fitted entry written back)."""
        return Table(self.t, tuple(float(value) if i == j else x for i, x in enumerate(self.v)))

    def to_list(self) -> list[list[float]]:
        return [[a, b] for a, b in zip(self.t, self.v)]


def parse(value, key: str, ok, allowed: str) -> Table:
    """A Table from a list of [T, value] pairs; InvalidScene (one line, naming ``key``) if it is not one."""
    form = "a list of at least two [T (K), value] pairs with strictly increasing T"
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        n = len(value) if isinstance(value, (list, tuple)) else None
        what = f"has {n} point{'s' if n != 1 else ''}" if n is not None else "is not a table"
        raise InvalidScene(f"{key} {what}; allowed: a number or {form}", key=key)
    ts, vs = [], []
    for i, pair in enumerate(value):
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) for x in pair)):
            raise InvalidScene(f"{key}[{i}] = {pair!r} is not a [T (K), value] pair of numbers; allowed: {form}",
                               key=key)
        t, v = float(pair[0]), float(pair[1])
        if not (math.isfinite(t) and t > 0):
            raise InvalidScene(f"{key}[{i}]: T = {pair[0]!r} is not a temperature > 0 K; allowed: {form}", key=key)
        if not math.isfinite(v) or not ok(v):
            raise InvalidScene(f"{key}[{i}]: value {pair[1]!r} at T = {t:g} K is out of range; allowed: {allowed}",
                               key=key)
        if ts and t <= ts[-1]:
            word = "repeats" if t == ts[-1] else "is below"
            raise InvalidScene(f"{key}[{i}]: T = {t:g} K {word} the previous {ts[-1]:g} K; allowed: {form}", key=key)
        ts.append(t)
        vs.append(v)
    return Table(tuple(ts), tuple(vs))


def check_covers(table: Table, key: str, temps: dict) -> None:
    """InvalidScene naming ``key`` and the table's range unless it covers every temperature in ``temps``."""
    for name, t in temps.items():
        if not table.covers(t):
            lo, hi = table.span
            raise InvalidScene(f"{key} is tabulated for {lo:g}..{hi:g} K but {name} = {t:g} K lies outside; "
                               "allowed: a table covering both wall temperatures and t_ref", key=key)


def _grouped(entries: tuple, f):
    """Symbolic: ``f(entry, idx)`` evaluated once per distinct entry on the particles ``idx`` that share it
    (vector operations, not one scalar graph per particle), reassembled in particle order."""
    groups: dict = {}
    for i, e in enumerate(entries):
        groups.setdefault(e, []).append(i)
    if len(groups) == 1:
        (e, idx), = groups.items()
        return f(e, slice(None))
    parts, order = [], []
    for e, idx in groups.items():
        parts.append(f(e, idx))
        order += idx
    inv = np.argsort(order).tolist()
    return ca.vertcat(*parts)[inv]


def _corrected(tab: Table, d, how):
    """``how(table)`` (its value or integral at some T) plus ``sum_j d_j how(hat_j)``: the table with
    per-knot corrections ``d`` added to its values (``d`` None: the table as given). Exact, since both
    are linear in the table's values; numeric corrections that are 0 add nothing."""
    out = how(tab)
    if d is None:
        return out
    for j in range(len(tab.t)):
        dj = d[j]
        if is_symbolic(dj) or dj != 0:
            out = out + dj * how(tab.hat(j))
    return out


def per_particle(entries: tuple, base, T, corrections: dict | None = None):
    """Each particle's property at its own temperature.

    ``entries[i]`` is None (a constant: ``base[i]``) or ``(table, ref)``, ``ref`` the table's value at the
    scene's t_ref; the value is then ``base[i] / ref * table(T[i])``: the table itself where the parameter
    slot ``base[i]`` holds its t_ref value (as a scene sets it), the table scaled where a fit or a
    sensitivity moves that slot. ``corrections`` maps a table to per-knot changes of its values (the
    parameters a fit of one entry moves; see ``chain.knot_slices``).
    """
    corr = corrections or {}
    if is_symbolic(T, base):
        return _grouped(entries, lambda e, idx: base[idx] if e is None
                        else base[idx] * (_corrected(e[0], corr.get(e[0]), lambda t: t.value(T[idx])) / e[1]))
    T = np.asarray(T, dtype=float)
    base = np.asarray(base, dtype=float)
    out = np.array(np.broadcast_to(base, T.shape), dtype=float)
    for e in set(e for e in entries if e is not None):
        idx = np.array([x == e for x in entries])
        tab, ref = e
        out[idx] = base[idx] * (_corrected(tab, corr.get(tab), lambda t: t.value(T[idx])) / ref)
    return out


def per_particle_growth(entries: tuple, alpha, T, t_ref, corrections: dict | None = None):
    """The thermal strain R / R_ref - 1 per particle: alpha (T - t_ref), or the integral of alpha's table
    from t_ref to T (scaled by ``alpha[i] / ref`` and corrected as in ``per_particle``)."""
    corr = corrections or {}
    if is_symbolic(T, alpha, t_ref):
        return _grouped(entries, lambda e, idx: alpha[idx] * (T[idx] - t_ref) if e is None
                        else alpha[idx] * (_corrected(e[0], corr.get(e[0]),
                                                      lambda t: t.integral(t_ref, T[idx])) / e[1]))
    T = np.asarray(T, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    out = alpha * (T - t_ref)
    for e in set(e for e in entries if e is not None):
        idx = np.array([x == e for x in entries])
        tab, ref = e
        out[idx] = alpha[idx] * (_corrected(tab, corr.get(tab), lambda t: t.integral(t_ref, T[idx])) / ref)
    return out
