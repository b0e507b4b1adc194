"""Atomic file output: write to a temporary file beside the target, then rename."""
from __future__ import annotations

import contextlib
import errno
import os
import signal
import tempfile
import threading
import time


def require_writable(path: str | os.PathLike | None, extensions: tuple[str, ...] | None = None) -> None:
    """Raise UsageError (exit 2) before any work when ``path`` cannot be written (see ``output_problem``)."""
    from .errors import UsageError

    if path is None:
        return
    why = output_problem(path, extensions)
    if why:
        raise UsageError(f"cannot write {os.fspath(path)!r}: {why}")


def output_problem(path: str | os.PathLike, extensions: tuple[str, ...] | None = None) -> str | None:
    """Why ``path`` cannot be an output file, or None: it must be a regular file or not exist (a device
    node, FIFO or directory is never replaced), in an existing, writable folder, and end in one of
    ``extensions`` (lower case, with the dot; "" allows none) when given."""
    path = os.fspath(path)
    if not path:
        return "the file name is empty"
    if os.path.isdir(path):
        return "it is a directory"
    if os.path.lexists(path) and not os.path.isfile(path):  # isfile follows links: a broken one fails too
        return "it exists and is not a regular file (a device, FIFO, socket or broken link); refusing to replace it"
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        return f"folder {folder} does not exist"
    if not os.access(folder, os.W_OK):
        return f"folder {folder} is not writable"
    if extensions is not None:
        ext = os.path.splitext(path)[1].lower()
        if ext not in extensions:
            allowed = ", ".join(e or "no extension" for e in extensions)
            return f"unknown extension {ext or '(none)'!r}; allowed: {allowed}"
    return None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """A temporary path beside ``path`` (for libraries that want a file name); when the block
    succeeds the file is fsynced, given normal permissions and renamed onto ``path``.

    ``path`` must be a regular file or not exist (a device node is never replaced). A SIGTERM
    during the block removes the temporary file; SIGKILL cannot be caught and may leave one
    (``.NAME.XXXX.tmp``), which the next write of ``path`` removes once it is an hour old."""
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isfile(path):
        raise IsADirectoryError(errno.EISDIR if os.path.isdir(path) else errno.EEXIST,
                                "exists and is not a regular file; refusing to replace it", path)
    folder = os.path.dirname(os.path.abspath(path))
    _remove_stale(folder, os.path.basename(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        with _removed_on_sigterm(tmp):
            yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode(path))  # mkstemp makes 0600; give what a plain open() would
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs):
    """Open a temporary file for writing; it replaces ``path`` only if the block succeeds."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh


#: A temporary file of ours older than this (s) is a leftover of a killed writer, not a live one.
STALE_AFTER = 3600.0


def _remove_stale(folder: str, name: str) -> None:
    """Remove ``.NAME.XXXX.tmp`` files a SIGKILLed writer of ``name`` left behind (older than STALE_AFTER)."""
    prefix = "." + name + "."
    now = time.time()
    with contextlib.suppress(OSError):
        with os.scandir(folder) as it:
            for entry in it:
                if entry.name.startswith(prefix) and entry.name.endswith(".tmp") \
                        and len(entry.name) - len(prefix) - 4 == 8 and entry.is_file(follow_symlinks=False):
                    with contextlib.suppress(OSError):
                        if now - entry.stat(follow_symlinks=False).st_mtime > STALE_AFTER:
                            os.unlink(entry.path)


_PENDING: set = set()  # temporary files being written, removed by the SIGTERM handler


def _on_sigterm(signum, frame):
    for tmp in list(_PENDING):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)  # die of SIGTERM as if we had not been here


@contextlib.contextmanager
def _removed_on_sigterm(tmp: str):
    """While the block runs, a SIGTERM removes ``tmp`` before the process dies of it. Only the main
    thread can set signal handlers, and a handler the program set itself (e.g. a sweep's) is kept."""
    installed = False
    if threading.current_thread() is threading.main_thread():
        with contextlib.suppress(ValueError, OSError):
            if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
                signal.signal(signal.SIGTERM, _on_sigterm)
                installed = True
    _PENDING.add(tmp)
    try:
        yield
    finally:
        _PENDING.discard(tmp)
        if installed and not _PENDING:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _file_mode(path: str) -> int:
    """The permissions of ``path`` if it exists, else those of a new file under the current umask."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_savefig(fig, path: str | os.PathLike, **kwargs) -> None:
    """``fig.savefig`` through ``atomic_write`` (format from the target's extension)."""
    fmt = os.path.splitext(os.fspath(path))[1].lstrip(".") or "png"
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=fmt, **kwargs)


class JsonOutput:
    """What every result shares: ``to_json`` of its ``to_dict()`` (``json_allow_nan``: False where
    every reported number must be finite)."""

    json_allow_nan = True

    def to_json(self, path=None, indent: int | None = 2) -> str:
        """The JSON text; also written atomically to ``path`` when given."""
        return dump_json(self.to_dict(), path, indent, allow_nan=self.json_allow_nan)


def dump_json(data, path=None, indent: int | None = 2, allow_nan: bool = True) -> str:
    """``data`` as JSON text; also written atomically to ``path`` when given."""
    import json

    text = json.dumps(data, indent=indent, allow_nan=allow_nan)
    if path is not None:
        with atomic_write(path) as fh:
            fh.write(text + "\n")
    return text
