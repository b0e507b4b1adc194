"""Output formats and tables: CSV, Parquet and NetCDF files of a sweep, and the table objects returned.

A finished CSV journal is converted to Parquet (pyarrow) or NetCDF (netCDF4)
in a stream, written atomically. The table returned to Python is a pandas
DataFrame when pandas is installed, else a numpy structured array with the
same columns; ``read_table`` reads any of the three formats back into one.
"""
from __future__ import annotations

import csv
import io as _stdio
import os
from typing import Mapping, Sequence

import numpy as np

from ..errors import InvalidScene
from ..io import atomic_path, atomic_write
from .plan import COLUMNS, Plan

FORMATS = ("csv", "parquet", "netcdf")
#: Units of the result columns (NetCDF attributes).
UNITS = {"force": "N", "heat": "W", "stress": "Pa", "k_eff": "W/(m K)", "residual": "1"}


#: Extensions of --out and the format each means ("" is CSV).
EXTENSIONS = {".csv": "csv", "": "csv", ".parquet": "parquet", ".pq": "parquet", ".nc": "netcdf", ".nc4": "netcdf",
              ".cdf": "netcdf"}


def format_for(out: str | None, fmt: str | None) -> str:
    """The output format: ``fmt`` if given (checked), else from the extension of ``out`` (default csv)."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise InvalidScene(f"format = {fmt!r}; allowed: {', '.join(FORMATS)}", key="--format")
        return fmt
    ext = os.path.splitext(out or "")[1].lower()
    return EXTENSIONS.get(ext, "csv")


def require_format_library(fmt: str) -> None:
    """InvalidScene saying how to install it if the library ``fmt`` needs is missing."""
    need = {"parquet": ("pyarrow", "pip install pyarrow"), "netcdf": ("netCDF4", "pip install netCDF4")}.get(fmt)
    if need is None:
        return
    try:
        __import__(need[0])
    except ImportError:
        raise InvalidScene(f"--format {fmt} needs the {need[0]} package, which is not installed: {need[1]} "
                           "(or write CSV, the default)", key="--format") from None


# ====================================================================== tables
def concat(parts: list[dict], keys: Sequence[str]) -> dict:
    """The columns of several chunks joined, in order."""
    names = list(keys) + list(COLUMNS)
    if not parts:
        return {k: np.array([], dtype=object if k == "message" else float) for k in names}
    out = {}
    for k in names:
        arrs = [p[k] for p in parts]
        if any(a.dtype == object for a in arrs):
            arrs = [a.astype(object) for a in arrs]
        out[k] = np.concatenate(arrs)
    return out


def make_table(cols: Mapping, keys: Sequence[str], kind: str = "auto"):
    """A table of the columns: pandas DataFrame (``kind`` "pandas", or "auto" when pandas is importable),
    else a numpy structured array ("numpy")."""
    names = list(keys) + list(COLUMNS)
    if kind in ("auto", "pandas"):
        try:
            import pandas as pd
        except ImportError:
            if kind == "pandas":
                raise
        else:
            return pd.DataFrame({k: cols[k] for k in names}, columns=names)
    arr = np.empty(len(cols[names[0]]) if names else 0, dtype=[(k, cols[k].dtype) for k in names])
    for k in names:
        arr[k] = cols[k]
    return arr


def read_table(path: str | os.PathLike, kind: str = "auto"):
    """Read a sweep's output (CSV, or Parquet / NetCDF with their libraries) back into a table."""
    path = os.fspath(path)
    fmt = format_for(path, None)
    if fmt == "parquet":
        import pyarrow.parquet as pq

        t = pq.read_table(path)
        cols = {name: _from_arrow(t.column(name)) for name in t.column_names}
        return make_table(cols, [k for k in t.column_names if k not in COLUMNS], kind)
    if fmt == "netcdf":
        return _read_netcdf(path, kind)
    with open(path, newline="", encoding="utf-8") as fh:
        keys, cols = read_csv_columns(fh)
    return make_table(cols, keys, kind)


def read_csv_columns(fh, limit: int | None = None) -> tuple[list[str], dict]:
    """(swept keys, {column: array}) of a sweep CSV open as ``fh``; at most ``limit`` rows."""
    reader = csv.reader(fh)
    header = next(reader)
    keys = header[: len(header) - len(COLUMNS)]
    raw: list[list[str]] = [[] for _ in header]
    for r, row in enumerate(reader):
        if limit is not None and r >= limit:
            break
        for j, v in enumerate(row):
            raw[j].append(v)
    cols = {}
    for j, name in enumerate(header):
        cols[name] = _parse_column(name, raw[j], name in keys)
    return keys, cols


def _parse_column(name: str, vals: list[str], swept: bool) -> np.ndarray:
    if name == "converged":
        return np.array([v == "true" for v in vals], dtype=bool)
    if name == "iterations":
        return np.array([int(v) for v in vals], dtype=np.int64)
    if name == "message":
        arr = np.empty(len(vals), dtype=object)
        arr[:] = vals
        return arr
    if swept:
        try:
            if vals and all(v.lstrip("-").isdigit() for v in vals):
                return np.array([int(v) for v in vals], dtype=np.int64)
            return np.array([float(v) for v in vals], dtype=float)
        except ValueError:
            arr = np.empty(len(vals), dtype=object)
            arr[:] = vals
            return arr
    return np.array([float(v) if v else np.nan for v in vals], dtype=float)


def _from_arrow(col) -> np.ndarray:
    import pyarrow as pa

    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        arr = np.empty(len(col), dtype=object)
        arr[:] = ["" if v is None else v for v in col.to_pylist()]
        return arr
    if pa.types.is_floating(col.type):
        return col.to_numpy(zero_copy_only=False).astype(float)
    return np.asarray(col.to_numpy(zero_copy_only=False))


# ====================================================================== Parquet and NetCDF
def _column_kinds(plan: Plan) -> dict:
    """Each column's type, in column order: int, float, str or bool."""
    kinds = {ax.key: "int" if plan.ints[a] else ("float" if plan.nums[a] is not None else "str")
             for a, ax in enumerate(plan.grid.axes)}
    for k in COLUMNS:
        kinds[k] = {"converged": "bool", "iterations": "int", "message": "str"}.get(k, "float")
    return kinds


def to_parquet(journal: str, out: str, plan: Plan) -> None:
    """Convert the complete CSV ``journal`` to Parquet at ``out`` (atomically), block by block."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    types = {"int": pa.int64(), "float": pa.float64(), "str": pa.string(), "bool": pa.bool_()}
    kinds = _column_kinds(plan)
    conv = pacsv.ConvertOptions(column_types={k: types[v] for k, v in kinds.items()}, true_values=["true"],
                                false_values=["false"], strings_can_be_null=False, quoted_strings_can_be_null=False)
    reader = pacsv.open_csv(journal, read_options=pacsv.ReadOptions(block_size=1 << 24), convert_options=conv)
    with atomic_write(out, "wb") as fh:
        writer = pq.ParquetWriter(fh, reader.schema)
        for rb in reader:
            writer.write_batch(rb)
        writer.close()


def to_netcdf(journal: str, out: str, plan: Plan) -> None:
    """Convert the complete CSV ``journal`` to NetCDF4 at ``out`` (atomically), 4 MB of rows at a time."""
    import netCDF4

    kinds = _column_kinds(plan)
    with atomic_path(out) as tmp:
        ds = netCDF4.Dataset(tmp, "w", format="NETCDF4")
        try:
            ds.createDimension("point", plan.size)
            ds.title = f"thermoopt sweep over {', '.join(plan.grid.keys)}"
            var = {}
            for name, kind in kinds.items():
                dtype = {"int": "i8", "float": "f8", "bool": "i1", "str": str}[kind]
                var[name] = ds.createVariable(name, dtype, ("point",), fill_value=np.nan if kind == "float" else None)
                if name in UNITS:
                    var[name].units = UNITS[name]
            with open(journal, newline="", encoding="utf-8") as fh:
                fh.readline()
                row = 0
                while True:
                    lines = fh.readlines(1 << 22)
                    if not lines:
                        break
                    _, cols = read_csv_columns(_stdio.StringIO(plan.header + "".join(lines)))
                    k = len(cols["converged"])
                    for name, kind in kinds.items():
                        v = cols[name]
                        var[name][row: row + k] = v.astype(np.int8) if kind == "bool" else (
                            v.astype(object) if kind == "str" else v)
                    row += k
        finally:
            ds.close()


def _read_netcdf(path: str, kind: str):
    import netCDF4

    with netCDF4.Dataset(path) as ds:
        names = list(ds.variables)
        cols = {}
        for name in names:
            v = ds.variables[name][:]
            v = np.ma.filled(v, np.nan) if np.ma.isMaskedArray(v) and v.dtype.kind == "f" else np.asarray(v)
            if name == "converged":
                v = v.astype(bool)
            elif v.dtype.kind in "OU":
                v = v.astype(object)
            cols[name] = v
    return make_table(cols, [k for k in names if k not in COLUMNS], kind)
