"""Argument types for the ``lingonav`` command line: ranges, finiteness, paths.

Each factory returns an ``argparse`` ``type=`` callable that raises
:class:`argparse.ArgumentTypeError`, so a bad value gets argparse's own message
(``lingonav dataset generate: error: argument --houses: must be at least 3, got 0``) and
exit status 2 before any work starts. :data:`POLICY` gives the range of the options many
commands share (``--seed``, ``--houses``, ``--workers``, ...): :func:`lingonav.cli.build_parser`
applies it to every plain ``type=int`` / ``type=float`` option of that name, so every
command validates them the same way; a command that needs another rule gives its own type.

This module imports nothing of lingonav but :mod:`lingonav.errors`, so any layer may use it.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The largest seed any command accepts (seeds are 31-bit everywhere in lingonav).
MAX_SEED = 2**31 - 1


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


def integer(lo: int | None = None, hi: int | None = None, *, what: str = "an integer") -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (either bound optional); ``"1.5"``, ``"nan"``, ``"1e9"`` are refused."""

    def parse(text: str) -> int:
        try:
            v = int(str(text).strip().replace("_", ""), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if lo is not None and v < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo}, got {v}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi}, got {v}")
        return v

    parse.__name__ = "integer"  # argparse names the type in "invalid <name> value" messages
    return parse


def number(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
) -> Callable[[str], float]:
    """A finite float in the interval ``lo .. hi`` (open at an end when ``*_open``); NaN and inf are refused."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'above' if lo_open else 'at least'} {_fmt(lo)}, got {text}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise argparse.ArgumentTypeError(f"must be {'below' if hi_open else 'at most'} {_fmt(hi)}, got {text}")
        return v

    parse.__name__ = "number"
    return parse


def int_range(lo: int, hi: int, *, what: str = "value") -> Callable[[str], tuple[int, int]]:
    """``"A-B"`` or ``"A"`` with ``lo <= A <= B <= hi``, as ``(A, B)``."""

    def parse(text: str) -> tuple[int, int]:
        t = str(text).strip()
        try:
            if "-" in t[1:]:
                k = t.index("-", 1)
                a, b = int(t[:k]), int(t[k + 1 :])
            else:
                a = b = int(t)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected A-B or A with integers, got {text!r}") from None
        if a > b:
            raise argparse.ArgumentTypeError(f"the minimum {a} is above the maximum {b}")
        if a < lo or b > hi:
            raise argparse.ArgumentTypeError(f"{what} must be within {lo}-{hi}, got {text!r}")
        return a, b

    parse.__name__ = "range"
    return parse


def choice(kind: str, names: Any) -> Callable[[str], str]:
    """One of ``names`` (listed in the message when the text is not one); ``kind`` names the value."""

    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"unknown {kind} {text!r}; choose from {', '.join(names)}")
        return text

    parse.__name__ = kind
    return parse


def existing_file(text: str) -> str:
    """A path that exists and is a file (``"-"`` is not accepted)."""
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text!r}")
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, expected a file")
    return text


def existing_dir(text: str) -> str:
    """A path that exists and is a directory."""
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such directory: {text!r}")
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, expected a directory")
    return text


def _writable_ancestor(p: Path, text: str) -> None:
    """The nearest existing ancestor of ``p`` must be a writable directory."""
    q = p.parent
    while not q.exists() and q != q.parent:
        q = q.parent
    if q.exists() and not q.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create {text!r}: {str(q)!r} is a file, not a directory")
    if q.exists() and not os.access(q, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot create {text!r}: directory {str(q)!r} is not writable")


def output_dir(text: str) -> str:
    """A directory to write into: absent (it will be created) or a writable directory; never a file."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("expected a directory name, got an empty string")
    p = Path(text)
    if p.exists():
        if not p.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a file, expected a directory")
        if not os.access(p, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"directory {text!r} is not writable")
        return text
    _writable_ancestor(p, text)
    return text


def output_file(text: str, suffixes: tuple[str, ...] = ()) -> str:
    """A file to write: absent or a writable file (never a directory), its parent creatable."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("expected a file name, got an empty string")
    p = Path(text)
    if suffixes and not p.name.lower().endswith(suffixes):
        raise argparse.ArgumentTypeError(f"expected a file ending in {' or '.join(suffixes)}, got {text!r}")
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, expected a file")
    if p.exists() and not os.access(p, os.W_OK):
        raise argparse.ArgumentTypeError(f"file {text!r} is not writable")
    _writable_ancestor(p, text)
    return text


def output_file_of(*suffixes: str) -> Callable[[str], str]:
    """:func:`output_file` restricted to names ending in one of ``suffixes``."""

    def parse(text: str) -> str:
        return output_file(text, tuple(s.lower() for s in suffixes))

    parse.__name__ = "file"
    return parse


#: Ranges of the options shared by many commands, by ``dest``: applied by the top-level parser to
#: every option of that name declared with a plain ``type=int`` (first entry) or ``type=float``.
POLICY: dict[str, Callable[[str], Any]] = {
    "seed": integer(0, MAX_SEED, what="a seed (an integer 0..2^31-1)"),
    "seeds": integer(1, 1000),
    "houses": integer(1, 100_000),
    "episodes": integer(1, 100_000),
    "count": integer(1, 100_000),
    "workers": integer(1, 1024),
    "threads": integer(1, 1024),
    "batch_size": integer(1, 65_536),
    "eval_batch": integer(1, 65_536),
    "limit": integer(1),
    "max_val": integer(1),
    "max_pairs": integer(1),
    "pairs": integer(1, 10_000),
    "epochs": integer(1, 100_000),
    "bc_epochs": integer(1, 100_000),
    "dagger_epochs": integer(1, 100_000),
    "dagger_iterations": integer(0, 1000),
    "dagger_episodes": integer(1, 1_000_000),
    "dagger_cap": integer(1, 1_000_000),
    "demo_cap": integer(1, 1_000_000),
    "ppo_steps": integer(1, 10**10),
    "n_boot": integer(1, 100_000),
    "boot": integer(1, 100_000),
    "frames": integer(0, 10_000),
    "page_size": integer(1, 100_000),
    "size": integer(8, 2048),
    "resolution": integer(8, 2048),
    "classical_resolution": integer(8, 2048),
    "fps": integer(1, 120),
    "port": integer(0, 65_535),
    "feature_dim": integer(1, 1_000_000),
    "cities": integer(1, 1000),
    "regions": integer(1, 100_000),
    "train_routes": integer(1, 1_000_000),
    "test_routes": integer(1, 1_000_000),
    "lr": number(0.0, 10.0, lo_open=True),
    "momentum": number(0.0, 1.0, hi_open=True),
    "threshold": number(0.0, lo_open=True),
    "landmark_rate": number(0.0, 1.0),
    "min_coverage": number(0.0, 1.0),
    "fraction": number(0.0, 1.0, lo_open=True),
}


def apply_policy(parser: argparse.ArgumentParser) -> None:
    """Replace plain ``int`` / ``float`` types by the :data:`POLICY` rule of their name (recursively).

    Options of other names declared ``type=float`` become finite-only (NaN and inf refused).
    """
    for action in parser._actions:  # argparse keeps no public list
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                apply_policy(sub)
            continue
        if action.type in (int, float):
            rule = POLICY.get(action.dest)
            kind = "integer" if action.type is int else "number"
            if rule is not None and rule.__name__ == kind:
                action.type = rule
            elif action.type is float:
                action.type = number()
