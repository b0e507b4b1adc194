"""Running a sweep: ``sweep()``, chunks on this machine's threads (or Dask), streamed out with progress and Ctrl-C.

Chunks are solved ``threads`` at a time (numpy and CasADi release the GIL),
or on a Dask cluster, and their rows written in grid order to the journal
(and to ``stream``). The first Ctrl-C (or SIGTERM) stops the chunks in hand
at their next point (on Dask: after the chunks in hand) and writes every row
finished before it; a second one interrupts at once.
"""
from __future__ import annotations

import contextlib
import math
import numbers
import os
import signal
import threading
import time
from dataclasses import dataclass
from typing import Iterator, Mapping

from ..errors import InvalidScene
from ..progress import Progress
from ..scene import Scene
from .chunk import Chunk, in_order, ranges as chunk_ranges, run_chunk
from .distributed import local_cluster, require_dask, run_dask
from ..io import output_problem
from .formats import EXTENSIONS, concat, format_for, make_table, read_csv_columns, read_table, require_format_library
from .grid import MAX_POINTS, parse_grid
from .journal import Journal, SweepFileError, finish, open_output, record_paths, write_record
from .plan import CHUNK, Plan


class _StopFlag:
    """First Ctrl-C (or SIGTERM) asks the sweep to stop after the chunk in hand; a second one interrupts at once."""

    def __init__(self):
        self.stop = False
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(ValueError, OSError):
                    self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True

    def __call__(self) -> bool:
        return self.stop

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


class SweepInterrupted(KeyboardInterrupt):
    """The sweep stopped on Ctrl-C or SIGTERM; ``done`` rows of ``total`` are safe in ``journal``."""

    def __init__(self, done: int, total: int, journal: str | None):
        self.done, self.total, self.journal = done, total, journal
        where = f"; {journal} holds them: continue with --resume" if journal else ""
        super().__init__(f"sweep interrupted after {done} of {total} points{where}")


@dataclass
class SweepSummary:
    """What a sweep did (returned with ``table=False``): points, rows written now, rows found done, counts, time."""

    points: int
    written: int
    resumed_from: int
    converged: int
    failed: int
    seconds: float
    out: str | None

    @property
    def rate(self) -> float:
        """Points solved and written per second in this run."""
        return self.written / self.seconds if self.seconds > 0 else math.inf


def _casadi_threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _run_local(plan: Plan, ranges, threads: int, columns: bool, stop=None) -> Iterator[Chunk]:
    """Chunks in order, ``threads`` at a time (numpy and CasADi release the GIL in their loops);
    ``stop()`` true makes the chunks in hand end at their next point (``Chunk.cut``)."""
    if threads <= 1 or len(ranges) <= 1:
        for lo, hi in ranges:
            yield run_chunk(plan, lo, hi, columns, threads=_casadi_threads(), stop=stop)
        return
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="thermoopt-sweep")
    try:
        yield from in_order(lambda lo, hi: pool.submit(run_chunk, plan, lo, hi, columns, 1, stop), ranges,
                            2 * threads)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _check_output(out: str, format: str | None) -> None:
    """Before any work (a sweep must not compute for an hour and then fail to write): ``out``, its
    journal and its record must be regular files or not exist, in a writable folder; ``out`` must
    have a known extension unless ``format`` says what to write."""
    for path, exts in ((out, tuple(EXTENSIONS) if format is None else None), *((p, None) for p in record_paths(out))):
        why = output_problem(path, exts)
        if why:
            hint = "; or give --format" if exts and "extension" in why else ""
            where = f"--out {out!r}" + (f": cannot write {path!r}" if path != out else "")
            raise SweepFileError(f"{where}: {why}{hint}", key="--out")


def sweep(scene: Scene | str | os.PathLike, grid: Mapping | None = None, out: str | os.PathLike | None = None, *,
          resume: bool = False, format: str | None = None, quiet: bool = True, threads: int | None = None,
          client=None, workers: int | None = None, table: bool = True, chunk: int = CHUNK,
          stream=None, max_points: int = MAX_POINTS):
    """Solve ``scene`` at every point of ``grid`` (default: the scene's [sweep] table).

    ``out``: file for the rows (CSV; ``format`` or the extension .parquet /
    .nc picks Parquet or NetCDF, which need pyarrow / netCDF4). Rows stream
    to ``out + ".partial"`` chunk by chunk (fsynced); the finished file
    replaces ``out`` atomically; ``resume=True`` continues an interrupted
    sweep from that journal. ``threads``: worker threads on this machine
    (default: its cores). ``client``: a ``dask.distributed.Client`` to run
    the chunks on; ``workers``: start a local Dask cluster of that many
    processes. ``quiet``: no progress bar (it is drawn only on a terminal
    anyway). ``chunk``: grid points per chunk. ``stream``: a text file that
    also receives the CSV (the command line's stdout when there is no --out).
    ``max_points``: the largest grid accepted (default ``grid.MAX_POINTS``).

    Returns the table (one row per point: the swept keys, then converged,
    force (N), heat (W), stress (Pa), k_eff (W/(m K)), iterations, residual,
    message): a pandas DataFrame if pandas is installed, else a numpy
    structured array. With ``table=False`` rows are not kept in memory and a
    ``SweepSummary`` is returned instead (what the command line uses).

    Raises InvalidScene for an invalid scene or sweep table, SweepFileError
    for an output that cannot be resumed or would be clobbered, and
    SweepInterrupted (a KeyboardInterrupt) on Ctrl-C, after the rows done are
    safely written.
    """
    t0 = time.perf_counter()
    if out is not None:
        _check_output(os.fspath(out), format)
    if not isinstance(scene, Scene) and not getattr(scene, "is_packing", False):
        scene = Scene.from_toml(scene)
    table_spec = scene.sweep_table if grid is None else grid
    if table_spec is None:
        raise InvalidScene("the scene has no [sweep] table and no grid was given; add e.g. [sweep] "
                           "\"load.t_hot\" = [300.0, 600.0]", key="sweep")
    base = scene.without_sweep() if scene.sweep_table is not None else scene
    if isinstance(chunk, bool) or not isinstance(chunk, numbers.Integral) or chunk < 1:
        raise InvalidScene(f"chunk = {chunk!r}; allowed: an integer >= 1 (grid points per chunk)", key="--chunk")
    if isinstance(max_points, bool) or not isinstance(max_points, numbers.Integral) or max_points < 1:
        raise InvalidScene(f"max_points = {max_points!r}; allowed: an integer >= 1", key="--max-points")
    grid_obj = parse_grid(table_spec, base, int(max_points))
    plan = Plan(base, grid_obj, chunk=int(chunk))
    out = None if out is None else os.fspath(out)
    fmt = format_for(out, format)
    if out is None and fmt != "csv":
        raise InvalidScene(f"--format {fmt} needs --out FILE", key="--format")
    if out is None and resume:
        raise InvalidScene("--resume needs --out FILE (the sweep to continue)", key="--resume")
    require_format_library(fmt)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, numbers.Integral)
                                or workers < 1):
        raise InvalidScene(f"workers = {workers!r}; allowed: an integer >= 1", key="--workers")
    if threads is None:
        threads = _casadi_threads()
    if isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1:
        raise InvalidScene(f"threads = {threads!r}; allowed: an integer >= 1", key="--threads")
    if workers is not None:
        require_dask("--workers")
    if client is not None:
        require_dask("client")

    with contextlib.ExitStack() as closing:
        start, journal_path, record_path = 0, None, None
        prior: list[dict] = []
        if out is not None:
            journal_path, record_path = record_paths(out)
            start, done, lock = open_output(plan, out, fmt, journal_path, record_path, resume)
            if lock is not None:  # held until the sweep ends: a second writer is refused
                closing.callback(os.close, lock)
            if done:
                summary = SweepSummary(plan.size, 0, plan.size, 0, 0, time.perf_counter() - t0, out)
                return read_table(out) if table else summary
            if table and start:
                with open(journal_path, newline="", encoding="utf-8") as fh:
                    prior.append(read_csv_columns(fh, limit=start)[1])

        sink = Journal(journal_path) if journal_path else None
        text_out = stream
        if text_out is not None and start == 0:
            text_out.write(plan.header)
        parts: list[dict] = prior
        written, converged = 0, 0
        todo = chunk_ranges(plan, start)
        try:
            with _StopFlag() as flag, Progress(plan.size - start, "sweep", quiet=quiet) as bar, \
                    contextlib.ExitStack() as stack:
                if workers is not None:
                    client = stack.enter_context(local_cluster(int(workers)))
                chunks = run_dask(plan, todo, client, table) if client is not None else \
                    _run_local(plan, todo, int(threads), table, stop=flag)
                stack.callback(getattr(chunks, "close", lambda: None))
                for ch in chunks:
                    text, skip = ch.text, max(0, start - ch.lo)
                    if skip:  # resuming mid-chunk: the first rows are already in the file
                        text = b"".join(text.splitlines(keepends=True)[skip:])
                    if sink is not None:
                        sink.write(text)
                    if text_out is not None:
                        text_out.write(text.decode("utf-8"))
                        text_out.flush()
                    n = max(0, ch.hi - ch.lo - skip)
                    written += n
                    converged += int(ch.ok[skip:].sum())
                    if table and ch.columns is not None:
                        parts.append({k: v[skip:] for k, v in ch.columns.items()})
                    bar.update(n)
                    if getattr(ch, "cut", False) or (flag.stop and client is not None):
                        raise SweepInterrupted(start + written, plan.size, journal_path)
        except KeyboardInterrupt as exc:
            if sink is not None:
                sink.close()
            if isinstance(exc, SweepInterrupted):
                raise
            raise SweepInterrupted(start + written, plan.size, journal_path) from None
        if sink is not None:
            sink.close()
            finish(journal_path, out, fmt, plan)
            write_record(record_path, plan, fmt, complete=True)
        seconds = time.perf_counter() - t0
        if table:
            return make_table(concat(parts, plan.grid.keys), plan.grid.keys)
        return SweepSummary(plan.size, written, start, converged, written - converged, seconds, out)
