"""'Did you mean' hints for error messages: the nearest valid name to a mistyped one."""
from __future__ import annotations

import difflib


def nearest(word: str, choices) -> str | None:
    """The closest of ``choices`` to ``word`` (similarity ratio >= 0.6), or None."""
    hits = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return hits[0] if hits else None
