"""The bottom of the format loaders: bad-record tallies, record parsing, one JSON reader.

Every real-format loader (R2R, REVERIE, Habitat, VLN-CE, RxR, features) and ``lingonav data
check`` import these, and this module imports no loader, so there is no cycle between the
checker and the loaders.
"""

from __future__ import annotations

import gc
import gzip
import json
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from lingonav.errors import FormatError

if TYPE_CHECKING:  # an annotation only: importing NavGraph loads numba and SciPy, which read_json does not need
    from lingonav.world.navgraph import NavGraph

T = TypeVar("T")


@dataclass
class Skipped:
    """Bad records a loader skipped (``skip_bad=True``), each as the error it would have raised."""

    errors: list[FormatError] = field(default_factory=list)

    def add(self, error: FormatError) -> None:
        self.errors.append(error)

    @property
    def count(self) -> int:
        return len(self.errors)

    def __len__(self) -> int:
        return len(self.errors)

    def by_field(self) -> dict[str, int]:
        """How many skipped records failed on each field (``"-"`` where no field is known)."""
        out: dict[str, int] = {}
        for e in self.errors:
            key = e.field or "-"
            out[key] = out.get(key, 0) + 1
        return out


def parse_records(
    items: Iterable[Any],
    parse_one: Callable[[int, Any], T],
    *,
    skip_bad: bool = False,
    skipped: Skipped | None = None,
) -> list[T]:
    """Apply ``parse_one(index, item)`` to every record; on :class:`FormatError` raise or skip.

    Any other exception from ``parse_one`` is a bug in the parser, not bad data, and propagates.
    """
    out: list[T] = []
    for k, item in enumerate(items):
        try:
            out.append(parse_one(k, item))
        except FormatError as e:
            if not skip_bad:
                raise
            if skipped is not None:
                skipped.add(e)
    return out


def check_paths_in_graphs(
    episodes: Sequence[T],
    graphs: Mapping[str, NavGraph],
    *,
    source: str | None = None,
    skip_bad: bool = False,
    skipped: Skipped | None = None,
) -> list[T]:
    """The episodes whose ``scan`` has a graph holding every viewpoint of their ``path``.

    Works on anything with ``scan`` and ``path`` attributes (R2R and REVERIE episodes) or
    ``scene_id`` and ``path`` (lingonav graph episodes). The error names the record index and
    the field (``scan`` or ``path[k]``).
    """

    def one(k: int, ep: Any) -> Any:
        scan = getattr(ep, "scan", None) or getattr(ep, "scene_id")
        g = graphs.get(scan)
        if g is None:
            raise FormatError(f"scan {scan!r} has no connectivity graph", path=source, record=k, field="scan")
        for t, vp in enumerate(ep.path):
            if vp not in g:
                raise FormatError(f"viewpoint {vp!r} is not in the graph of {scan}", path=source, record=k, field=f"path[{t}]")
        return ep

    return parse_records(episodes, one, skip_bad=skip_bad, skipped=skipped)


@contextmanager
def paused_gc() -> Iterator[None]:
    """Pause Python's cyclic garbage collector in this block (nested pauses are fine).

    ``json.load`` allocates one container per record and step, and every 700 allocations wake
    the collector, which walks the ever larger young generations again and again; parsed
    JSON has no cycles, so there is nothing for it to find (the larger the file, the larger
    the saving: a 100,000-trajectory R2R results file parses in well under half the time).
    A loader that converts the parsed JSON to arrays drops it inside the block too, so the
    collector never walks it at all.
    """
    collect = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collect:
            gc.enable()


def read_json(path: str | PathLike[str]) -> Any:
    """Parse a JSON file (gzipped when its name ends in ``.gz``); :class:`FormatError` names
    the file for a missing file, bad JSON (with line and column) or undecodable bytes.
    The garbage collector is paused while parsing (:func:`paused_gc`)."""
    p = Path(path)
    try:
        with paused_gc():
            if p.name.lower().endswith(".gz"):
                with gzip.open(p, "rt", encoding="utf-8") as f:
                    return json.load(f)
            with open(p, encoding="utf-8") as f:
                return json.load(f)
    except FileNotFoundError:
        raise FormatError("file not found", path=p) from None
    except IsADirectoryError:
        raise FormatError("is a directory, not a JSON file", path=p) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text ({e.reason})", path=p) from None
    except (gzip.BadGzipFile, EOFError) as e:
        raise FormatError(f"cannot be decoded ({e})", path=p) from None


def unsupported_format(p: Path | str | None, what: str, hint: str) -> FormatError:
    return FormatError(f"this is {what}, which lingonav does not read (not supported)", path=p, hint=hint)


def habitat_kind(data: Any, path: Path | str | None = None) -> str:
    """Which Habitat-style episode file a parsed ``{"episodes": [...], ...}`` object is.

    ``"vlnce"`` (VLN-CE R2R-CE / RxR-CE: an ``instruction_vocab``, or episodes with an
    ``instruction`` object, ``reference_path`` or ``trajectory_id``), ``"habitat_objectnav"``
    (``goals_by_category`` / ``category_to_task_category_id``, or episodes with an
    ``object_category``), ``"lingonav_episodes"`` (episodes with a ``task``) or
    ``"habitat_pointnav"``. Habitat EQA (``question``), ImageNav / InstanceImageNav
    (``goal_image_id``, ``goal_object_id``) and rearrangement (``rigid_objs``, ``ao_states``)
    files raise a :class:`FormatError` saying they are not supported.
    """
    eps = data.get("episodes") if isinstance(data, dict) else None
    first = eps[0] if isinstance(eps, list) and eps and isinstance(eps[0], dict) else {}
    if "task" in first:
        return "lingonav_episodes"
    if "instruction_vocab" in data or isinstance(first.get("instruction"), dict) or "reference_path" in first or "trajectory_id" in first:
        return "vlnce"
    if "goals_by_category" in data or "category_to_task_category_id" in data or "object_category" in first:
        return "habitat_objectnav"
    if "question" in first:
        raise unsupported_format(path, "a Habitat EQA episode file (episodes with a 'question')", "lingonav reads Habitat PointNav and ObjectNav")
    if "goal_image_id" in first or "goal_object_id" in first:
        raise unsupported_format(path, "a Habitat (Instance)ImageNav episode file", "lingonav reads Habitat PointNav and ObjectNav")
    if "rigid_objs" in first or "ao_states" in first or "targets" in first:
        raise unsupported_format(path, "a Habitat rearrangement episode file", "lingonav reads Habitat PointNav and ObjectNav")
    return "habitat_pointnav"
