"""When to draw a progress bar: only for a person watching a terminal.

Progress bars go to stderr; a log file or a pipe (``2> log``, ``nohup``, CI) gets none, so
logs hold the command's lines and not thousands of carriage-return updates.
"""

from __future__ import annotations

import sys
from typing import IO


def show_progress(enabled: bool = True, stream: IO[str] | None = None) -> bool:
    """Whether to draw a progress bar: asked for (``enabled``) and ``stream`` (default
    ``sys.stderr``) is a terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(enabled) and bool(isatty and isatty())
