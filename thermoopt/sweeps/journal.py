"""The streaming CSV journal of a running sweep, its record, and resuming from them.

Rows are written in grid order, one chunk at a time, flushed and fsynced, to
``OUT.partial``; ``OUT.sweep.json`` records the sweep's fingerprint. A
finished sweep renames the journal to ``OUT`` (or converts it to Parquet or
NetCDF), so ``OUT`` itself is never half-written. Resuming continues from
the journal's last whole row, and refuses a journal of a different sweep.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os

import numpy as np

from ..errors import InvalidScene
from ..io import atomic_write
from .formats import to_netcdf, to_parquet
from .plan import COLUMNS, RECORD_VERSION, Plan


class SweepFileError(InvalidScene):
    """An output file that cannot be resumed, or that a new sweep would clobber.

    A subclass of InvalidScene, so the command line reports it in one line
    with exit status 2.
    """


def _fsync_dir(path: str) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(os.path.dirname(os.path.abspath(path)) or ".", os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class Journal:
    """Append-only CSV of a running sweep: whole rows, one chunk per write, each flushed and fsynced."""

    def __init__(self, path: str, fresh_header: str | None = None):
        self.path = path
        if fresh_header is not None:
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            self.write(fresh_header)
            _fsync_dir(path)
        else:
            self.fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    def write(self, text: str | bytes) -> None:
        view = memoryview(text.encode("utf-8") if isinstance(text, str) else text)
        while view:  # os.write may write less than asked
            done = os.write(self.fd, view)
            view = view[done:]
        os.fsync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def record_paths(out: str) -> tuple[str, str]:
    """(journal, record) beside the output ``out``."""
    return out + ".partial", out + ".sweep.json"


def write_record(path: str, plan: Plan, fmt: str, complete: bool) -> None:
    """Write the sweep record (fingerprint, grid, format, whether complete) atomically to ``path``."""
    from .. import __version__

    rec = {"thermoopt_sweep": RECORD_VERSION, "fingerprint": plan.fingerprint, "scene_hash": plan.scene_hash,
           "grid_hash": plan.grid_hash, "points": plan.size, "chunk": plan.chunk, "keys": plan.grid.keys,
           "columns": list(COLUMNS), "format": fmt, "complete": bool(complete), "thermoopt": __version__,
           "grid": plan.grid.spec()}
    with atomic_write(path) as fh:
        json.dump(rec, fh, indent=1, default=repr)
        fh.write("\n")


def _read_record(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            rec = json.load(fh)
    except (OSError, ValueError) as exc:
        raise SweepFileError(f"cannot read the sweep record {path}: {exc}", key="--resume") from None
    if not isinstance(rec, dict) or rec.get("thermoopt_sweep") != RECORD_VERSION:
        raise SweepFileError(f"{path} is not a thermoopt sweep record (version {RECORD_VERSION})", key="--resume")
    return rec


def _mismatch(rec: dict, plan: Plan) -> str | None:
    """Why a record belongs to another sweep, or None if it is this one."""
    if rec.get("fingerprint") == plan.fingerprint:
        return None
    why = []
    if rec.get("scene_hash") != plan.scene_hash:
        why.append("the scene differs")
    if rec.get("grid_hash") != plan.grid_hash:
        why.append(f"the [sweep] grid differs (it has {rec.get('keys')} with {rec.get('points')} points, "
                   f"this one {plan.grid.keys} with {plan.size})")
    return "; ".join(why) or "its fingerprint differs"


def _count_rows(path: str, plan: Plan) -> int:
    """Complete rows in a journal; cuts a partly written last line; checks the header and the last row."""
    with open(path, "rb") as fh:
        header = fh.readline()
        if header.decode("utf-8", "replace") != plan.header:
            raise SweepFileError(f"{path} does not start with this sweep's header; refusing to resume", key="--resume")
        start = fh.tell()
        rows, last_nl, pos = 0, start - 1, start
        while True:
            block = fh.read(1 << 22)
            if not block:
                break
            rows += block.count(b"\n")
            k = block.rfind(b"\n")
            if k >= 0:
                last_nl = pos + k
            pos += len(block)
    if pos > last_nl + 1:  # a row cut by the kill: drop it, it will be written again
        with open(path, "r+b") as fh:
            fh.truncate(last_nl + 1)
            fh.flush()
            os.fsync(fh.fileno())
    if rows > plan.size:
        raise SweepFileError(f"{path} holds {rows} rows but the sweep has {plan.size} points", key="--resume")
    if rows:
        with open(path, "rb") as fh:
            fh.seek(max(start, last_nl + 1 - (1 << 16)))
            tail = fh.read(last_nl + 1 - fh.tell()).decode("utf-8", "replace").splitlines()
        want = ",".join(plan.field(a, int(i)) for a, i in enumerate(np.unravel_index(rows - 1, plan.shape))) + ","
        if not tail or not tail[-1].startswith(want):
            raise SweepFileError(f"{path}: row {rows} is not grid point {rows} of this sweep (it should start "
                                 f"{want!r}); refusing to resume", key="--resume")
    return rows


def finish(journal: str, out: str, fmt: str, plan: Plan) -> None:
    """Turn a complete journal into the output: a rename for CSV, a streamed conversion otherwise."""
    if fmt == "csv":
        os.replace(journal, out)
        _fsync_dir(out)
        return
    if fmt == "parquet":
        to_parquet(journal, out, plan)
    else:
        to_netcdf(journal, out, plan)
    os.unlink(journal)


def _lock(fd: int, journal: str) -> None:
    """Hold an advisory lock on the journal for as long as ``fd`` is open: one writer per sweep output."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise SweepFileError(f"{journal} is being written by another thermoopt sweep (it holds the journal's lock); "
                             "refusing a second writer: wait for it, or stop it and --resume", key="--out") from None
    except OSError:  # a file system without locks (some network mounts): go on unlocked
        pass


def _locked_journal(journal: str) -> int | None:
    """A locked descriptor of an existing journal (None if there is none)."""
    try:
        fd = os.open(journal, os.O_RDONLY)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise SweepFileError(f"cannot open {journal}: {exc.strerror or exc}", key="--out") from None
    _lock(fd, journal)
    return fd


def open_output(plan: Plan, out: str, fmt: str, journal: str, record: str, resume: bool) -> tuple[int, bool, int | None]:
    """(first point to solve, already complete, lock) for ``out``; creates a fresh journal where starting anew.

    ``lock`` is a descriptor holding the journal's advisory lock (close it when the sweep ends); a
    journal that another sweep holds is refused (SweepFileError), so two writers never share one output.
    """
    lock = _locked_journal(journal)
    try:
        start, done, lock = _open_output(plan, out, fmt, journal, record, resume, lock)
    except BaseException:
        if lock is not None:
            os.close(lock)
        raise
    return start, done, lock


def _open_output(plan, out, fmt, journal, record, resume, lock):
    have_record, have_journal = os.path.exists(record), os.path.exists(journal)
    if resume and have_record:
        rec = _read_record(record)
        why = _mismatch(rec, plan)
        if why:
            raise SweepFileError(f"{out} is from a different sweep ({why}); refusing to resume it: delete {out}, "
                                 f"{journal} and {record}, or choose another --out", key="--resume")
        if rec.get("complete") and os.path.exists(out) and not have_journal:
            return plan.size, True, lock
        if have_journal:
            rows = _count_rows(journal, plan)
            if rows == plan.size:
                finish(journal, out, fmt, plan)
                write_record(record, plan, fmt, complete=True)
                return plan.size, True, lock
            if rec.get("format") != fmt:
                write_record(record, plan, fmt, complete=False)
            return rows, False, lock
        if os.path.exists(out) and fmt == "csv" and _count_rows(out, plan) == plan.size:
            # stopped between the rename and the record's update
            write_record(record, plan, fmt, complete=True)
            return plan.size, True, lock
        raise SweepFileError(f"{record} records an unfinished sweep but its journal {journal} is missing; "
                             f"delete {record} to start again", key="--resume")
    if resume and (have_journal or os.path.exists(out)):
        raise SweepFileError(f"{out} has no sweep record ({record}): it was not written by thermoopt sweep, or the "
                             "record was removed; refusing to resume it (delete it or choose another --out)",
                             key="--resume")
    if not resume and have_journal:
        rows = "some"
        with contextlib.suppress(OSError, InvalidScene):
            rows = str(_count_rows(journal, plan))
        raise SweepFileError(f"{journal} holds an unfinished sweep ({rows} rows); continue it with --resume, or "
                             "delete it to start again", key="--out")
    # a fresh start: the journal first (created here, so no other sweep holds it), then the record that names it
    try:
        fd = os.open(journal, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        raise SweepFileError(f"{journal} was just created by another thermoopt sweep; refusing a second writer",
                             key="--out") from None
    except OSError as exc:
        raise SweepFileError(f"cannot write {journal}: {exc.strerror or exc}", key="--out") from None
    _lock(fd, journal)
    try:
        Journal(journal, fresh_header=plan.header).close()
        write_record(record, plan, fmt, complete=False)
    except OSError as exc:
        os.close(fd)
        raise SweepFileError(f"cannot write {journal}: {exc.strerror or exc}", key="--out") from None
    return 0, False, fd
