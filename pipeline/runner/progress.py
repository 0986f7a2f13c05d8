"""Progress bars that fill a terminal, never a log file.

A tqdm bar redraws itself with carriage returns: on a terminal that is one moving line, in a
file (a batch job's log, CI's output) it is thousands. ``bar`` draws only where the stream is a
terminal; a stage run elsewhere prints one line per task instead (``runner.stage``).
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm import tqdm


def interactive(stream: TextIO | None = None) -> bool:
    """Whether ``stream`` (default stderr) is a terminal that a bar can redraw."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def bar(enabled: bool = True, stream: TextIO | None = None, **kwargs: Any) -> tqdm:
    """A tqdm bar on ``stream`` (default stderr), drawn only when ``enabled`` and the stream is
    a terminal; otherwise a disabled bar that writes nothing (and counts nothing)."""
    stream = sys.stderr if stream is None else stream
    return tqdm(file=stream, disable=not (enabled and interactive(stream)),
                dynamic_ncols=True, **kwargs)
