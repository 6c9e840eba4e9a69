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
