"""Packings from files: CSV tables and LAMMPS/LIGGGHTS dumps, checked into a ``Packing``.

CSV: a header naming the columns ``x, y, z, radius`` and optionally
``material`` (any order, case-insensitive, extra columns ignored; ``#`` lines
are comments; a UTF-8 byte-order mark is accepted). Lengths in m at t_ref.
The box is given apart: ``box = [Lx, Ly, H0]``; ``Ly = 0`` declares a 2-D
packing (every y equal, a monolayer in x-z whose layer depth, used for stress
and k_eff, is the mean diameter).

Dump: the text format of LAMMPS' and LIGGGHTS' ``dump custom`` (``ITEM:
TIMESTEP``, ``ITEM: NUMBER OF ATOMS``, ``ITEM: BOX BOUNDS xx yy zz``, ``ITEM:
ATOMS id type x y z radius ...`` in any column order). The last snapshot of
the file is read; particles are ordered by id. Coordinates may be ``x``,
``xu`` or ``xs`` (scaled); sizes ``radius`` or ``diameter``. The bounds give
the box when none is passed, shifted so that the cold wall is z = 0: ``pp``
laterally means periodic sides, ``f``/``s``/``m`` side walls; z must be
bounded, and a shrink-wrapped z (``s``, ``m``) is taken from the spheres'
surfaces (LAMMPS wraps the centres). A 2-D LAMMPS dump (every z equal, z
periodic: the simulation was in x-y) is turned into our x-z monolayer. ``type``
selects the material (``materials[type]``); without it every sphere has
``default_material``.

Checks, each a one-line ``InvalidScene`` naming the file and the row (CSV:
data row and line; dump: atom row and line): an empty file, missing columns,
a non-numeric, NaN or infinite value, a radius <= 0, a centre outside the box,
a wall overlap 2 (R - d) above ``OVERLAP_BOUND`` R, a pair overlap above
``OVERLAP_BOUND`` times the smaller radius (the pair named), and a file
larger than ``MAX_BYTES``. Smaller overlaps are kept: they are contacts, and
the solver decides their force.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Union

import numpy as np

from ..errors import InvalidScene
from ..materials import Material, lookup
from .geometry import SIDES, Packing
from .pairs import near_pairs, separations

#: Largest file read (bytes): far above any packing a direct solve can take (1e6 spheres is ~60 MB of CSV).
MAX_BYTES = 1 << 30

#: Largest overlap kept, a fraction of the smaller radius (a wall: of the radius, with the ghost overlap
#: 2 (R - d)). Hertz contacts at the strains this model is valid for overlap far less (a/R < 0.1 is
#: gamma/R* < 0.01); anything beyond is a unit or export error, not a contact.
OVERLAP_BOUND = 0.05

DUMP_SUFFIXES = (".dump", ".lammpstrj", ".liggghts", ".dmp")

MaterialSpec = Union[Material, str, Mapping]
PathLike = Union[str, os.PathLike]

_ROLE_NAMES = {"x": ("x", "xu", "xs"), "y": ("y", "yu", "ys"), "z": ("z", "zu", "zs")}


# ------------------------------------------------------------------ public API
def read(path: PathLike, box: Sequence[float] | None = None, materials=None,
         default_material: MaterialSpec | None = None, source: str | None = None,
         sides: str | None = None) -> Packing:
    """A packing from ``path``: a LAMMPS/LIGGGHTS dump (by extension ``.dump``, ``.lammpstrj``,
    ``.liggghts``, ``.dmp`` or a first line ``ITEM:``) or else a CSV table; arguments as for
    ``read_csv`` and ``read_dump`` (a CSV needs ``box``)."""
    name = source or os.fspath(path)
    text = _read_text(path, name, MAX_BYTES)
    if _is_dump(os.fspath(path), text):
        return _dump_from_text(text, name, materials, default_material, box, sides, OVERLAP_BOUND)
    return _csv_from_text(text, name, box, materials, default_material, sides, OVERLAP_BOUND)


def read_csv(path: PathLike, box: Sequence[float] | None, materials: Mapping | None = None,
             default_material: MaterialSpec | None = None, source: str | None = None, *,
             sides: str | None = None, max_bytes: int = MAX_BYTES,
             overlap_bound: float = OVERLAP_BOUND) -> Packing:
    """The packing in the CSV file ``path`` (columns x, y, z, radius[, material], m at t_ref).

    ``box = [Lx, Ly, H0]`` (m): lateral periods or side-wall spacings and the reference wall gap;
    ``Ly = 0`` makes a 2-D monolayer; ``None`` takes the box from a comment line
    ``# box = [Lx, Ly, H0]`` as ``write_csv`` writes it. ``materials``: a scene's material table (name -> Material,
    library name or inline table {E, nu, k, alpha}); names not in it are looked up in the library.
    ``default_material`` is used for every row when there is no material column (and for empty
    cells). ``source`` names the file in messages (default ``path``). ``sides``: 'periodic' (x, y
    wrapped into the periods) or 'walls'; ``None``: from a comment ``sides = ...``, else 'periodic'. Raises ``InvalidScene`` naming the file and row.
    """
    name = source or os.fspath(path)
    text = _read_text(path, name, max_bytes)
    return _csv_from_text(text, name, box, materials, default_material, sides, overlap_bound)


def read_dump(path: PathLike, materials=None, default_material: MaterialSpec | None = None,
              box: Sequence[float] | None = None, *, sides: str | None = None,
              source: str | None = None, max_bytes: int = MAX_BYTES,
              overlap_bound: float = OVERLAP_BOUND) -> Packing:
    """The last snapshot of the LAMMPS/LIGGGHTS dump ``path``, ordered by atom id.

    ``materials`` maps the atom ``type`` to a material: a mapping {type: Material, library name or
    inline table} (keys int or str) or a sequence (type 1 is its first entry); ``default_material``
    covers types it does not name (and dumps without ``type``). ``box = [Lx, Ly, H0]`` (m)
    overrides the dump's bounds (its lower bounds stay the origin); ``sides`` overrides the
    bounds' flags. Raises ``InvalidScene`` naming the file and row.
    """
    name = source or os.fspath(path)
    text = _read_text(path, name, max_bytes)
    return _dump_from_text(text, name, materials, default_material, box, sides, overlap_bound)


# ------------------------------------------------------------------ file text
def _read_text(path: PathLike, name: str, max_bytes: int) -> str:
    try:
        size = os.path.getsize(path)
    except OSError as exc:
        raise InvalidScene(f"cannot read the packing file: {exc.strerror or exc}", key="packing.file",
                           source=name) from None
    if os.path.isdir(path):
        raise InvalidScene("is a directory, not a packing file", key="packing.file", source=name)
    if size > max_bytes:
        raise InvalidScene(f"the file has {size} bytes, above the bound of {max_bytes} bytes "
                           "(thermoopt.packing.files.MAX_BYTES)", key="packing.file", source=name)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise InvalidScene(f"cannot read the packing file: {exc.strerror or exc}", key="packing.file",
                           source=name) from None
    try:
        text = raw.decode("utf-8-sig")  # spreadsheets write a byte-order mark
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise InvalidScene(f"line {line}: not UTF-8 text (a packing file is CSV or a LAMMPS text dump)",
                           key="packing.file", source=name) from None
    if not text.strip():
        raise InvalidScene("the file is empty; it needs a header and one row per sphere",
                           key="packing.file", source=name)
    return text


def _is_dump(path: str, text: str) -> bool:
    if path.lower().endswith(DUMP_SUFFIXES):
        return True
    first = next((line for line in text.splitlines() if line.strip()), "")
    return first.lstrip().startswith("ITEM:")


def _bad(name: str, message: str, key: str = "packing.file") -> InvalidScene:
    return InvalidScene(message, key=key, source=name)


# ------------------------------------------------------------------ CSV
def _csv_from_text(text, name, box, materials, default_material, sides, bound) -> Packing:
    comment_box, comment_sides = _comment_box(text)
    if box is None:
        if comment_box is None:
            raise InvalidScene("a CSV packing needs packing.box = [Lx, Ly, H0] (m; Ly = 0 for a 2-D monolayer)",
                               key="packing.box", source=name)
        box = comment_box
    sides = sides or comment_sides or "periodic"
    Lx, Ly, H0 = _check_box(box, name)
    if sides not in SIDES:
        raise _bad(name, f"packing.sides = {sides!r}; allowed: {', '.join(SIDES)}", "packing.sides")
    lines = [(k + 1, line) for k, line in enumerate(text.splitlines())
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise _bad(name, "the file has only comments; it needs a header x, y, z, radius[, material] and rows")
    header_line, header = lines[0]
    cols = [c.strip().strip('"').strip().lower() for c in header.split(",")]
    need = ["x", "y", "z", "radius"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise _bad(name, f"line {header_line}: the header lacks column(s) {', '.join(missing)} "
                         f"(found {', '.join(c for c in cols if c) or 'nothing'}; needs x, y, z, radius[, material])")
    rows = lines[1:]
    if not rows:
        raise _bad(name, "the file has a header but no rows; it needs one row per sphere")
    index = [cols.index(c) for c in need]
    mcol = cols.index("material") if "material" in cols else None
    fields = []
    labels = []
    for k, (lineno, line) in enumerate(rows, start=1):
        parts = [p.strip().strip('"').strip() for p in line.split(",")]
        if len(parts) < len(cols):
            raise _bad(name, f"row {k} (line {lineno}): {len(parts)} values, the header has {len(cols)} columns")
        fields.append([parts[i] for i in index])
        labels.append(parts[mcol] if mcol is not None else "")
    where = [f"row {k} (line {ln})" for k, (ln, _) in enumerate(rows, start=1)]
    data = _numbers(fields, need, name, where)
    centres, radii = data[:, :3].copy(), data[:, 3].copy()
    dim = 2 if Ly == 0 else 3
    if dim == 2:
        off = np.flatnonzero(centres[:, 1] != centres[0, 1])
        if len(off):
            raise _bad(name, f"{where[off[0]]}: y = {float(centres[off[0], 1])!r} differs from the first row's "
                             f"{float(centres[0, 1])!r}; box Ly = 0 declares a 2-D packing with every y equal")
        Ly = float(2.0 * radii.mean())
    index_of, mats, names = _material_table(labels, materials, default_material, name, where)
    return _checked(name, where, centres, radii, index_of, mats, names, Lx, Ly, H0, sides, dim, bound)


def _comment_box(text):
    """``box`` and ``sides`` from the comment line ``write_csv`` puts first, or None."""
    import re

    for line in text.splitlines():
        if not line.lstrip().startswith("#"):
            break
        m = re.search(r"box\s*=\s*\[([^\]]*)\]", line)
        if m:
            try:
                box = [float(v) for v in m.group(1).split(",")]
            except ValueError:
                return None, None
            found = re.search(r"sides\s*=\s*(\w+)", line)
            return box, (found.group(1) if found else None)
    return None, None


def _check_box(box, name):
    text = "packing.box = [Lx, Ly, H0] (m): Lx > 0, Ly >= 0 (0: a 2-D monolayer), H0 > 0"
    try:
        values = [float(v) for v in box]
    except (TypeError, ValueError):
        raise _bad(name, f"packing.box = {box!r} is not a list of three numbers; allowed: {text}",
                   "packing.box") from None
    if len(values) != 3 or any(isinstance(v, bool) for v in box):
        raise _bad(name, f"packing.box = {box!r} needs three lengths; allowed: {text}", "packing.box")
    Lx, Ly, H0 = values
    if not all(math.isfinite(v) for v in values) or Lx <= 0 or Ly < 0 or H0 <= 0:
        raise _bad(name, f"packing.box = {box!r} is out of range; allowed: {text}", "packing.box")
    return Lx, Ly, H0


def _numbers(fields, columns, name, where) -> np.ndarray:
    """The table as floats; the first bad cell is named by row and column."""
    try:
        data = np.array(fields, dtype=float)
    except ValueError:
        data = None
    if data is None:
        for k, row in enumerate(fields):
            for col, value in zip(columns, row):
                try:
                    float(value)
                except ValueError:
                    shown = repr(value) if value else "an empty value"
                    raise _bad(name, f"{where[k]}: {col} = {shown} is not a number") from None
    bad = np.argwhere(~np.isfinite(data))
    if len(bad):
        k, c = bad[0]
        raise _bad(name, f"{where[k]}: {columns[c]} = {float(data[k, c])!r} is not a finite number")
    return data


# ------------------------------------------------------------------ materials
def _material_table(labels, table, default, name, where, types=False):
    """Per-row material index, the tuple of distinct materials, and the label each was given by.

    A label is looked up in ``table`` (case-insensitive), then, for CSV names, in the library; an
    empty label, or a dump type the table does not name, takes ``default``."""
    resolved: dict[str, int] = {}
    mats: list[Material] = []
    names: list[str] = []
    index = np.empty(len(labels), dtype=int)
    for k, label in enumerate(labels):
        key = label.strip()
        if key not in resolved:
            mat = _find(key, table, name, where[k]) if key else None
            if mat is None and key and not types:
                try:
                    mat = lookup(key, where="material")
                except InvalidScene as exc:
                    raise _bad(name, f"{where[k]}: {exc.detail}", "packing.material") from None
            if mat is None and default is not None:
                mat = _as_material(default, "default_material", name)
            if mat is None:
                what = f"{key} has no material" if types and key else "no material (no material column or an empty cell)"
                raise _bad(name, f"{where[k]}: {what} and no default is given; give packing.material",
                           "packing.material")
            pos = next((i for i, m in enumerate(mats) if m == mat), None)
            if pos is None:
                mats.append(mat)
                names.append(key if key and (not types or _find(key, table, name, where[k])) else mat.name)
                pos = len(mats) - 1
            resolved[key] = pos
        index[k] = resolved[key]
    return index, tuple(mats), tuple(names)


def _find(key: str, table, name: str, where: str) -> Material | None:
    for label, spec in (table or {}).items():
        if str(label) == key or str(label).strip().lower() == key.lower():
            return _as_material(spec, f"materials.{label}", name)
    return None


def _as_material(spec, key: str, name: str) -> Material:
    if isinstance(spec, Material):
        return spec
    if isinstance(spec, str):
        try:
            return lookup(spec, where=key)
        except InvalidScene as exc:
            raise _bad(name, exc.detail, key) from None
    if isinstance(spec, Mapping):
        try:
            return Material(**dict(spec))
        except TypeError as exc:
            raise _bad(name, f"{key} = {dict(spec)!r} is not a material ({exc}); an inline material "
                             "needs E, nu, k, alpha", key) from None
    raise _bad(name, f"{key} = {spec!r} is not a material; give a library name or {{E, nu, k, alpha}}", key)


# ------------------------------------------------------------------ dumps
def _dump_from_text(text, name, materials, default_material, box, sides, bound) -> Packing:
    lines = text.splitlines()
    starts = [k for k, line in enumerate(lines) if line.strip().startswith("ITEM: TIMESTEP")]
    if not starts:
        raise _bad(name, "not a LAMMPS/LIGGGHTS dump: no 'ITEM: TIMESTEP' line")
    start = starts[-1]
    items = {}
    for k in range(start, len(lines)):
        line = lines[k].strip()
        for item, prefix in (("NUMBER", "ITEM: NUMBER OF ATOMS"), ("BOX", "ITEM: BOX BOUNDS"), ("ATOMS", "ITEM: ATOMS")):
            if line.startswith(prefix):
                items[item] = k
        if "ATOMS" in items:
            break
    for item, label in (("NUMBER", "ITEM: NUMBER OF ATOMS"), ("BOX", "ITEM: BOX BOUNDS"),
                        ("ATOMS", "ITEM: ATOMS ...")):
        if item not in items:
            raise _bad(name, f"line {start + 1}: the last snapshot has no '{label}' section")
    n_line = items["NUMBER"] + 1
    try:
        n = int(lines[n_line].strip())
    except (IndexError, ValueError):
        raise _bad(name, f"line {n_line + 1}: NUMBER OF ATOMS is not an integer") from None
    if n <= 0:
        raise _bad(name, f"line {n_line + 1}: the last snapshot has {n} atoms; a packing needs at least one")
    bounds, flags = _box_bounds(lines, items["BOX"], name)
    header_at = items["ATOMS"]
    cols = lines[header_at].split()[2:]
    role = _atom_columns(cols, name, header_at + 1)
    body = lines[header_at + 1: header_at + 1 + n]
    if len(body) < n or any(not line.strip() for line in body):
        got = sum(1 for line in body if line.strip())
        raise _bad(name, f"line {header_at + 1}: the last snapshot lists {got} atoms, NUMBER OF ATOMS says {n} "
                         "(a truncated dump?)")
    where = [f"atom row {i + 1} (line {header_at + 2 + i})" for i in range(n)]
    rows = [line.split() for line in body]
    for i, row in enumerate(rows):
        if len(row) != len(cols):
            raise _bad(name, f"{where[i]}: {len(row)} values, ITEM: ATOMS names {len(cols)} columns")
    wanted = [r for r in ("id", "type", "x", "y", "z", "radius") if r in role]
    data = _numbers([[row[role[r]] for r in wanted] for row in rows],
                    [cols[role[r]] for r in wanted], name, where)
    get = {r: data[:, wanted.index(r)] for r in wanted}
    if "id" in get:
        ids = get["id"]
        order = np.argsort(ids, kind="stable")
        dup = np.flatnonzero(np.diff(ids[order]) == 0)
        if len(dup):
            a, b = sorted(order[dup[0]: dup[0] + 2])
            raise _bad(name, f"{where[b]}: atom id {int(ids[b])} repeats {where[a]}")
        where = [f"atom id {int(ids[i])} (line {header_at + 2 + i})" for i in range(n)]
    else:
        order = np.arange(n)
    lo, hi = bounds[:, 0], bounds[:, 1]
    centres = np.column_stack([get["x"], get["y"], get["z"]])
    for axis, c in enumerate("xyz"):
        if cols[role[c]].endswith("s"):  # scaled coordinates
            centres[:, axis] = lo[axis] + centres[:, axis] * (hi[axis] - lo[axis])
    radii = get["radius"] * (0.5 if cols[role["radius"]] == "diameter" else 1.0)
    types = get["type"].astype(int) if "type" in get else np.zeros(n, dtype=int)
    centres, radii, types = centres[order], radii[order], types[order]
    where = [where[i] for i in order]

    flat = len(set(centres[:, 2])) == 1 and flags[2] == "pp"
    if flat:  # LAMMPS' 2-D runs are in x-y; ours are monolayers in x-z
        centres = np.column_stack([centres[:, 0], np.zeros(n), centres[:, 1]])
        lo = np.array([lo[0], 0.0, lo[1]])
        hi = np.array([hi[0], 0.0, hi[1]])
        flags = [flags[0], "pp", flags[1]]
    if flags[2] == "pp" and box is None:
        raise _bad(name, f"line {items['BOX'] + 1}: the box is periodic in z ('pp'); a packing lies between "
                         "walls in z (f, s or m), or give packing.box")
    if flags[2][0] in "sm" or flags[2][1] in "sm":
        zlo = (centres[:, 2] - radii).min() if flags[2][0] in "sm" else lo[2]
        zhi = (centres[:, 2] + radii).max() if flags[2][1] in "sm" else hi[2]
        lo[2], hi[2] = zlo, zhi
    lateral = flags[:1] if flat else flags[:2]
    if sides is None:
        periodic = [f == "pp" for f in lateral]
        if any(periodic) and not all(periodic):
            raise _bad(name, f"line {items['BOX'] + 1}: BOX BOUNDS {' '.join(flags)}: x and y must both be "
                             "periodic (pp) or both bounded; give packing.sides", "packing.sides")
        sides = "periodic" if all(periodic) else "walls"
    centres = centres - np.array([lo[0], lo[1], lo[2]])
    if box is None:
        Lx, Ly, H0 = float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(hi[2] - lo[2])
        dim = 2 if flat else 3
    else:
        Lx, Ly, H0 = _check_box(box, name)
        dim = 2 if Ly == 0 else 3
    if dim == 2:
        off = np.flatnonzero(centres[:, 1] != centres[0, 1])
        if len(off):
            raise _bad(name, f"{where[off[0]]}: y differs from the first atom's; a 2-D packing needs every y equal")
        Ly = float(2.0 * radii.mean())
    labels = [f"type {t}" for t in types]
    table = _type_table(materials, default_material, name)
    index_of, mats, names = _material_table(labels if "type" in get else [""] * n,
                                            table, default_material, name, where, types=True)
    if sides not in SIDES:
        raise _bad(name, f"packing.sides = {sides!r}; allowed: {', '.join(SIDES)}", "packing.sides")
    return _checked(name, where, centres, radii, index_of, mats, names, Lx, Ly, H0, sides, dim, bound)


def _box_bounds(lines, at, name):
    head = lines[at].split()[3:]
    if len(head) == 6 or len(head) == 3 and head[0] == "xy":
        raise _bad(name, f"line {at + 1}: a triclinic box (xy xz yz) is not supported; the walls must be "
                         "the planes z = lo and z = hi")
    flags = head if len(head) == 3 else ["pp", "pp", "ff"]
    flags = [f if len(f) == 2 else f * 2 for f in flags]
    bounds = []
    for k in range(3):
        try:
            parts = lines[at + 1 + k].split()
            lo, hi = float(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            raise _bad(name, f"line {at + 2 + k}: BOX BOUNDS needs 'lo hi' for x, y and z") from None
        if len(parts) > 2:
            raise _bad(name, f"line {at + 2 + k}: a triclinic box (tilt factors) is not supported")
        if not (math.isfinite(lo) and math.isfinite(hi) and hi >= lo):
            raise _bad(name, f"line {at + 2 + k}: BOX BOUNDS {lo!r} {hi!r} is not a finite interval lo <= hi")
        bounds.append((lo, hi))
    return np.array(bounds), flags


def _atom_columns(cols, name, lineno):
    lower = [c.lower() for c in cols]
    role = {}
    for r in ("id", "type"):
        if r in lower:
            role[r] = lower.index(r)
    for r, names in _ROLE_NAMES.items():
        found = next((c for c in names if c in lower), None)
        if found is not None:
            role[r] = lower.index(found)
    for c in ("radius", "diameter"):
        if c in lower:
            role["radius"] = lower.index(c)
            break
    missing = [r for r in ("x", "y", "z") if r not in role]
    if missing:
        raise _bad(name, f"line {lineno}: ITEM: ATOMS has no {', '.join(missing)} column(s) "
                         f"(found {' '.join(cols)})")
    if "radius" not in role:
        raise _bad(name, f"line {lineno}: ITEM: ATOMS has no radius (or diameter) column: a dump without radii "
                         "(add 'radius' to the dump custom command)")
    return role


def _type_table(materials, default, name) -> dict:
    """Atom types (as strings) -> material specs."""
    if materials is None:
        return {}
    if isinstance(materials, Mapping):
        return {f"type {str(k).strip()}": v for k, v in materials.items()}
    if isinstance(materials, Sequence) and not isinstance(materials, str):
        return {f"type {t}": v for t, v in enumerate(materials, start=1)}
    raise _bad(name, f"materials = {materials!r}: give a table {{type: material}} or a list (type 1 first)",
               "packing.materials")


# ------------------------------------------------------------------ geometry checks
def _checked(name, where, centres, radii, material, mats, names, Lx, Ly, H0, sides, dim, bound) -> Packing:
    """Refuse radii <= 0, centres outside the box and overlaps above ``bound``; wrap periodic coordinates."""
    bad = np.flatnonzero(~(radii > 0))
    if len(bad):
        raise _bad(name, f"{where[bad[0]]}: radius = {float(radii[bad[0]])!r} is not > 0 (m)")
    z = centres[:, 2]
    out = np.flatnonzero((z < 0) | (z > H0))
    if len(out):
        i = out[0]
        raise _bad(name, f"{where[i]}: the centre z = {z[i]:.6g} m is outside the box 0 <= z <= H0 = {H0:.6g} m")
    lateral = [(0, "x", Lx)] + ([(1, "y", Ly)] if dim == 3 else [])
    if sides == "walls":
        for axis, label, L in lateral:
            c = centres[:, axis]
            out = np.flatnonzero((c < 0) | (c > L))
            if len(out):
                i = out[0]
                raise _bad(name, f"{where[i]}: the centre {label} = {c[i]:.6g} m is outside the side walls "
                                 f"0 <= {label} <= L{label} = {L:.6g} m")
    else:
        for axis, label, L in lateral:
            wide = np.flatnonzero(2 * radii > L)
            if len(wide):
                i = wide[0]
                raise _bad(name, f"{where[i]}: the sphere's diameter {2 * radii[i]:.6g} m exceeds the period "
                                 f"L{label} = {L:.6g} m (it would touch its own image)", "packing.box")
            centres[:, axis] = np.mod(centres[:, axis], L)
    walls = [("the cold wall z = 0", z), ("the hot wall z = H0", H0 - z)]
    if sides == "walls":
        for axis, label, L in lateral:
            walls += [(f"the side wall {label} = 0", centres[:, axis]),
                      (f"the side wall {label} = L{label}", L - centres[:, axis])]
    for wall, d in walls:
        ghost = 2.0 * (radii - d)
        deep = np.flatnonzero(ghost > bound * radii)
        if len(deep):
            i = deep[0]
            raise _bad(name, f"{where[i]}: the sphere overlaps {wall} by 2 (R - d) = {ghost[i] / radii[i]:.3g} R, "
                             f"above the bound {bound:g} R (thermoopt.packing.files.OVERLAP_BOUND); "
                             f"{len(deep)} sphere(s) do")
    _check_pairs(name, where, centres, radii, Lx, Ly, sides, dim, bound)
    try:
        return Packing(centres=centres, radii=radii, material=material, materials=mats, Lx=Lx, Ly=Ly, H0=H0,
                       sides=sides, dim=dim, source=name, names=names)
    except InvalidScene as exc:
        raise _bad(name, exc.detail, exc.key or "packing.file") from None


def _check_pairs(name, where, centres, radii, Lx, Ly, sides, dim, bound) -> None:
    lengths = (Lx, Ly) if sides == "periodic" else None
    pairs = near_pairs(centres, 2.0 * float(radii.max()), lengths, dims=dim)
    if not len(pairs):
        return
    d = np.linalg.norm(separations(centres, pairs, lengths, dim), axis=1)
    overlap = radii[pairs[:, 0]] + radii[pairs[:, 1]] - d
    relative = overlap / np.minimum(radii[pairs[:, 0]], radii[pairs[:, 1]])
    deep = np.flatnonzero(relative > bound)
    if not len(deep):
        return
    first = deep[np.lexsort((pairs[deep, 1], pairs[deep, 0]))[0]]  # the earliest rows, whatever the tree's order
    i, j = pairs[first]
    raise _bad(name, f"{where[i]} and {where[j]}: the spheres overlap by {relative[first]:.3g} of the smaller "
                     f"radius, above the bound {bound:g} (thermoopt.packing.files.OVERLAP_BOUND); "
                     f"{len(deep)} pair(s) do")
