"""Terminal output: one Rich console for every command."""

from __future__ import annotations

import sys

from rich.console import Console


def console(stderr: bool = False) -> Console:
    """A Rich console; when output is not a terminal (a log, CI) it is 200 columns wide so
    that tables are not squeezed into 80."""
    stream = sys.stderr if stderr else sys.stdout
    width = None if stream.isatty() else 200
    return Console(file=stream, width=width)


def duration(seconds: float) -> str:
    """A duration as people read it: ``45 s``, ``12 min``, ``2.5 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
