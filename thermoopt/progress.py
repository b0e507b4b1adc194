"""Progress bars for long loops (studies, sweeps): tqdm's, drawn only on a terminal."""
from __future__ import annotations

import sys

from tqdm import tqdm


def Progress(total: int, label: str = "", quiet: bool = False, stream=None) -> tqdm:
    """``with Progress(total, "fig3") as bar: ... bar.update(k)``: a tqdm bar on stderr (rate, time left).

    Drawn only when the stream is a terminal and ``quiet`` is false, so piping
    output or running under CI stays clean.
    """
    stream = stream or sys.stderr
    shown = not quiet and hasattr(stream, "isatty") and stream.isatty()
    return tqdm(total=max(int(total), 1), desc=label or None, file=stream, disable=not shown, mininterval=0.1,
                unit="pt", dynamic_ncols=True, leave=True)
