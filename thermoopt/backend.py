"""Calling CasADi safely: one process-wide lock, and the backends' own stderr chatter captured.

CasADi's Function objects (rootfinders, NLP solvers) keep their work memory
and statistics inside the object, and thermoopt shares one object per chain
structure, so two threads in one call crash the process. Every solve
therefore holds ``batch.casadi_lock()`` (re-entrant: a sweep's per-point
fallback already holds it when it calls ``solve``).

KINSOL and Ipopt print their warnings from C++: CasADi's Python module sends
them to ``sys.stderr``, and native code it loads may write to file descriptor
2 directly. ``captured_stderr`` points both at a sink for the length of a
call; CasADi's warnings become one line each in the result's warnings, and
anything else written meanwhile (a Python warning, a progress bar from
another thread) is written to the real stderr afterwards.
"""
from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import threading
from typing import Iterator

from .batch import casadi_lock

__all__ = ["casadi_lock", "captured_stderr", "summarise"]

#: One temporary file per process, reused (truncated) by every capture: creating
#: a file per solve would cost more than the short solves themselves.
_SINK: dict = {}
_SINK_GUARD = threading.Lock()

_WARNING = re.compile(r'CasADi - [^\n]*?WARNING\("(.*?)"\)\s*\[[^\]\n]*\]\n?', re.S)
_FLAG = re.compile(r'Module "(\w+)" returned flag "(\w+)"')


def _sink():
    with _SINK_GUARD:
        fh = _SINK.get(os.getpid())  # a forked child (a Dask worker) gets a file of its own
        if fh is None:
            fh = _SINK[os.getpid()] = tempfile.TemporaryFile(prefix="thermoopt-stderr-")
        return fh


@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Redirect fd 2 into a temporary file for the block; the list it yields is filled on exit with
    one line per CasADi warning (``summarise``). Hold ``casadi_lock()`` around it: fd 2 is
    process-wide, so two captures must not overlap."""
    lines: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no fd 2 (a daemon) or stderr replaced: nothing to capture
        yield lines
        return
    sink = _sink()
    fd = sink.fileno()
    if os.fstat(fd).st_size:  # left over from a capture that was interrupted
        _empty(sink)
    py_stderr, py_text = sys.stderr, _Text()
    try:
        os.dup2(fd, 2)
        sys.stderr = py_text
        yield lines
    finally:
        sys.stderr = py_stderr
        os.dup2(saved, 2)
        os.close(saved)
        # the sink stays empty between captures, so a solve that printed nothing (the usual case) reads nothing
        text = ""
        if os.fstat(fd).st_size:
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            _empty(sink)
        if py_text.parts:
            text += "".join(py_text.parts)
        if text:
            found, rest = summarise(text)
            lines.extend(found)
            if rest:
                with contextlib.suppress(OSError, ValueError, AttributeError):
                    py_stderr.write(rest)
                    py_stderr.flush()


def _empty(sink) -> None:
    """Truncate the sink and rewind it (fd 2 shares its offset while it is redirected there)."""
    sink.seek(0)
    sink.truncate()


class _Text:
    """A stand-in for ``sys.stderr`` that keeps what is written."""

    encoding, errors = "utf-8", "replace"

    def __init__(self):
        self.parts: list[str] = []

    def write(self, s: str) -> int:
        self.parts.append(s)
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def summarise(text: str) -> tuple[list[str], str]:
    """(one line per distinct CasADi warning in ``text``, with a count if repeated; the other text)."""
    counts: dict[str, int] = {}
    for m in _WARNING.finditer(text):
        body = m.group(1)
        flag = _FLAG.search(body)
        line = (f"{flag.group(1).upper()} returned {flag.group(2)}" if flag
                else " ".join(body.split()))
        counts[line] = counts.get(line, 0) + 1
    rest = _WARNING.sub("", text)
    found = [f"backend: {line}" + (f" ({k} times)" if k > 1 else "") for line, k in counts.items()]
    return found, rest
