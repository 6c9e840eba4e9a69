"""Episode files: JSON (a list, or ``{"episodes": [...]}``) or JSON Lines, optionally gzipped.

The suffix decides the format: ``.json``, ``.json.gz``, ``.jsonl``, ``.jsonl.gz``. Writing
is byte-deterministic (fields in a fixed order, a fixed gzip header), so the same episodes give the
same file.
"""

from __future__ import annotations

import gzip
import io
import json
from collections.abc import Iterable
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.errors import FormatError
from lingonav.tasks.episode import Episode, episode_from_dict


def _is_gz(p: Path) -> bool:
    return p.suffix == ".gz"


def _is_jsonl(p: Path) -> bool:
    name = p.name[:-3] if _is_gz(p) else p.name
    return name.endswith(".jsonl")


def write_text(path: str | PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path``, gzipped with a fixed header when it ends in ``.gz``.

    The file is written to a temporary name and renamed, so a reader never sees half a file.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    data = text.encode("utf-8")
    if _is_gz(p):
        buf = io.BytesIO()
        with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0) as gz:
            gz.write(data)
        data = buf.getvalue()
    tmp.write_bytes(data)
    tmp.replace(p)
    return p


def read_text(path: str | PathLike[str]) -> str:
    p = Path(path)
    try:
        raw = p.read_bytes()
        if _is_gz(p):
            raw = gzip.decompress(raw)
        return raw.decode("utf-8")
    except FileNotFoundError:
        raise FormatError("file not found", path=p) from None
    except IsADirectoryError:
        raise FormatError("is a directory, expected an episode file", path=p) from None
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise FormatError(f"corrupt or truncated gzip data ({e})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None


def write_episodes(path: str | PathLike[str], episodes: Iterable[Episode]) -> Path:
    """Write episodes to ``path`` in the format its suffix names."""
    p = Path(path)
    dicts = [e.to_dict() for e in episodes]
    if _is_jsonl(p):
        text = "".join(json.dumps(d, separators=(",", ":")) + "\n" for d in dicts)
    else:
        text = json.dumps({"episodes": dicts}, separators=(",", ":")) + "\n"
    return write_text(p, text)


def read_episode_dicts(path: str | PathLike[str]) -> list[Any]:
    """The raw records of an episode file (no validation beyond JSON syntax)."""
    p = Path(path)
    text = read_text(p)
    if _is_jsonl(p):
        out = []
        for lineno, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise FormatError(f"line {lineno} is not valid JSON ({e.msg})", path=p, record=len(out)) from None
        return out
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    if isinstance(data, dict):
        if "episodes" not in data:
            raise FormatError("expected a list of episodes or an object with 'episodes'", path=p, field="episodes")
        data = data["episodes"]
    if not isinstance(data, list):
        raise FormatError("expected a list of episodes", path=p, field="episodes")
    return data


def read_episodes(path: str | PathLike[str], *, skip_bad: bool = False) -> list[Episode]:
    """Read and validate an episode file.

    Args:
        skip_bad: drop malformed records instead of raising (use
            :func:`read_episodes_counted` to learn how many were dropped).
    """
    return read_episodes_counted(path, skip_bad=skip_bad)[0]


def read_episodes_counted(
    path: str | PathLike[str], *, skip_bad: bool = False, errors: list[FormatError] | None = None,
) -> tuple[list[Episode], int]:
    """Like :func:`read_episodes`, also returning how many bad records were skipped.

    Every record is parsed (:func:`~lingonav.tasks.episode.episode_from_dict`) and checked on
    its own (:func:`lingonav.datasets.validate.check_episode`: non-empty ids, finite numbers,
    non-empty graph paths); an ``episode_id`` seen before is an error too (or, with
    ``skip_bad``, a skipped record). ``errors`` (when given) collects the skipped records' errors.
    """
    from lingonav.datasets.validate import check_episode, check_episode_record

    episodes: list[Episode] = []
    first: dict[str, int] = {}
    skipped = 0
    for k, d in enumerate(read_episode_dicts(path)):
        try:
            check_episode_record(d, path=str(path), record=k)  # JSON types first: the builder converts what it gets
            ep = check_episode(episode_from_dict(d, path=str(path), record=k), path=str(path), record=k)
            if ep.episode_id in first:
                raise FormatError(f"duplicate episode_id {ep.episode_id!r} (first at record {first[ep.episode_id]})",
                                  path=str(path), record=k, field="episode_id")
            first[ep.episode_id] = k
            episodes.append(ep)
        except FormatError as e:
            if not skip_bad:
                raise
            skipped += 1
            if errors is not None:
                errors.append(e)
    return episodes, skipped
