"""Measured data of a fit: reading the CSV file and validating its columns.

u (m) and T (K) at 1-based particle indices, with optional standard
deviations sigma_u (m) / sigma_T (K); INTERFACE.md gives the file format.
Bad data raise InvalidData naming the file, the row and the column.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import InvalidData
from ..scene import MAX_N, nearest

COLUMNS = ("particle", "u", "T", "sigma_u", "sigma_T")
#: The unit of each kind of measured value (chains measure u and T; packings also the hot wall's totals).
UNITS = {"u": "m", "T": "K", "wall_u": "m", "force": "N", "heat": "W"}
#: Measured values and standard deviations must lie within these magnitudes (u may also be 0): beyond
#: them a weighted residual ((value - model) / sigma)^2 overflows or underflows double precision.
DATA_BOUNDS = (1e-100, 1e100)


@dataclass(frozen=True)
class Measurements:
    """Measured displacements u (m) and temperatures T (K) at 1-based particles, with optional sigmas.

    ``rows_u``/``rows_T`` hold the source row of each value (for messages).
    """

    particle_u: np.ndarray
    u: np.ndarray
    sigma_u: np.ndarray | None
    particle_T: np.ndarray
    T: np.ndarray
    sigma_T: np.ndarray | None
    rows_u: tuple = ()
    rows_T: tuple = ()
    source: str | None = None

    def __len__(self) -> int:
        return len(self.u) + len(self.T)

    def kinds(self) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
        """(kind, values, given sigmas or None) of each measured kind, in the order of the data vector."""
        return [(k, v, s) for k, v, s in (("u", self.u, self.sigma_u), ("T", self.T, self.sigma_T)) if len(v)]

    def check_particles(self, n: int) -> None:
        """InvalidData if any particle index lies outside 1..n."""
        for kind, idx, rows in (("u", self.particle_u, self.rows_u), ("T", self.particle_T, self.rows_T)):
            bad = np.flatnonzero((idx < 1) | (idx > n))
            if len(bad):
                j = bad[0]
                raise InvalidData(f"{self._where(rows, j)}particle {int(idx[j])} is outside 1..{n} (the scene "
                                  f"has {n} particles; indices are 1-based, cold wall first)")

    def _where(self, rows, j) -> str:
        src = f"{self.source}: " if self.source else ""
        return f"{src}row {rows[j]}: " if rows else src


def load_data(path: str | os.PathLike) -> Measurements:
    """Read measured data from a CSV file with a header (INTERFACE.md).

    Columns (case-insensitive): ``particle`` (1-based index, required), ``u``
    (m) and/or ``T`` (K), optional ``sigma_u`` (m) / ``sigma_T`` (K). An empty
    cell means "not measured"; lines starting with ``#`` are comments.
    """
    p = os.fspath(path)
    columns, rows = read_columns(p)
    return measurements_from_columns(columns, source=p, rows=rows, strings=True)


def read_columns(p: str) -> tuple[dict, list[int]]:
    """({header: [cell or None]}, line numbers) of a CSV with a header; InvalidData naming the file."""
    if not os.path.isfile(p):
        raise InvalidData(f"data file not found: {p}" if not os.path.isdir(p) else f"{p} is a directory, not a CSV")
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            lines = [(i + 1, row) for i, row in enumerate(csv.reader(fh))]
    except UnicodeDecodeError:
        raise InvalidData(f"{p}: not a text (UTF-8) CSV file") from None
    except (OSError, csv.Error) as exc:
        raise InvalidData(f"{p}: cannot read the CSV: {exc}") from None
    lines = [(i, r) for i, r in lines if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not lines:
        raise InvalidData(f"{p}: the file is empty; it needs a header with 'particle' and 'u' and/or 'T'")
    header = [c.strip() for c in lines[0][1]]
    columns = {h: [] for h in header}
    rows = []
    for lineno, r in lines[1:]:
        if len(r) > len(header):
            raise InvalidData(f"{p}: line {lineno} has {len(r)} fields but the header has {len(header)}")
        cells = [c.strip() for c in r] + [""] * (len(header) - len(r))
        for h, c in zip(header, cells):
            columns[h].append(c if c != "" else None)
        rows.append(lineno)
    return columns, rows


def measurements_from_columns(columns: Mapping[str, Sequence], source: str | None = None,
                              rows: Sequence[int] | None = None, strings: bool = False) -> Measurements:
    """Validate column data ({name: values}; ``None`` = not measured) into ``Measurements``."""
    src = f"{source}: " if source else ""
    canon = {c.lower(): c for c in COLUMNS}
    cols, unknown = {}, []
    for name, values in columns.items():
        key = canon.get(str(name).strip().lower())
        if key is None:
            unknown.append(str(name))
            continue
        if key in cols:
            raise InvalidData(f"{src}column {key!r} appears twice")
        cols[key] = list(values) if not np.isscalar(values) else [values]
    found = ", ".join(map(str, columns)) or "none"
    if "particle" not in cols:
        raise InvalidData(f"{src}missing column 'particle' (columns found: {found}; needed: particle and at least "
                          "one of u, T)")
    for name in unknown:
        hint = nearest(name, COLUMNS)
        raise InvalidData(f"{src}unknown column {name!r}" + (f"; did you mean '{hint}'?" if hint else "")
                          + f" (allowed: {', '.join(COLUMNS)})")
    if "u" not in cols and "T" not in cols:
        raise InvalidData(f"{src}no measured column: give 'u' (displacement, m) and/or 'T' (temperature, K) "
                          f"(columns found: {found})")
    for sig, val in (("sigma_u", "u"), ("sigma_T", "T")):
        if sig in cols and val not in cols:
            raise InvalidData(f"{src}column {sig!r} given without column {val!r}")
    n_rows = len(cols["particle"])
    for key, v in cols.items():
        if len(v) != n_rows:
            raise InvalidData(f"{src}column {key!r} has {len(v)} entries but 'particle' has {n_rows}")
    if n_rows == 0:
        raise InvalidData(f"{src}no data rows under the header")
    rows = list(rows) if rows is not None else list(range(1, n_rows + 1))
    label = "row" if rows is not None else "entry"

    def number(key, i, positive=False):
        v = cols[key][i]
        if v is None:
            return None
        where = f"{src}{label} {rows[i]}, column {key}: "
        try:
            x = float(v) if (strings or isinstance(v, str)) else v
            if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
                raise TypeError
            x = float(x)
        except (TypeError, ValueError):
            raise InvalidData(f"{where}{v!r} is not a number") from None
        if not math.isfinite(x):
            raise InvalidData(f"{where}{v!r} is not a finite number (NaN and inf are not data; leave the cell "
                              "empty for 'not measured')")
        if positive and not x > 0:
            raise InvalidData(f"{where}{v!r}: a standard deviation must be > 0")
        lo, hi = DATA_BOUNDS
        if key != "particle" and not (lo <= abs(x) <= hi or (x == 0 and key == "u")):
            raise InvalidData(f"{where}{v!r} is beyond the magnitudes a fit can weigh; allowed: "
                              f"{lo:g} <= |{key}| <= {hi:g}" + (" (or 0)" if key == "u" else ""))
        if key == "T" and not x > 0:
            raise InvalidData(f"{where}{v!r}: a temperature must be > 0 K")
        return x

    out = {"u": ([], [], [], []), "T": ([], [], [], [])}
    for i in range(n_rows):
        part = number("particle", i)
        if part is None:
            raise InvalidData(f"{src}{label} {rows[i]}: the particle index is empty")
        if not float(part).is_integer():
            raise InvalidData(f"{src}{label} {rows[i]}: particle {cols['particle'][i]!r} is not an integer index "
                              "(1-based)")
        if abs(part) > MAX_N:  # beyond any scene; smaller indices are checked against the scene's n
            raise InvalidData(f"{src}{label} {rows[i]}: particle {cols['particle'][i]!r} is outside 1..{MAX_N:,} "
                              "(indices are 1-based, cold wall first)")
        measured = False
        for val, sig in (("u", "sigma_u"), ("T", "sigma_T")):
            x = number(val, i) if val in cols else None
            s = number(sig, i, positive=True) if sig in cols else None
            if x is None:
                if s is not None:
                    raise InvalidData(f"{src}{label} {rows[i]}: {sig} is given but {val} is empty")
                continue
            if sig in cols and s is None:
                raise InvalidData(f"{src}{label} {rows[i]}: {val} is given but {sig} is empty (the column is "
                                  "present: give it wherever the value is)")
            if s is not None and abs(x) / s > DATA_BOUNDS[1]:
                raise InvalidData(f"{src}{label} {rows[i]}: {val} / {sig} = {abs(x) / s:.3g} is beyond what a fit can "
                                  f"weigh; allowed: |{val}| / {sig} <= {DATA_BOUNDS[1]:g}")
            measured = True
            idx, vals, sigs, where = out[val]
            idx.append(int(part))
            vals.append(x)
            sigs.append(s)
            where.append(rows[i])
        if not measured:
            raise InvalidData(f"{src}{label} {rows[i]}: particle {int(part)} has neither u nor T")
    mk = lambda k: np.array(out[k][0], dtype=int)
    val = lambda k: np.array(out[k][1], dtype=float)
    sig = lambda k, c: np.array(out[k][2], dtype=float) if c in cols and out[k][0] else None
    return Measurements(particle_u=mk("u"), u=val("u"), sigma_u=sig("u", "sigma_u"), particle_T=mk("T"),
                        T=val("T"), sigma_T=sig("T", "sigma_T"), rows_u=tuple(out["u"][3]),
                        rows_T=tuple(out["T"][3]), source=source)


def as_measurements(data) -> Measurements:
    """``Measurements`` from a CSV path, a column mapping, or ``Measurements`` itself."""
    if isinstance(data, Measurements):
        return data
    if isinstance(data, (str, os.PathLike)):
        return load_data(data)
    if isinstance(data, Mapping):
        return measurements_from_columns(data)
    raise InvalidData(f"data must be a CSV path, a mapping of columns or Measurements, not {type(data).__name__}")


def enough_data(params, m: int) -> None:
    """InvalidData unless there are at least as many measured values (``m``) as free parameters."""
    k = len(params)
    if m < k:
        raise InvalidData(f"{m} measured value{'s' if m != 1 else ''} for {k} free parameters "
                          f"({', '.join(p.name for p in params)}): need at least {k}")
