"""A solved packing as a VTK unstructured grid (``.vtu``) for ParaView.

Written directly as VTK XML (no extra dependency): inline base64 binary
arrays, little-endian, UInt32 headers, the layout meshio writes and ParaView
reads. Binary rather than ASCII because VTK's ASCII parser does not read NaN,
which marks values that do not exist (the temperature of a rattler).

Contents:

- one point and one vertex cell per sphere, point data ``radius`` (m),
  ``particle`` (the 0-based index) and every array of ``fields`` (e.g. ``T``
  in K, ``displacement`` in m as a 3-vector);
- one line cell per contact, cell data ``i``, ``j`` and every array of
  ``contact_fields`` (e.g. ``force`` in N, ``heat`` in W); vertex cells carry
  NaN there, and their own index as ``i`` and ``j``;
- cell data ``kind``: 0 sphere, 1 pair contact, 2 wall contact.

A wall contact (j = -1 cold wall, -2 hot wall, -3 side wall) ends at an extra
point on the wall (``particle`` = j there, radius 0, the other point data
NaN). A pair contact across a periodic side ends at an extra point, the
minimum image of j beside i (``particle`` = j, radius 0, j's point data), so
no line crosses the box. In ParaView: Glyph (sphere, scale by ``radius``,
scale factor 2 since the glyph's size is a diameter) on the points, Tube on
the lines coloured by ``force``.
"""
from __future__ import annotations

import base64
import os
from collections.abc import Mapping, Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from ..io import atomic_write
from ..model import COLD_WALL, HOT_WALL, SIDE_WALL

VTK_VERTEX, VTK_LINE = 1, 3


def write_vtu(path: str | os.PathLike, centres, radii, fields: Mapping[str, Sequence] | None,
              contacts_i, contacts_j, contact_fields: Mapping[str, Sequence] | None = None, *,
              box: Sequence[float] | None = None, sides: str = "periodic") -> None:
    """Write spheres and contacts to ``path`` (.vtu), atomically.

    ``centres``: (N, 3) m, as solved; ``radii``: (N,) m; ``fields``: point arrays of shape (N,) or
    (N, 3) (e.g. ``{"T": T, "displacement": u}``; NaN where a value does not exist);
    ``contacts_i``, ``contacts_j``: (C,) 0-based particle indices, ``j`` < 0 a wall as in
    INTERFACE.md; ``contact_fields``: cell arrays of shape (C,) or (C, 3) (e.g. ``force``, ``heat``).
    ``box = (Lx, Ly, H)`` (m, the solved wall gap H) places wall contact points on the walls and,
    with ``sides = 'periodic'``, draws contacts through periodic sides to the minimum image;
    without it, a wall contact ends on the sphere's surface towards the wall.
    """
    x = _array(centres, "centres", 3)
    n = len(x)
    r = _array(radii, "radii", 1, n)
    ci = np.asarray(contacts_i, dtype=np.int64).reshape(-1)
    cj = np.asarray(contacts_j, dtype=np.int64).reshape(-1)
    if ci.shape != cj.shape:
        raise ValueError(f"contacts_i has {ci.size} entries but contacts_j {cj.size}")
    if len(ci) and (ci.min() < 0 or ci.max() >= n or cj.max() >= n or cj.min() < SIDE_WALL):
        raise ValueError(f"contact indices must be particles 0..{n - 1} (j may also be -1, -2, -3: the walls)")
    c = len(ci)
    pfields = {name: _array(v, f"fields[{name!r}]", None, n) for name, v in (fields or {}).items()}
    cfields = {name: _array(v, f"contact_fields[{name!r}]", None, c) for name, v in (contact_fields or {}).items()}

    extra_pos, extra_of = [], []  # extra points: position, and the particle index they stand for (or a wall)
    ends = np.empty(c, dtype=np.int64)
    lengths = None if box is None or sides != "periodic" else (float(box[0]), float(box[1]))
    for k in range(c):
        i, j = int(ci[k]), int(cj[k])
        if j >= 0:
            d = x[j] - x[i]
            if lengths is not None:
                shift = np.array([L * np.round(d[a] / L) if L > 0 else 0.0 for a, L in enumerate(lengths)] + [0.0])
                if shift.any():
                    extra_pos.append(x[j] - shift)
                    extra_of.append(j)
                    ends[k] = n + len(extra_pos) - 1
                    continue
            ends[k] = j
        else:
            extra_pos.append(_wall_point(x, r, i, j, box))
            extra_of.append(j)
            ends[k] = n + len(extra_pos) - 1
    m = len(extra_pos)
    points = np.vstack([x, np.reshape(extra_pos, (m, 3))]) if m else x
    of = np.asarray(extra_of, dtype=np.int64)

    def extend(values, image_values):
        """Point data over spheres then extra points: j's values at a periodic image, NaN at a wall."""
        if not m:
            return values
        tail = np.full((m,) + values.shape[1:], np.nan)
        images = of >= 0
        tail[images] = image_values[of[images]]
        return np.concatenate([values.astype(float), tail])

    point_data = {"radius": np.concatenate([r, np.zeros(m)]),
                  "particle": np.concatenate([np.arange(n), of]).astype(np.int64)}
    for name, v in pfields.items():
        point_data[name] = extend(v, v)

    connectivity = np.concatenate([np.arange(n, dtype=np.int64), np.column_stack([ci, ends]).reshape(-1)])
    offsets = np.concatenate([np.arange(1, n + 1), n + 2 * np.arange(1, c + 1)]).astype(np.int64)
    types = np.concatenate([np.full(n, VTK_VERTEX), np.full(c, VTK_LINE)]).astype(np.uint8)
    cell_data = {"kind": np.concatenate([np.zeros(n), np.where(cj >= 0, 1, 2)]).astype(np.int64),
                 "i": np.concatenate([np.arange(n), ci]).astype(np.int64),
                 "j": np.concatenate([np.arange(n), cj]).astype(np.int64)}
    for name, v in cfields.items():
        cell_data[name] = np.concatenate([np.full((n,) + v.shape[1:], np.nan), v.astype(float)])

    with atomic_write(path) as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
                 'byte_order="LittleEndian" header_type="UInt32">\n<UnstructuredGrid>\n')
        fh.write(f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{n + c}">\n')
        fh.write('<PointData Scalars="radius">\n')
        for name, v in point_data.items():
            fh.write(_data_array(name, v))
        fh.write("</PointData>\n<CellData>\n")
        for name, v in cell_data.items():
            fh.write(_data_array(name, v))
        fh.write("</CellData>\n<Points>\n")
        fh.write(_data_array("Points", points))
        fh.write("</Points>\n<Cells>\n")
        for name, v in (("connectivity", connectivity), ("offsets", offsets), ("types", types)):
            fh.write(_data_array(name, v))
        fh.write("</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


def _wall_point(x, r, i, j, box):
    """Where the contact line of sphere i with wall j ends: on the wall plane, or the sphere's surface."""
    p = x[i].copy()
    if j == COLD_WALL:
        p[2] = 0.0 if box is not None else p[2] - r[i]
    elif j == HOT_WALL:
        p[2] = float(box[2]) if box is not None else p[2] + r[i]
    else:  # the side wall nearest the sphere
        if box is not None:
            faces = [(p[0], 0, 0.0), (float(box[0]) - p[0], 0, float(box[0]))]
            if box[1] > 0:
                faces += [(p[1], 1, 0.0), (float(box[1]) - p[1], 1, float(box[1]))]
            _, axis, value = min(faces)
            p[axis] = value
        else:
            lo, hi = x[:, 0].min(), x[:, 0].max()
            p[0] += -r[i] if p[0] - lo < hi - p[0] else r[i]
    return p


_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}


def _data_array(name: str, values: np.ndarray) -> str:
    v = np.ascontiguousarray(values)
    if v.dtype not in _TYPES:
        v = v.astype(np.int64 if np.issubdtype(v.dtype, np.integer) or v.dtype == bool else np.float64)
    v = v.astype(v.dtype.newbyteorder("<"), copy=False)
    comps = 1 if v.ndim == 1 else v.shape[1]
    raw = v.tobytes()
    text = base64.b64encode(np.uint32(len(raw)).astype("<u4").tobytes() + raw).decode("ascii")
    return (f'<DataArray type="{_TYPES[np.dtype(v.dtype.newbyteorder("="))]}" Name={quoteattr(name)} '
            f'NumberOfComponents="{comps}" format="binary">\n{text}\n</DataArray>\n')


def _array(values, what: str, comps: int | None, length: int | None = None) -> np.ndarray:
    a = np.asarray(values)
    if a.dtype == object:
        a = np.array([np.nan if v is None else v for v in a.reshape(-1)], dtype=float).reshape(a.shape)
    if comps == 3 or (comps is None and a.ndim == 2):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{what} must have shape (N, 3), not {a.shape}")
    elif a.ndim != 1:
        raise ValueError(f"{what} must be one value per entry, shape (N,) or (N, 3), not {a.shape}")
    if length is not None and len(a) != length:
        raise ValueError(f"{what} has {len(a)} entries, expected {length}")
    if not np.issubdtype(a.dtype, np.number) and a.dtype != bool:
        raise ValueError(f"{what} must be numbers, not {a.dtype}")
    return a if a.dtype != np.float32 else a.astype(float)
