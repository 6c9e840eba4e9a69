"""Episodes: one navigation problem each, as plain dataclasses with a stable JSON form.

Every episode carries ``task`` (its family), ``episode_id``, ``scene_id`` and ``split``.
Grid tasks (PointNav, RoomNav) start at a continuous pose; graph tasks (VLN, ObjectNav)
start at a viewpoint. ``episode_from_dict`` reads any of them back and names the record and
field of anything malformed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

from lingonav.errors import FormatError


@dataclass
class Episode:
    """Fields every episode has."""

    episode_id: str
    scene_id: str
    split: str = "train"
    task: ClassVar[str] = ""

    def to_dict(self) -> dict[str, Any]:
        d = {"task": self.task}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d


@dataclass
class PointNavEpisode(Episode):
    """Reach a point given in GPS+compass coordinates.

    ``geodesic_distance`` is the shortest walkable distance (metres) from the start to the
    goal for the task's agent radius; ``euclidean_distance`` the straight line.
    """

    start_position: tuple[float, float] = (0.0, 0.0)
    start_heading: float = 0.0
    goal_position: tuple[float, float] = (0.0, 0.0)
    geodesic_distance: float = 0.0
    euclidean_distance: float = 0.0
    task: ClassVar[str] = "pointnav"


@dataclass
class RoomNavEpisode(Episode):
    """"Go to the <room type>": any room of ``target_room_type`` counts.

    ``target_rooms`` lists the ids of every room of that type in the house; distances are to
    the nearest. ``rooms_passed`` counts the rooms the shortest route enters between the start
    room and the target (exclusive); ``difficulty`` is easy / medium / hard by geodesic
    distance terciles of the dataset.
    """

    start_position: tuple[float, float] = (0.0, 0.0)
    start_heading: float = 0.0
    start_room: int = -1
    target_room_type: str = ""
    target_rooms: list[int] = field(default_factory=list)
    geodesic_distance: float = 0.0
    rooms_passed: int = 0
    difficulty: str = ""
    instruction: str = ""
    task: ClassVar[str] = "roomnav"


@dataclass
class VLNEpisode(Episode):
    """Follow an instruction along a reference ``path`` of viewpoints (R2R-like)."""

    start_node: str = ""
    start_heading: float = 0.0
    path: list[str] = field(default_factory=list)
    instruction: str = ""
    distance: float = 0.0
    task: ClassVar[str] = "vln"

    @property
    def goal_node(self) -> str:
        return self.path[-1]


@dataclass
class ObjectNavEpisode(VLNEpisode):
    """Go to an object named by an instruction (REVERIE-like).

    ``goal_nodes`` are the viewpoints from which the target object is visible within 3 m;
    success is stopping at one of them.
    """

    target_object: int = -1
    object_name: str = ""
    target_room: int = -1
    target_room_type: str = ""
    goal_nodes: list[str] = field(default_factory=list)
    task: ClassVar[str] = "objectnav"


#: Episode class by task name; filled by :func:`lingonav.tasks.registry.register_task` as each
#: task module registers (``episode_from_dict`` loads them all first).
EPISODE_TYPES: dict[str, type[Episode]] = {}


def episode_from_dict(d: Any, *, path: str | None = None, record: int | None = None) -> Episode:
    """Rebuild an episode from its JSON form; :class:`FormatError` names the record and field."""
    if not isinstance(d, dict):
        raise FormatError("expected a JSON object", path=path, record=record)
    from lingonav.tasks.registry import load_all

    load_all()  # every registered task's episodes parse, whatever the caller imported
    task = d.get("task")
    if task not in EPISODE_TYPES:
        raise FormatError(
            f"unknown task {task!r}; expected one of {sorted(EPISODE_TYPES)}", path=path, record=record, field="task"
        )
    cls = EPISODE_TYPES[task]
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
                raise FormatError("missing field", path=path, record=record, field=f.name)
            continue
        v = d[f.name]
        default = f.default if f.default is not dataclasses.MISSING else None
        try:
            if isinstance(default, tuple):
                v = tuple(float(x) for x in v)
                if len(v) != len(default):
                    raise ValueError(f"expected {len(default)} numbers")
            elif isinstance(default, float):
                v = float(v)
            elif isinstance(default, int) and not isinstance(default, bool):
                v = int(v)
            elif isinstance(default, str) or f.name in ("episode_id", "scene_id"):
                if not isinstance(v, str):
                    raise ValueError("expected a string")
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                if not isinstance(v, list):
                    raise ValueError("expected a list")
        except (TypeError, ValueError) as e:
            raise FormatError(str(e), path=path, record=record, field=f.name) from None
        kwargs[f.name] = v
    return cls(**kwargs)
